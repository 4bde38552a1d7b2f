"""Byte links to an autopilot or a ground station, named by URL as MAVSDK names them.

    udpin://[host]:port        listen on host:port (default 0.0.0.0).  Until ``lock(addr)`` it hears
                               everyone and answers only ``candidate`` addresses (senders of a valid
                               MAVLink packet, so that a signing peer can learn our timestamp; before
                               the autopilot is found a connection sends nothing but heartbeats);
                               the connection then locks it onto the address
                               the autopilot's first heartbeat came from (this is how a companion meets
                               PX4 SITL / ``asv sim`` on 14540).  Once locked it hears and answers only
                               that address and the ``allowed_peers`` (e.g. a GCS); other senders are
                               counted (``foreign_datagrams``) and handed to ``on_foreign``, never
                               delivered as traffic and never answered.  pymavlink's udpin answers
                               whoever sent last: one stranger's packet would take the link.
    udpout://host:port         send to host:port from an ephemeral port; take replies there, and only
                               from there (other senders are counted as foreign, as for udpin)
    tcpout://host:port         connect to a TCP server; reconnect when it drops
    serial:///dev/ttyACM0:921600   a serial port at a baud rate (termios, raw 8N1)

Consumes: a URL.  Produces: ``Link`` objects that deliver received byte chunks to a callback from
the asyncio loop (``loop.add_reader``/datagram endpoints: no threads) and send bytes without blocking.
The MAVLink framing, signing and logging live in ``connection``; links only move bytes.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
from dataclasses import dataclass
from typing import Callable

from mavlink_bridge.errors import LinkError, LinkUrlError
from mavlink_bridge.aio import cancel_and_wait

OnBytes = Callable[[bytes], None]

_SCHEMES = ("udpin", "udpout", "tcpout", "serial")


@dataclass(frozen=True, slots=True)
class LinkUrl:
    scheme: str           # udpin | udpout | tcpout | serial
    host: str = ""        # udp/tcp host ("" for udpin = all interfaces); serial: device path
    port: int = 0         # udp/tcp port; serial: baud rate

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.host}:{self.port}"
        return f"{self.scheme}://{self.host}:{self.port}"


def parse_link_url(url: str) -> LinkUrl:
    """Parse a link URL; ``LinkUrlError`` names what is wrong."""
    if not isinstance(url, str) or "://" not in url:
        raise LinkUrlError(f"link URL {url!r}: expected scheme://..., one of {', '.join(s + '://' for s in _SCHEMES)}")
    scheme, rest = url.split("://", 1)
    scheme = scheme.lower()
    if scheme not in _SCHEMES:
        raise LinkUrlError(f"link URL {url!r}: unknown scheme {scheme!r} (use {', '.join(_SCHEMES)})")
    if ":" not in rest:
        what = "baud rate" if scheme == "serial" else "port"
        raise LinkUrlError(f"link URL {url!r}: missing :{what}")
    host, port_s = rest.rsplit(":", 1)
    try:
        port = int(port_s)
    except ValueError:
        raise LinkUrlError(f"link URL {url!r}: {port_s!r} is not a number") from None
    if scheme == "serial":
        if not host.startswith("/"):
            raise LinkUrlError(f"link URL {url!r}: serial device must be an absolute path (serial:///dev/ttyX:baud)")
        if port not in _BAUDS:
            raise LinkUrlError(f"link URL {url!r}: unsupported baud rate {port} (use one of {sorted(_BAUDS)})")
        return LinkUrl(scheme, host, port)
    if not 0 < port < 65536:
        raise LinkUrlError(f"link URL {url!r}: port {port} out of range 1..65535")
    if scheme in ("udpout", "tcpout") and not host:
        raise LinkUrlError(f"link URL {url!r}: {scheme} needs a host")
    return LinkUrl(scheme, host, port)


class Link:
    """A byte pipe.  ``await open(on_bytes)``, ``send(data)``, ``await close()``."""

    url: LinkUrl

    def __init__(self, url: LinkUrl):
        self.url = url
        self.bytes_in = 0
        self.bytes_out = 0
        self.send_errors = 0
        self.source = None               # datagram links: who sent the bytes being delivered
        self.foreign_datagrams = 0       # datagram links: refused senders
        self.on_foreign = None

    async def open(self, on_bytes: OnBytes) -> None:
        raise NotImplementedError

    def lock(self, addr) -> None:
        """Keep to the peer that sent the bytes being delivered (datagram links; a no-op for streams)."""

    def candidate(self, addr) -> None:
        """Before ``lock``: ``addr`` sent a valid packet and may hear our heartbeats (datagram links)."""

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    @property
    def can_send(self) -> bool:
        return True

    @property
    def thread_safe_send(self) -> bool:
        """``send`` may be called from another thread (UDP and serial: one system call per packet)."""
        return False

    async def close(self) -> None:
        raise NotImplementedError


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, link: "UdpLink"):
        self.link = link

    def datagram_received(self, data: bytes, addr) -> None:
        self.link._received(data, addr)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable etc.: the peer is not up yet
        self.link.send_errors += 1


Addr = tuple[str, int]


def parse_peer(text: str) -> Addr:
    """``"HOST:PORT"`` (an IPv4 address; port 1..65535) -> ``(host, port)``; ``LinkUrlError`` otherwise."""
    if not isinstance(text, str) or text.count(":") != 1:
        raise LinkUrlError(f"peer {str(text)[:60]!r}: expected HOST:PORT, e.g. 127.0.0.1:14550")
    host, port_s = text.split(":")
    try:
        socket.inet_aton(host)
        if host.count(".") != 3:
            raise OSError
    except OSError:
        raise LinkUrlError(f"peer {text[:60]!r}: {host[:40]!r} is not an IPv4 address") from None
    try:
        port = int(port_s)
    except ValueError:
        raise LinkUrlError(f"peer {text[:60]!r}: {port_s[:20]!r} is not a number") from None
    if not 0 < port < 65536:
        raise LinkUrlError(f"peer {text[:60]!r}: port {port} out of range 1..65535")
    return (host, port)


class UdpLink(Link):
    """udpin (bind; locked onto one autopilot address plus allowed peers) or udpout (a fixed peer)."""

    def __init__(self, url: LinkUrl, *, peer_timeout_s: float = 5.0, allowed_peers: tuple[Addr, ...] = (),
                 on_foreign: Callable[[bytes, Addr], None] | None = None):
        super().__init__(url)
        self._transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None
        self._on_bytes: OnBytes | None = None
        self.peer_timeout_s = peer_timeout_s
        self.peer: Addr | None = None if url.scheme == "udpin" else (url.host, url.port)
        self.locked: Addr | None = None                    # udpin: the autopilot's address once known
        self.allowed_peers: frozenset[Addr] = frozenset(allowed_peers)
        self._allowed_heard: dict[Addr, float] = {}        # allowed peer -> last heard (monotonic)
        self.source: Addr | None = None                    # sender of the datagram being delivered
        self.on_foreign = on_foreign
        self.foreign_datagrams = 0                         # from neither the locked peer nor an allowed one
        self.foreign_last: Addr | None = None
        self._candidates: dict[Addr, float] = {}           # before the lock: valid senders -> last heard

    async def open(self, on_bytes: OnBytes) -> None:
        loop = asyncio.get_running_loop()
        self._on_bytes = on_bytes
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.url.scheme == "udpin":
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((self.url.host or "0.0.0.0", self.url.port))
            else:
                sock.bind(("0.0.0.0", 0))
                # replies count only from the peer's address (resolved once): others are foreign
                self.peer = (socket.gethostbyname(self.url.host), self.url.port)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise LinkError(f"{self.url}: cannot open: {exc.strerror or exc}") from None
        self._transport, _ = await loop.create_datagram_endpoint(lambda: _Datagram(self), sock=sock)
        self._sock = sock

    @property
    def local_port(self) -> int:
        if self._transport is None:
            return 0
        return self._transport.get_extra_info("sockname")[1]

    def lock(self, addr: Addr | None) -> None:
        """Hear and answer only ``addr`` (and the allowed peers) from now on (udpin)."""
        if self.url.scheme != "udpin" or addr is None:
            return
        self.locked = self.peer = (addr[0], addr[1])
        self._candidates.clear()

    def candidate(self, addr: Addr | None) -> None:
        if self.url.scheme != "udpin" or addr is None or self.locked is not None:
            return
        now = time.monotonic()
        self._candidates[addr] = now
        if len(self._candidates) > 16:
            self._candidates = dict(sorted(self._candidates.items(), key=lambda kv: -kv[1])[:16])

    def _received(self, data: bytes, addr) -> None:
        a = (addr[0], addr[1])
        if self.url.scheme == "udpin":
            if a in self.allowed_peers:
                self._allowed_heard[a] = time.monotonic()
            elif self.locked is not None and a != self.locked:
                self._refuse(data, a)
                return
        elif a != self.peer:            # udpout: only the peer we send to may answer
            self._refuse(data, a)
            return
        self.bytes_in += len(data)
        self.source = a
        if self._on_bytes is not None:
            self._on_bytes(data)

    def _refuse(self, data: bytes, a: Addr) -> None:
        self.foreign_datagrams += 1
        self.foreign_last = a
        if self.on_foreign is not None:
            self.on_foreign(data, a)

    def _targets(self) -> list[Addr]:
        if self.url.scheme != "udpin":
            return [self.peer] if self.peer is not None else []
        now = time.monotonic()
        out = [self.locked] if self.locked is not None else \
            [a for a, t in list(self._candidates.items()) if now - t <= self.peer_timeout_s]
        if self._allowed_heard:
            out += [a for a, t in list(self._allowed_heard.items()) if now - t <= self.peer_timeout_s]
        return out

    @property
    def can_send(self) -> bool:
        return self._transport is not None and bool(self._targets())

    @property
    def thread_safe_send(self) -> bool:
        return True

    def send(self, data: bytes) -> None:
        # straight to the non-blocking socket (not the transport's buffer): thread-safe, and a datagram
        # that would block is dropped and counted - a stale setpoint is worth nothing later
        sock = self._sock
        targets = self._targets() if sock is not None else []
        if not targets:
            self.send_errors += 1
            return
        for addr in targets:
            try:
                sock.sendto(data, addr)
                self.bytes_out += len(data)
            except OSError:
                self.send_errors += 1

    async def close(self) -> None:
        self._sock = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class TcpLink(Link):
    """tcpout: a TCP client that reconnects (every ``retry_s``) while open."""

    def __init__(self, url: LinkUrl, retry_s: float = 1.0):
        super().__init__(url)
        self.retry_s = retry_s
        self._writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task | None = None
        self._closing = False
        self.connects = 0

    async def open(self, on_bytes: OnBytes) -> None:
        try:
            await self._connect()
        except OSError as exc:
            raise LinkError(f"{self.url}: cannot connect: {exc.strerror or exc}") from None
        self._task = asyncio.get_running_loop().create_task(self._run(on_bytes))

    async def _connect(self) -> asyncio.StreamReader:
        reader, writer = await asyncio.open_connection(self.url.host, self.url.port)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._reader, self._writer = reader, writer
        self.connects += 1
        return reader

    async def _run(self, on_bytes: OnBytes) -> None:
        reader = self._reader
        while not self._closing:
            try:
                data = await reader.read(65536)
            except (OSError, asyncio.IncompleteReadError):
                data = b""
            if data:
                self.bytes_in += len(data)
                on_bytes(data)
                continue
            self._writer = None
            while not self._closing:
                await asyncio.sleep(self.retry_s)
                try:
                    reader = await self._connect()
                    break
                except OSError:
                    continue

    @property
    def can_send(self) -> bool:
        return self._writer is not None

    def send(self, data: bytes) -> None:
        if self._writer is None:
            self.send_errors += 1
            return
        try:
            self._writer.write(data)
            self.bytes_out += len(data)
        except (OSError, RuntimeError):
            self.send_errors += 1

    async def close(self) -> None:
        self._closing = True
        await cancel_and_wait(self._task)
        if self._writer is not None:
            self._writer.close()
            self._writer = None


_BAUDS = {9600: "B9600", 19200: "B19200", 38400: "B38400", 57600: "B57600", 115200: "B115200",
          230400: "B230400", 460800: "B460800", 500000: "B500000", 921600: "B921600",
          1000000: "B1000000", 1500000: "B1500000", 2000000: "B2000000", 3000000: "B3000000"}


class SerialLink(Link):
    """A serial port in raw 8N1 mode at the URL's baud rate, read with ``loop.add_reader``."""

    def __init__(self, url: LinkUrl):
        super().__init__(url)
        self._fd: int | None = None

    async def open(self, on_bytes: OnBytes) -> None:
        import termios
        import tty

        try:
            fd = os.open(self.url.host, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise LinkError(f"{self.url}: cannot open: {exc.strerror}") from None
        try:
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            speed = getattr(termios, _BAUDS[self.url.port])
            attrs[4] = attrs[5] = speed
            attrs[2] = (attrs[2] & ~termios.CRTSCTS) | termios.CLOCAL | termios.CREAD
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except (termios.error, OSError) as exc:
            os.close(fd)
            raise LinkError(f"{self.url}: not a usable serial port: {exc}") from None
        self._fd = fd

        def readable() -> None:
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                return
            except OSError:
                data = b""
            if data:
                self.bytes_in += len(data)
                on_bytes(data)

        asyncio.get_running_loop().add_reader(fd, readable)

    @property
    def thread_safe_send(self) -> bool:
        return True

    def send(self, data: bytes) -> None:
        if self._fd is None:
            self.send_errors += 1
            return
        try:
            os.write(self._fd, data)
            self.bytes_out += len(data)
        except OSError:
            self.send_errors += 1

    async def close(self) -> None:
        if self._fd is not None:
            try:
                asyncio.get_running_loop().remove_reader(self._fd)
            except RuntimeError:
                pass
            os.close(self._fd)
            self._fd = None


def make_link(url: str | LinkUrl, *, allowed_peers: tuple[Addr, ...] = ()) -> Link:
    """A link for ``url``; ``allowed_peers`` (udpin only): addresses besides the autopilot heard and answered."""
    u = parse_link_url(url) if isinstance(url, str) else url
    if u.scheme in ("udpin", "udpout"):
        return UdpLink(u, allowed_peers=allowed_peers)
    if u.scheme == "tcpout":
        return TcpLink(u)
    return SerialLink(u)
