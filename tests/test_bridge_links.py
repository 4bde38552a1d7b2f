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


def test_udpin_locks_onto_its_autopilot_and_answers_no_stranger():
    """Two autopilot-looking senders on our port: the link keeps to the one it connected to; the other
    (a second system id, another address) hears nothing from us and is counted, never followed."""
    port = free_udp_port()

    async def main():
        with Responder(port) as r1:
            s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5, expect_sysid=1)
            events = []
            s.on_event(events.append)
            try:
                with Responder(port, sysid=2) as r2:
                    await asyncio.sleep(1.5)
                    return (r1.log.messages.get("HEARTBEAT", 0), r2.log.messages.get("HEARTBEAT", 0),
                            s.conn.target_system, s.link_health.foreign_packets, s.conn.link.locked,
                            [e.kind.value for e in events])
            finally:
                await s.close()

    hb1, hb2, target, foreign, locked, kinds = run(main())
    assert hb1 > 0 and hb2 == 0 and target == 1
    assert foreign >= 3 and "foreign_packet" in kinds and locked[0] == "127.0.0.1"


def test_udpin_allowed_peer_is_heard_and_answered():
    port, gcs_port = free_udp_port(), free_udp_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(0.2)
    gmav = mavlink.MAVLink(None, 255, 190)

    async def main():
        with Responder(port):
            s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5,
                                     allowed_peers=(f"127.0.0.1:{gcs_port}",), allowed_sysids=(255,))
            try:
                got = []
                s.conn.subscribe("HEARTBEAT", lambda m: got.append(m.get_srcSystem()))
                hb = gmav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gmav)
                gcs.sendto(hb, ("127.0.0.1", port))
                await asyncio.sleep(1.5)
                heard = await asyncio.to_thread(lambda: gcs.recvfrom(4096)[0])
                return got, heard, s.link_health.foreign_packets
            finally:
                await s.close()

    got, heard, foreign = run(main())
    gcs.close()
    assert 255 in got and heard and foreign == 0


def test_peer_addresses_are_checked():
    import pytest
    from mavlink_bridge.errors import LinkUrlError
    from mavlink_bridge.links import parse_peer
    assert parse_peer("127.0.0.1:14550") == ("127.0.0.1", 14550)
    for bad in ("garbage", "127.0.0.1", "1.2.3:5", "127.0.0.1:0", "127.0.0.1:x", "h:1:2"):
        with pytest.raises(LinkUrlError):
            parse_peer(bad)


def test_a_lost_autopilot_restarted_on_a_new_port_is_followed_a_stranger_is_not():
    """The lock moves only when the link is lost and the same autopilot (system and component id)
    speaks from a new address; another system id from a new address never takes it."""
    port = free_udp_port()

    async def main():
        r1 = Responder(port).__enter__()
        s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5, link_timeout_s=1.0)
        events = []
        s.on_event(events.append)
        try:
            first = s.conn.link.locked
            r1.__exit__(None, None, None)
            with Responder(port, sysid=9):                 # a stranger while the link is being lost
                loop = asyncio.get_running_loop()
                end = loop.time() + 5
                while loop.time() < end and s.conn.link_ok:
                    await asyncio.sleep(0.05)
                await asyncio.sleep(0.5)
                assert not s.conn.link_ok and s.conn.link.locked == first
                with Responder(port) as r2:                 # the autopilot again, from a new port
                    end = loop.time() + 5
                    while loop.time() < end and not s.conn.link_ok:
                        await asyncio.sleep(0.05)
                    await asyncio.sleep(0.5)
                    return first, s.conn.link.locked, s.conn.link_ok, r2.log.messages.get("HEARTBEAT", 0), \
                        [e.kind.value for e in events], s.conn.target_system
        finally:
            await s.close()

    first, now, ok, hb2, kinds, target = run(main())
    assert ok and now != first and hb2 > 0 and target == 1
    assert "link_lost" in kinds and "autopilot_moved" in kinds and "link_regained" in kinds


def test_udpout_takes_replies_only_from_its_peer():
    port = free_udp_port()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", port))
    peer.settimeout(2)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))

    async def main():
        from mavlink_bridge.links import UdpLink
        got = []
        link = UdpLink(parse_link_url(f"udpout://localhost:{port}"))
        await link.open(got.append)
        try:
            link.send(b"hello")
            data, addr = await asyncio.to_thread(peer.recvfrom, 64)
            peer.sendto(b"from-peer", addr)
            other.sendto(b"from-other", addr)
            await asyncio.sleep(0.2)
            return data, got, link.foreign_datagrams
        finally:
            await link.close()

    data, got, foreign = run(main())
    peer.close()
    other.close()
    assert data == b"hello" and got == [b"from-peer"] and foreign == 1
