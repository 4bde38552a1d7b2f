"""Links and routing: a GCS forward beside the autopilot link (several links at once), a tcpout link
that reconnects, TIMESYNC.  The autopilot is the in-test responder (a test double) over real UDP."""

from __future__ import annotations

import asyncio
import os
import socket

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mavlink_bridge import System  # noqa: E402
from mavlink_bridge.links import TcpLink, parse_link_url  # noqa: E402
from mavlink_bridge.responder import Responder  # noqa: E402
from tests.conftest import free_tcp_port, free_udp_port  # noqa: E402


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


def test_gcs_forward_both_ways():
    port, gcs_port = free_udp_port(), free_udp_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.setblocking(False)
    gmav = mavlink.MAVLink(None, 255, 190)
    gmav.robust_parsing = True

    async def main():
        with Responder(port) as r:
            s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5)
            try:
                await s.add_forward(f"udpout://127.0.0.1:{gcs_port}")
                loop = asyncio.get_running_loop()
                seen = []
                deadline = loop.time() + 5
                while loop.time() < deadline and not any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
                                                         for m in seen):
                    await asyncio.sleep(0.05)
                    try:
                        data, addr = gcs.recvfrom(65536)
                    except BlockingIOError:
                        continue
                    seen += gmav.parse_buffer(data) or []
                assert any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 for m in seen)
                # the GCS asks the autopilot for a parameter through the companion
                gcs.sendto(gmav.param_request_read_encode(1, 1, b"SYS_AUTOSTART", -1).pack(gmav), addr)
                deadline = loop.time() + 5
                value = None
                while loop.time() < deadline and value is None:
                    await asyncio.sleep(0.02)
                    try:
                        data, _ = gcs.recvfrom(65536)
                    except BlockingIOError:
                        continue
                    for m in gmav.parse_buffer(data) or []:
                        if m.get_type() == "PARAM_VALUE":
                            value = m
                assert value is not None and value.param_id == "SYS_AUTOSTART"
                assert r.log.messages.get("PARAM_REQUEST_READ", 0) >= 1
            finally:
                await s.close()

    try:
        run(main())
    finally:
        gcs.close()


def test_tcpout_link_moves_bytes_and_reconnects():
    port = free_tcp_port()

    async def main():
        got_server = []
        conns = []

        async def serve(reader, writer):
            conns.append(writer)
            writer.write(b"hello")
            await writer.drain()
            got_server.append(await reader.read(100))

        server = await asyncio.start_server(serve, "127.0.0.1", port)
        link = TcpLink(parse_link_url(f"tcpout://127.0.0.1:{port}"), retry_s=0.1)
        got = []
        await link.open(got.append)
        await asyncio.sleep(0.2)
        link.send(b"ping")
        await asyncio.sleep(0.2)
        assert b"".join(got) == b"hello" and got_server == [b"ping"]
        conns[0].close()                    # the server drops us: the link reconnects by itself
        await asyncio.sleep(0.6)
        assert link.connects == 2 and b"".join(got) == b"hellohello"
        await link.close()
        server.close()
        await server.wait_closed()

    run(main())


def test_timesync_estimates_offset_and_rtt():
    port = free_udp_port()

    async def main():
        with Responder(port):
            s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5)
            try:
                for _ in range(5):
                    s.timesync.request()
                    await asyncio.sleep(0.05)
                return s.timesync.exchanges, s.timesync.rtt_s, s.timesync.offset_ns
            finally:
                await s.close()

    n, rtt, offset = run(main())
    # the responder's clock is time.monotonic(), the bridge's default clock too: offset ~ 0
    assert n >= 3 and rtt > 0 and abs(offset) < 1e9      # same clock on both sides: they agree


def test_serial_link_over_a_pty_and_bad_device_is_a_clear_error(tmp_path):
    """A pseudo-terminal stands in for a serial port (the only serial device a test machine has)."""
    import pytest

    from mavlink_bridge.errors import LinkError
    from mavlink_bridge.links import SerialLink

    master, slave = os.openpty()
    name = os.ttyname(slave)

    async def main():
        link = SerialLink(parse_link_url(f"serial://{name}:921600"))
        got = []
        await link.open(got.append)
        link.send(b"\xfd ping")
        await asyncio.sleep(0.1)
        assert os.read(master, 100) == b"\xfd ping"
        os.write(master, b"pong")
        await asyncio.sleep(0.1)
        assert b"".join(got) == b"pong"
        await link.close()
        with pytest.raises(LinkError, match="cannot open"):
            await SerialLink(parse_link_url(f"serial://{tmp_path}/nope:57600")).open(got.append)
        plain = tmp_path / "plain"
        plain.write_text("x")
        with pytest.raises(LinkError, match="not a usable serial port"):
            await SerialLink(parse_link_url(f"serial://{plain}:57600")).open(got.append)

    try:
        run(main())
    finally:
        os.close(master)
        os.close(slave)


def test_udpin_sends_to_every_recent_peer():
    """Like MAVSDK's udpin: two senders on our port (an autopilot and, say, a second vehicle process
    during a restart) both hear our heartbeat."""
    port = free_udp_port()

    async def main():
        with Responder(port) as r1, Responder(port, sysid=2) as r2:
            s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5)
            try:
                loop = asyncio.get_running_loop()
                end = loop.time() + 5
                while loop.time() < end and not (r1.log.messages.get("HEARTBEAT") and r2.log.messages.get("HEARTBEAT")):
                    await asyncio.sleep(0.1)
                return r1.log.messages.get("HEARTBEAT", 0), r2.log.messages.get("HEARTBEAT", 0), s.conn.target_system
            finally:
                await s.close()

    hb1, hb2, target = run(main())
    assert hb1 > 0 and hb2 > 0 and target in (1, 2)
