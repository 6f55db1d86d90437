"""Shared test helpers: every test that opens sockets takes its own loopback ports; only those marked
``integration`` may open any (or start a process)."""
from __future__ import annotations

import multiprocessing.process
import socket
import subprocess
from pathlib import Path

import pytest

from sim.ports import free_loopback_ports

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@pytest.fixture
def udp_ports():
    """Call it to get n distinct free UDP ports on loopback."""

    return free_loopback_ports


@pytest.fixture
def scenario_path():
    return lambda name: SCENARIOS / f"{name}.json"


@pytest.fixture(autouse=True)
def _fast_tier_stays_hermetic(request, monkeypatch):
    """A test not marked ``integration`` may open no network socket and start no process.

    That keeps ``make test-fast`` fast and honest: a test that needs either says so with
    ``@pytest.mark.integration`` (CONTRIBUTING.md, "The tests"), and this says which one forgot."""
    if request.node.get_closest_marker("integration") is not None:
        return

    def refuse(what: str):
        raise AssertionError(f"{request.node.nodeid} {what} but is not marked integration: "
                             "add @pytest.mark.integration (or the module's pytestmark)")

    socket_init = socket.socket.__init__

    def guarded_socket(self, family=-1, type=-1, proto=-1, fileno=None):
        socket_init(self, family, type, proto, fileno)
        if fileno is None and self.family in (socket.AF_INET, socket.AF_INET6):
            self.close()
            refuse("opens a network socket")

    def guarded_popen(self, args, *rest, **kwargs):
        refuse(f"starts a process ({args!r})")

    def guarded_start(self):
        refuse("starts a process (multiprocessing)")

    monkeypatch.setattr(socket.socket, "__init__", guarded_socket)
    monkeypatch.setattr(subprocess.Popen, "__init__", guarded_popen)
    monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", guarded_start)
