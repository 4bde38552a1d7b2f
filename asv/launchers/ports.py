"""Free local ports for child processes (the OS picks; a short race is possible and harmless on loopback)."""

from __future__ import annotations

import socket


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct free UDP ports."""
    out: list[int] = []
    while len(out) < n:
        p = free_udp_port()
        if p not in out:
            out.append(p)
    return out
