"""Mission client: upload, download and clear missions with MISSION_ITEM_INT, with retries.

Consumes: MISSION_REQUEST_INT / MISSION_REQUEST / MISSION_COUNT / MISSION_ITEM_INT / MISSION_ACK.
Produces: ``upload(items)``, ``download() -> list[MissionItem]``, ``clear()``, ``set_current(seq)``;
``MissionError`` with the MAV_MISSION_RESULT when the vehicle refuses.  A lost packet is recovered by
re-sending the last request (``timeout_s`` each, ``retries`` times), as MAVSDK's mission transfer does.
Spec: https://mavlink.io/en/services/mission.html
"""

from __future__ import annotations

import asyncio

from mavlink_bridge.connection import MavConnection
from mavlink_bridge.errors import MissionError
from asv_common.mavlink import enum_name, mavlink
from mavlink_bridge.types import MissionItem


def _mission_result_name(r: int) -> str:
    return enum_name("MAV_MISSION_RESULT", r, "MAV_MISSION_")


class MissionClient:
    def __init__(self, conn: MavConnection, *, timeout_s: float = 1.0, retries: int = 4):
        self.conn = conn
        self.timeout_s = timeout_s
        self.retries = retries
        self._lock = asyncio.Lock()

    def _ours(self, m) -> bool:
        c = self.conn
        return m.get_srcSystem() == c.target_system and getattr(m, "target_system", c.sysid) in (0, c.sysid)

    async def upload(self, items: list[MissionItem], *, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> None:
        items = list(items)
        for i, it in enumerate(items):
            if not isinstance(it, MissionItem):
                raise MissionError(f"item {i} is not a MissionItem")
            if it.seq != i:
                raise MissionError(f"item {i} has seq {it.seq}: items must be numbered 0..n-1 in order")
        c = self.conn
        async with self._lock:
            q: asyncio.Queue = asyncio.Queue()
            unsubs = [c.subscribe(t, lambda m: q.put_nowait(m) if self._ours(m) else None)
                      for t in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")]
            try:
                count = c.mav.mission_count_encode(c.target_system, c.target_component, len(items), mission_type)
                last = count
                c.send(count)
                tries = 0
                sent_any = False
                while True:
                    try:
                        m = await asyncio.wait_for(q.get(), self.timeout_s)
                    except asyncio.TimeoutError:
                        tries += 1
                        if tries > self.retries:
                            raise MissionError(f"mission upload: no answer after {tries} attempts") from None
                        c.send(last)
                        continue
                    tries = 0
                    t = m.get_type()
                    if t == "MISSION_ACK":
                        if m.type == mavlink.MAV_MISSION_ACCEPTED and (sent_any or not items):
                            return
                        if m.type != mavlink.MAV_MISSION_ACCEPTED:
                            raise MissionError(f"mission upload refused: {_mission_result_name(m.type)}", m.type)
                        continue
                    seq = m.seq
                    if not 0 <= seq < len(items):
                        raise MissionError(f"vehicle asked for item {seq} of {len(items)}")
                    it = items[seq]
                    last = c.mav.mission_item_int_encode(
                        c.target_system, c.target_component, seq, it.frame, it.command, it.current,
                        it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type)
                    c.send(last)
                    sent_any = True
            finally:
                for u in unsubs:
                    u()

    async def download(self, *, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> list[MissionItem]:
        c = self.conn
        async with self._lock:
            req = c.mav.mission_request_list_encode(c.target_system, c.target_component, mission_type)
            cnt = None
            for _ in range(self.retries + 1):
                c.send(req)
                cnt = await c.wait_message("MISSION_COUNT", self._ours, self.timeout_s)
                if cnt is not None:
                    break
            if cnt is None:
                raise MissionError("mission download: no MISSION_COUNT")
            items: list[MissionItem] = []
            for seq in range(cnt.count):
                got = None
                for _ in range(self.retries + 1):
                    c.send(c.mav.mission_request_int_encode(c.target_system, c.target_component, seq, mission_type))
                    got = await c.wait_message("MISSION_ITEM_INT", lambda m, s=seq: self._ours(m) and m.seq == s,
                                               self.timeout_s)
                    if got is not None:
                        break
                if got is None:
                    raise MissionError(f"mission download: item {seq} never arrived")
                items.append(MissionItem(got.seq, got.command, got.frame, got.current, got.autocontinue,
                                         got.param1, got.param2, got.param3, got.param4, got.x, got.y, got.z,
                                         got.mission_type))
            c.send(c.mav.mission_ack_encode(c.target_system, c.target_component, mavlink.MAV_MISSION_ACCEPTED,
                                            mission_type))
            return items

    async def clear(self, *, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> None:
        c = self.conn
        async with self._lock:
            for _ in range(self.retries + 1):
                c.send(c.mav.mission_clear_all_encode(c.target_system, c.target_component, mission_type))
                ack = await c.wait_message("MISSION_ACK", self._ours, self.timeout_s)
                if ack is None:
                    continue
                if ack.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise MissionError(f"mission clear refused: {_mission_result_name(ack.type)}", ack.type)
                return
            raise MissionError("mission clear: no answer")

    async def set_current(self, seq: int) -> None:
        c = self.conn
        for _ in range(self.retries + 1):
            c.send(c.mav.mission_set_current_encode(c.target_system, c.target_component, seq))
            m = await c.wait_message("MISSION_CURRENT", lambda m: m.seq == seq, self.timeout_s)
            if m is not None:
                return
        raise MissionError(f"mission set_current({seq}): not confirmed")


