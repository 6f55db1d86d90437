"""Free loopback ports are picked all at once, so a caller given several never gets one twice."""
from __future__ import annotations

import socket

import pytest

from sim.ports import SimPorts, free_loopback_ports

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("kind", [socket.SOCK_DGRAM, socket.SOCK_STREAM])
def test_ports_picked_together_are_distinct_and_bindable(kind):
    ports = free_loopback_ports(64, kind)
    assert len(set(ports)) == 64
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", ports[0]))  # released again: the caller can bind it


def test_the_simulators_ports_and_its_control_port_are_five_distinct_ports():
    ports, control_port = SimPorts.free_with_control()
    assert len({ports.mavlink, ports.gcs, ports.natnet_command, ports.natnet_data, control_port}) == 5
