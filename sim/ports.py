"""The simulator's four UDP ports, and a way to take free ones on loopback."""
from __future__ import annotations

import socket
from dataclasses import dataclass


def free_loopback_ports(count: int, kind: socket.SocketKind = socket.SOCK_DGRAM, host: str = "127.0.0.1") -> list[int]:
    """``count`` distinct ports on ``host`` that nothing is bound to right now (the OS picks them).

    All ``count`` sockets stay bound until every port is picked: two picks made one after the other
    can return the same port (the first socket is closed before the second binds), and a service
    given one port twice fails with "address already in use"."""
    sockets: list[socket.socket] = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, kind)
            sockets.append(s)
            s.bind((host, 0))
        return [int(s.getsockname()[1]) for s in sockets]
    finally:
        for s in sockets:
            s.close()


@dataclass(frozen=True)
class SimPorts:
    mavlink: int
    gcs: int
    natnet_command: int
    natnet_data: int

    @staticmethod
    def free() -> "SimPorts":
        return SimPorts(*free_loopback_ports(4))

    @staticmethod
    def free_with_control() -> "tuple[SimPorts, int]":
        """Free simulator ports and a fifth free UDP port for its control channel, all distinct."""
        *ports, control_port = free_loopback_ports(5)
        return SimPorts(*ports), control_port
