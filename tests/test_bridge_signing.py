"""MAVLink 2 signing between the bridge and an in-test pymavlink peer over real UDP.

``asv sim`` does not implement signing, so the peer here is a test double (mavlink_bridge.responder and
hand-made packets): signed traffic accepted, unsigned / wrongly signed / replayed packets refused, the
whitelist honoured, the signing timestamp persisted and monotonic across restarts."""

from __future__ import annotations

import asyncio
import socket

import pytest

from mavlink_bridge import CommandError, CommandTimeout, ConnectTimeout, SigningError, System
from mavlink_bridge.responder import Responder
from mavlink_bridge.signing import Signing, key_from_hex, key_from_passphrase, load_key_file, signing_timestamp_now
from asv_common.mavlink import mavlink
from tests.conftest import free_udp_port

KEY = key_from_passphrase("asv test key")
OTHER = key_from_passphrase("not the key")


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


def _signing(tmp_path, **kw) -> Signing:
    return Signing(KEY, link_id=3, timestamp_path=tmp_path / "sig_ts", **kw)


def test_keys_are_checked(tmp_path):
    with pytest.raises(SigningError):
        key_from_hex("abcd")
    with pytest.raises(SigningError):
        Signing(b"short")
    p = tmp_path / "key.hex"
    p.write_text(KEY.hex() + "\n")
    assert load_key_file(p) == KEY
    p.write_text("zz" * 32)
    with pytest.raises(SigningError, match="key.hex"):
        load_key_file(p)


def test_signed_both_ways_accepted(tmp_path):
    port = free_udp_port()

    async def main():
        with Responder(port, signing_key=KEY) as r:
            sysm = await System.connect(f"udpin://127.0.0.1:{port}", signing=_signing(tmp_path), timeout_s=5)
            try:
                await sysm.action.arm()
                assert r.armed and r.log.rejected == 0
                assert sysm.conn.signing.refused == 0
            finally:
                await sysm.close()

    run(main())


def test_unsigned_and_wrong_key_refused_whitelist_passes(tmp_path):
    port = free_udp_port()

    async def main():
        # an unsigned autopilot: its heartbeats are refused, so it is never discovered
        with Responder(port) as r:
            with pytest.raises(ConnectTimeout):
                await System.connect(f"udpin://127.0.0.1:{port}", signing=_signing(tmp_path), timeout_s=1.0)
        # a peer signing with another key: refused too
        with Responder(port, signing_key=OTHER):
            with pytest.raises(ConnectTimeout):
                await System.connect(f"udpin://127.0.0.1:{port}", signing=_signing(tmp_path), timeout_s=1.0)
        # a signed vehicle refuses an unsigned companion's commands; nothing moves
        with Responder(port, signing_key=KEY) as r:
            sysm = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5)   # we sign nothing
            try:
                with pytest.raises((CommandError, CommandTimeout)):
                    await sysm.action.arm()
                assert not r.armed and r.log.rejected > 0
            finally:
                await sysm.close()

    run(main())


def _peer_packets(key: bytes, link_id: int, ts: int):
    """A MAVLink object that signs like an autopilot (sysid 1, compid 1) with a chosen timestamp."""
    out = []

    class F:
        def write(self, b):
            out.append(bytes(b))

    mav = mavlink.MAVLink(F(), srcSystem=1, srcComponent=1)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = ts
    return mav, out


def test_replayed_packets_refused(tmp_path):
    port = free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    async def main():
        sig = _signing(tmp_path)
        task = asyncio.ensure_future(System.connect(f"udpin://127.0.0.1:{port}", signing=sig, timeout_s=5))
        await asyncio.sleep(0.3)
        now = signing_timestamp_now()
        mav, out = _peer_packets(KEY, 1, now)
        hb = lambda: mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                          mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3 << 16, 3)
        mav.send(hb())
        sock.sendto(out[-1], ("127.0.0.1", port))
        sysm = await task
        try:
            mav.send(mav.statustext_encode(4, b"fresh"))
            fresh = out[-1]
            sock.sendto(fresh, ("127.0.0.1", port))
            await sysm.wait_for(lambda s: any(t.text == "fresh" for t in s.status_texts), 3)
            refused0 = sig.refused
            # replay the same bytes (same timestamp): refused
            sock.sendto(fresh, ("127.0.0.1", port))
            # an old recorded packet (lower timestamp) arriving later: refused
            old_mav, old_out = _peer_packets(KEY, 1, now - 50)
            old_mav.send(old_mav.statustext_encode(4, b"replayed"))
            sock.sendto(old_out[-1], ("127.0.0.1", port))
            # a tampered packet (payload changed after signing): refused
            mav.send(mav.statustext_encode(4, b"tamper"))
            bad = bytearray(out[-1])
            bad[12] ^= 0x20
            sock.sendto(bytes(bad), ("127.0.0.1", port))
            # a forged packet (wrong key) with a far-future timestamp must not lock the real sender out
            forger, fout = _peer_packets(OTHER, 1, now + 10**12)
            forger.send(forger.statustext_encode(4, b"forged"))
            sock.sendto(fout[-1], ("127.0.0.1", port))
            mav.send(mav.statustext_encode(4, b"later"))
            sock.sendto(out[-1], ("127.0.0.1", port))
            await sysm.wait_for(lambda s: any(t.text == "later" for t in s.status_texts), 3)
            texts = [t.text for t in sysm.state.status_texts]
            assert texts.count("fresh") == 1 and "replayed" not in texts and "forged" not in texts
            assert not any("amper" in t or "AMPER" in t.upper() for t in texts)   # tampered one refused
            assert sig.refused >= refused0 + 3
        finally:
            await sysm.close()

    try:
        run(main())
    finally:
        sock.close()


def test_radio_status_whitelisted_unsigned(tmp_path):
    port = free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    async def main():
        sig = _signing(tmp_path)
        task = asyncio.ensure_future(System.connect(f"udpin://127.0.0.1:{port}", signing=sig, timeout_s=5))
        await asyncio.sleep(0.3)
        mav, out = _peer_packets(KEY, 1, signing_timestamp_now())
        mav.send(mav.heartbeat_encode(2, 12, 1, 3 << 16, 3))
        sock.sendto(out[-1], ("127.0.0.1", port))
        sysm = await task
        try:
            seen = []
            sysm.conn.subscribe("RADIO_STATUS", seen.append)
            sysm.conn.subscribe("STATUSTEXT", seen.append)
            plain, pout = _peer_packets(b"", 0, 0)
            plain.signing.secret_key = None
            plain.signing.sign_outgoing = False
            plain.send(plain.radio_status_encode(200, 180, 90, 10, 20, 0, 0))
            plain.send(plain.statustext_encode(4, b"unsigned text"))
            for pkt in pout:
                sock.sendto(pkt, ("127.0.0.1", port))
            await asyncio.sleep(0.3)
            assert [m.get_type() for m in seen] == ["RADIO_STATUS"]
        finally:
            await sysm.close()

    try:
        run(main())
    finally:
        sock.close()


def test_signing_timestamp_persists_and_stays_monotonic(tmp_path):
    port = free_udp_port()
    ts_file = tmp_path / "sig_ts"
    future = signing_timestamp_now() + 10_000_000       # as if the clock had been ahead by 100 s
    ts_file.write_text(f"{future}\n")

    async def main():
        with Responder(port, signing_key=KEY):
            sig = Signing(KEY, link_id=3, timestamp_path=ts_file)
            sysm = await System.connect(f"udpin://127.0.0.1:{port}", signing=sig, timeout_s=5)
            first = sig.timestamp
            await sysm.action.arm()
            await sysm.close()
            return first

    first = run(main())
    assert first > future                                # never below what was persisted
    saved = int(ts_file.read_text())
    assert saved >= first
    again = Signing(KEY, timestamp_path=ts_file)
    assert again.initial_timestamp() > saved
    ts_file.write_text("garbage")
    with pytest.raises(SigningError, match="sig_ts"):
        Signing(KEY, timestamp_path=ts_file).initial_timestamp()


def test_with_signing_only_a_signed_heartbeat_moves_the_link_lock(tmp_path):
    """A lost signed autopilot: an unsigned heartbeat with its ids from a new address does not take the
    link (the signature is the proof); the real one, signed, restarted on a new port, does."""
    port = free_udp_port()

    async def main():
        r1 = Responder(port, signing_key=KEY).__enter__()
        s = await System.connect(f"udpin://127.0.0.1:{port}", signing=_signing(tmp_path), timeout_s=5,
                                 link_timeout_s=1.0)
        kinds = []
        s.on_event(lambda e: kinds.append(e.kind.value))
        loop = asyncio.get_running_loop()
        try:
            first = s.conn.link.locked
            r1.__exit__(None, None, None)
            with Responder(port):                       # same ids, unsigned
                end = loop.time() + 5
                while loop.time() < end and s.conn.link_ok:
                    await asyncio.sleep(0.05)
                await asyncio.sleep(1.0)
                spoof_took = s.conn.link.locked != first or s.conn.link_ok
            with Responder(port, signing_key=KEY):
                end = loop.time() + 5
                while loop.time() < end and not s.conn.link_ok:
                    await asyncio.sleep(0.05)
                return spoof_took, s.conn.link_ok, s.conn.link.locked != first, kinds
        finally:
            await s.close()

    spoof_took, ok, moved, kinds = run(main())
    assert not spoof_took
    assert ok and moved and kinds.count("autopilot_moved") == 1
