"""One MAVLink connection over one link: framing, signing, .tlog recording, dispatch, heartbeats,
autopilot discovery and link-loss detection.

Consumes: a ``Link`` (bytes), our system/component ids, an optional ``Signing`` and ``TlogWriter``.
Produces: parsed messages dispatched to subscribers (``subscribe(type, fn)``, ``await wait_message``),
``send(msg)`` / ``send_raw(packet)``, bridge events, link statistics.  Every packet in both directions
(good packets only) is written to the .tlog with a unix-µs timestamp.

Who may talk: the first autopilot heartbeat (compid 1; from ``expect_sysid`` if given) locks the link onto
its sender (``Link.lock``: a udpin link then hears and answers only that address and its allowed peers).
After that, packets from other addresses (``on_foreign``) and from other system ids on the autopilot's
address (unless in ``allowed_sysids``) are counted in ``foreign_packets`` and reported as rate-limited
``foreign_packet`` events, never dispatched, never answered.  Only when the link is lost may a heartbeat
of the same autopilot (system and component id) from a new address move the lock there (an autopilot
restarted on a new port; ``autopilot_moved`` event).  Without signing this is a filter, not a proof.

Timing: heartbeats out (1 Hz, MAV_TYPE_ONBOARD_CONTROLLER) and the link-loss timeout run on wall time
(``time.monotonic``): they are network facts, independent of a simulation's speed.  Event and state
timestamps use the injected clock (``now_s()``), so the companion reads them in its own time base.
Spec: MAVLink 2 (https://mavlink.io/en/guide/serialization.html), heartbeat/connection protocol
(https://mavlink.io/en/services/heartbeat.html).
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import defaultdict
from typing import Any, Callable, Protocol

from asv_common.mavlink import mavlink
from mavlink_bridge.links import Link
from mavlink_bridge.signing import Signing
from mavlink_bridge.tlog import TlogWriter
from mavlink_bridge.types import BridgeEvent, EventKind

Handler = Callable[[Any], None]


class BridgeClock(Protocol):
    def now_s(self) -> float: ...

    async def sleep(self, seconds: float) -> None: ...


class MonotonicClock:
    """The default clock: wall-clock monotonic seconds."""

    def now_s(self) -> float:
        return time.monotonic()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds))


class _LinkFile:
    """The file pymavlink's MAVLink.send() writes packed messages to."""

    def __init__(self, conn: "MavConnection"):
        self.conn = conn

    def write(self, buf: bytes) -> None:
        self.conn._write(bytes(buf))


class MavConnection:
    """A MAVLink endpoint on one link.  ``await open()``, ``send(msg)``, ``await close()``."""

    def __init__(self, link: Link, *, sysid: int = 245, compid: int = 191, signing: Signing | None = None,
                 tlog: TlogWriter | None = None, clock: BridgeClock | None = None,
                 heartbeat_hz: float = 1.0, link_timeout_s: float = 3.0, send_heartbeats: bool = True,
                 on_event: Callable[[BridgeEvent], None] | None = None, expect_sysid: int = 0,
                 allowed_sysids: tuple[int, ...] = ()):
        if not 1 <= sysid <= 255 or not 1 <= compid <= 255:
            raise ValueError(f"sysid and compid must be 1..255, got {sysid}/{compid}")
        if link_timeout_s <= 0 or heartbeat_hz <= 0:
            raise ValueError("link_timeout_s and heartbeat_hz must be > 0")
        self.link = link
        self.sysid = sysid
        self.compid = compid
        self.clock = clock or MonotonicClock()
        self.tlog = tlog
        self.signing = signing
        self.heartbeat_hz = heartbeat_hz
        self.link_timeout_s = link_timeout_s
        self.send_heartbeats = send_heartbeats
        self.mav = mavlink.MAVLink(_LinkFile(self), srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if signing is not None:
            signing.apply(self.mav)
        if not 0 <= expect_sysid <= 255:
            raise ValueError(f"expect_sysid must be 0..255, got {expect_sysid}")
        self.expect_sysid = expect_sysid
        self.allowed_sysids = frozenset(allowed_sysids)
        # a second parser for other senders' datagrams (counted, only a lost autopilot's heartbeat is used)
        self._foreign_mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._foreign_mav.robust_parsing = True
        if signing is not None:
            fs = self._foreign_mav.signing
            fs.secret_key = bytes(signing.key)
            fs.sign_outgoing = False
            fs.allow_unsigned_callback = lambda _mav, _msg_id: False
        self.foreign_packets = 0             # datagrams from strangers + packets of foreign system ids
        self.foreign_by_kind: dict[str, int] = defaultdict(int)   # "address" | "system"
        self.autopilot_moves = 0
        self._subs: dict[str | None, list[Handler]] = defaultdict(list)
        self._raw_subs: list[Callable[[bytes, Any], None]] = []
        self._event_subs: list[Callable[[BridgeEvent], None]] = [on_event] if on_event else []
        self._tasks: list[asyncio.Task] = []
        self._discovered = asyncio.Event()
        self.target_system = 0
        self.target_component = 0
        self.autopilot_type = 0
        self.link_ok = False
        self.last_heartbeat_wall: float | None = None
        self.last_heartbeat_s: float | None = None
        self.received = 0
        self.sent = 0
        self.bad_packets = 0
        self.losses = 0
        self._bad_burst = 0
        self._closed = False
        self._ap_seq: int | None = None      # last sequence number from the autopilot
        self.ap_received = 0                 # packets from the autopilot
        self.ap_lost = 0                     # gaps in its sequence numbers (packets that never came)
        # the MAVLink object (sequence numbers, signing timestamp) and the tlog are shared with a
        # setpoint thread when the streamer runs threaded: one lock around packing, parsing and logging
        self._lock = threading.RLock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread = threading.get_ident()

    # ------------------------------------------------------------------ lifecycle

    async def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        self.link.on_foreign = self._on_foreign
        await self.link.open(self._on_bytes)
        loop = asyncio.get_running_loop()
        if self.send_heartbeats:
            self._tasks.append(loop.create_task(self._heartbeat_loop(), name="mav-heartbeat"))
        self._tasks.append(loop.create_task(self._link_monitor(), name="mav-link-monitor"))

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass
        self._tasks.clear()
        await self.link.close()
        if self.signing is not None:
            self.signing.save()
        if self.tlog is not None:
            self.tlog.flush()

    async def wait_autopilot(self, timeout_s: float) -> None:
        await asyncio.wait_for(self._discovered.wait(), timeout_s)

    # ------------------------------------------------------------------ subscriptions

    def subscribe(self, msg_type: str | None, handler: Handler) -> Callable[[], None]:
        """Call ``handler(msg)`` for each good message of ``msg_type`` (None = every message)."""
        self._subs[msg_type].append(handler)

        def unsubscribe() -> None:
            try:
                self._subs[msg_type].remove(handler)
            except ValueError:
                pass

        return unsubscribe

    def subscribe_raw(self, handler: Callable[[bytes, Any], None]) -> Callable[[], None]:
        """``handler(packet_bytes, msg)`` for every good received packet (used for forwarding)."""
        self._raw_subs.append(handler)
        return lambda: self._raw_subs.remove(handler) if handler in self._raw_subs else None

    def on_event(self, handler: Callable[[BridgeEvent], None]) -> None:
        self._event_subs.append(handler)

    def emit(self, kind: EventKind, **detail) -> None:
        """Tell event listeners (in the event loop; safe to call from another thread)."""
        ev = BridgeEvent(kind, self.clock.now_s(), detail)
        loop = self._loop
        if loop is not None and threading.get_ident() != self._loop_thread:
            try:
                loop.call_soon_threadsafe(self._emit, ev)
            except RuntimeError:      # the loop has closed: nobody is listening any more
                pass
            return
        self._emit(ev)

    def _emit(self, ev: BridgeEvent) -> None:
        for h in list(self._event_subs):
            try:
                h(ev)
            except Exception:  # a broken listener must not break the link
                pass

    async def wait_message(self, msg_type: str, pred: Callable[[Any], bool] | None = None,
                           timeout_s: float = 1.0) -> Any | None:
        """The next ``msg_type`` message for which ``pred`` holds, or None after ``timeout_s`` (wall)."""
        fut: asyncio.Future = asyncio.get_running_loop().create_future()

        def handler(msg) -> None:
            if not fut.done() and (pred is None or pred(msg)):
                fut.set_result(msg)

        unsub = self.subscribe(msg_type, handler)
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except asyncio.TimeoutError:
            return None
        finally:
            unsub()

    # ------------------------------------------------------------------ sending

    def send(self, msg) -> None:
        """Pack (and sign) one message with our ids and send it."""
        with self._lock:
            self.mav.send(msg)

    def _write(self, packet: bytes) -> None:
        self.link.send(packet)
        self.sent += 1
        if self.tlog is not None:
            self.tlog.write(packet)

    def send_raw(self, packet: bytes) -> None:
        """Send an already packed packet unchanged (forwarding another system's traffic)."""
        with self._lock:
            self._write(packet)

    # ------------------------------------------------------------------ receiving

    def _on_bytes(self, data: bytes) -> None:
        try:
            with self._lock:
                msgs = self.mav.parse_buffer(data) or []
        except Exception:  # robust parsing should not raise; never let garbage kill the reader
            self.bad_packets += 1
            msgs = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self._bad(m)
                continue
            self._dispatch(m)

    def _bad(self, m) -> None:
        reason = getattr(m, "reason", "")
        self.bad_packets += 1
        if "signature" in str(reason).lower():
            if not self._discovered.is_set():
                self.link.candidate(self.link.source)    # a signing peer: let it hear our timestamp
            self.emit(EventKind.SIGNATURE_REJECTED, reason=str(reason),
                      refused=self.signing.refused if self.signing else 0)
            return
        self._bad_burst += 1
        if self._bad_burst in (1, 10, 100, 1000) or self._bad_burst % 10000 == 0:
            self.emit(EventKind.BAD_PACKET, reason=str(reason)[:120], count=self.bad_packets)

    def _foreign(self, kind: str, source, sysid: int | None) -> None:
        self.foreign_packets += 1
        self.foreign_by_kind[kind] += 1
        n = self.foreign_packets
        if n in (1, 10, 100, 1000) or n % 10000 == 0:
            src = f"{source[0]}:{source[1]}" if isinstance(source, tuple) else str(source)
            self.emit(EventKind.FOREIGN_PACKET, what=kind, source=src[:64], sysid=sysid, count=n,
                      by_kind=dict(self.foreign_by_kind))

    def _on_foreign(self, data: bytes, addr) -> None:
        """A datagram from an address the link is not locked onto: count it; follow only a lost autopilot."""
        sysid = None
        fm = self._foreign_mav          # each datagram on its own: strangers' fragments never join
        fm.buf, fm.buf_index = bytearray(), 0
        fm.expected_length, fm.have_prefix_error = mavlink.HEADER_LEN_V1 + 2, False
        try:
            msgs = fm.parse_buffer(data) or []
        except Exception:
            msgs = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                continue
            sysid = m.get_srcSystem()
            if (not self.link_ok and m.get_type() == "HEARTBEAT" and self._discovered.is_set()
                    and getattr(self.link, "locked", None) is not None      # a udpin link: it can move
                    and (sysid, m.get_srcComponent()) == (self.target_system, self.target_component)
                    and self._is_autopilot(m)):
                old = self.link.locked
                self.link.lock(addr)
                self.autopilot_moves += 1
                self.emit(EventKind.AUTOPILOT_MOVED, sysid=sysid, old=str(old), new=f"{addr[0]}:{addr[1]}")
                self.link.source = addr
                self._dispatch(m)
                return
        self._foreign("address", addr, sysid)

    def _dispatch(self, m) -> None:
        src_sys = m.get_srcSystem()
        if self.target_system and src_sys != self.target_system and src_sys not in self.allowed_sysids \
                and self.link.source not in getattr(self.link, "allowed_peers", ()):
            self._foreign("system", self.link.source, src_sys)
            return
        if not self._discovered.is_set():
            self.link.candidate(self.link.source)
        self.received += 1
        self._bad_burst = 0
        packet = m.get_msgbuf()
        if self.tlog is not None:
            with self._lock:
                self.tlog.write(packet)
        t = m.get_type()
        if self.target_system and m.get_srcSystem() == self.target_system and \
                m.get_srcComponent() == self.target_component:
            self._count_seq(m.get_seq())
        if t == "HEARTBEAT":
            self._heartbeat_in(m)
        for h in self._raw_subs:
            h(packet, m)
        for key in (t, None):
            for h in list(self._subs.get(key, ())):
                try:
                    h(m)
                except Exception as exc:  # a subscriber bug must not stop the reader
                    self.emit(EventKind.BAD_PACKET, reason=f"handler error on {t}: {exc!r}"[:200],
                              count=self.bad_packets)

    def _count_seq(self, seq: int) -> None:
        self.ap_received += 1
        if self._ap_seq is not None:
            gap = (seq - self._ap_seq - 1) % 256
            if gap < 128:            # a forward jump: that many packets lost (a big one is a duplicate/reorder)
                self.ap_lost += gap
            else:
                return               # late or duplicated packet: keep the newest sequence number
        self._ap_seq = seq

    @property
    def loss_fraction(self) -> float | None:
        """Share of the autopilot's packets that never arrived (from sequence-number gaps)."""
        total = self.ap_received + self.ap_lost
        return None if total == 0 else self.ap_lost / total

    @staticmethod
    def _is_autopilot(m) -> bool:
        return m.autopilot != mavlink.MAV_AUTOPILOT_INVALID and m.type not in (
            mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)

    def _heartbeat_in(self, m) -> None:
        src_sys, src_comp = m.get_srcSystem(), m.get_srcComponent()
        if not self._discovered.is_set():
            if not (self._is_autopilot(m) and src_comp == mavlink.MAV_COMP_ID_AUTOPILOT1):
                return
            if self.expect_sysid and src_sys != self.expect_sysid:
                self._foreign("system", self.link.source, src_sys)
                return
            self.link.lock(self.link.source)
            self.target_system, self.target_component = src_sys, src_comp
            self.autopilot_type = m.autopilot
            self._discovered.set()
            self.last_heartbeat_wall = time.monotonic()
            self.last_heartbeat_s = self.clock.now_s()
            self.link_ok = True
            self.emit(EventKind.CONNECTED, sysid=src_sys, compid=src_comp, autopilot=m.autopilot)
            if self.send_heartbeats:
                self._send_heartbeat()      # let the autopilot see us at once, not a period later
            return
        if (src_sys, src_comp) != (self.target_system, self.target_component):
            return
        self.last_heartbeat_wall = time.monotonic()
        self.last_heartbeat_s = self.clock.now_s()
        if not self.link_ok:
            self.link_ok = True
            self.emit(EventKind.LINK_REGAINED, sysid=src_sys)

    def _send_heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                            0, 0, mavlink.MAV_STATE_ACTIVE))

    async def _heartbeat_loop(self) -> None:
        period = 1.0 / self.heartbeat_hz
        while True:
            if self.link.can_send:
                self._send_heartbeat()
            if self.signing is not None:
                self.signing.save()
            await asyncio.sleep(period)

    async def _link_monitor(self) -> None:
        period = min(0.1, self.link_timeout_s / 5)
        while True:
            t0 = time.monotonic()
            await asyncio.sleep(period)
            if time.monotonic() - t0 > 2 * period + 0.05:
                # this loop itself was held up (start-up work, a stalled event loop): the heartbeats that came
                # meanwhile wait in the socket; let the reader take them before judging the link
                continue
            if self.link_ok and self.last_heartbeat_wall is not None:
                silent = time.monotonic() - self.last_heartbeat_wall
                if silent > self.link_timeout_s:
                    self.link_ok = False
                    self.losses += 1
                    self.emit(EventKind.LINK_LOST, silent_s=round(silent, 3), losses=self.losses)


def forward(source: MavConnection, sink: MavConnection) -> Callable[[], None]:
    """Forward every good packet received on ``source`` unchanged to ``sink``; returns an undo."""
    return source.subscribe_raw(lambda packet, _m: sink.send_raw(packet) if sink.link.can_send else None)

