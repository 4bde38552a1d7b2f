"""Free local ports for child processes (the OS picks; a short race is possible and harmless on loopback).

A launcher of many processes (``asv fleet``: a router, N sims and N companions, three or four ports each) asks
for dozens of ports before any child has bound its own: the OS may hand the same free port out twice in that
time.  So a port handed out once by this process is never handed out again by it (per protocol), and the
ports of one fleet never clash with each other.
"""

from __future__ import annotations

import socket
import threading

_given: dict[int, set[int]] = {socket.SOCK_DGRAM: set(), socket.SOCK_STREAM: set()}
_lock = threading.Lock()


def _free(kind: int) -> int:
    with _lock:
        for _ in range(1000):
            with socket.socket(socket.AF_INET, kind) as s:
                s.bind(("127.0.0.1", 0))
                port = s.getsockname()[1]
            if port not in _given[kind]:
                _given[kind].add(port)
                return port
    raise OSError("no free port the OS would give that this process has not handed out already")


def free_udp_port() -> int:
    return _free(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    return _free(socket.SOCK_STREAM)


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct free UDP ports."""
    return [free_udp_port() for _ in range(n)]
