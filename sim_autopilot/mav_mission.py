"""The MAVLink mission protocol of ``asv sim`` (the vehicle side): upload, download, clear, set current.

For: the MAVLink server feeds it MISSION_* messages; it answers with messages to send and commits a
complete, validated upload to the commander.  Pure: wall time for the protocol's timeouts is passed
in (``now_s``), outputs are ``Out(peer, name, fields)`` for the server to encode (``name`` is the
pymavlink encoder name, e.g. ``"mission_request_int"``).

Spec: https://mavlink.io/en/services/mission.html (MISSION_ITEM_INT; MISSION_ITEM accepted too),
as PX4 implements it: the vehicle requests items in order; a duplicate of the last item is answered by
re-requesting the next one; an item beyond the next one, an item outside any transfer, or a count
beyond capacity is NACKed (MAV_MISSION_INVALID_SEQUENCE / NO_SPACE), except a repeat of the final item
just after completion (the ACK was lost), which is acknowledged again; an invalid item NACKs the upload
with the reason (UNSUPPORTED, UNSUPPORTED_FRAME, INVALID_PARAMn, DENIED for targets outside the
geofence) and leaves the stored mission untouched; a stalled upload is re-requested every
``retry_s`` and cancelled (MAV_MISSION_OPERATION_CANCELLED) after ``retries`` tries.
Geofence and rally point transfers are not implemented: downloads of them are empty, uploads NACKed
MAV_MISSION_UNSUPPORTED.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from asv_common.mavlink import mavlink
from sim_autopilot.mav_types import MissionItem

_GLOBAL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
                  mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                  mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)


@dataclass(frozen=True, slots=True)
class Out:
    peer: Any
    name: str
    fields: dict


@dataclass(slots=True)
class _Upload:
    peer: Any
    count: int
    items: list = field(default_factory=list)
    last_rx_s: float = 0.0
    tries: int = 0
    use_int: bool = True


class MissionProtocol:
    """Vehicle side of the mission protocol.

    ``validate(item) -> (mavlink.MAV_MISSION_RESULT, reason)``; ``commit(items)`` stores a complete upload;
    ``items()`` returns the stored mission; ``clear()`` removes it; ``say(text)`` reports to the user.
    """

    def __init__(self, *, validate: Callable[[MissionItem], tuple[int, str]],
                 commit: Callable[[list[MissionItem]], None], items: Callable[[], list[MissionItem]],
                 say: Callable[[str], None] = lambda _t: None, max_items: int = 500,
                 retry_s: float = 0.5, retries: int = 6):
        self._validate = validate
        self._commit = commit
        self._items = items
        self._say = say
        self.max_items = max_items
        self.retry_s = retry_s
        self.retries = retries
        self._up: _Upload | None = None
        self._last_done: tuple | None = None      # (peer, count, time) of the last completed upload
        self.uploads_accepted = 0
        self.uploads_rejected = 0

    @property
    def uploading(self) -> bool:
        return self._up is not None

    def _ack(self, peer, result: int, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> Out:
        return Out(peer, "mission_ack", {"type": result, "mission_type": mission_type})

    def _request(self, up: _Upload) -> Out:
        seq = len(up.items)
        name = "mission_request_int" if up.use_int else "mission_request"
        return Out(up.peer, name, {"seq": seq, "mission_type": mavlink.MAV_MISSION_TYPE_MISSION})

    # ---- upload ---------------------------------------------------------------------------------------
    def on_count(self, peer, count: int, mission_type: int, now_s: float) -> list[Out]:
        if mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
        if count < 0 or count > self.max_items:
            self._up = None
            self._say(f"Mission rejected: {count} items exceed capacity {self.max_items}")
            return [self._ack(peer, mavlink.MAV_MISSION_NO_SPACE)]
        if count == 0:
            self._up = None
            self._commit([])
            return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED)]
        self._up = _Upload(peer, count, last_rx_s=now_s)
        return [self._request(self._up)]

    def on_item(self, peer, item: MissionItem, now_s: float, *, is_int: bool = True) -> list[Out]:
        if item.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, item.mission_type)]
        up = self._up
        if up is None:
            last = self._last_done
            if last is not None and last[0] == peer and item.seq == last[1] - 1 and now_s - last[2] < 3.0:
                # a retransmission of the final item (our ACK was lost): acknowledge it again
                return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED)]
            return [self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE)]
        if not is_int:
            up.use_int = False
        expected = len(up.items)
        if item.seq < expected:
            # a retransmission of an item we have: ask again for the one we need
            up.last_rx_s = now_s
            return [self._request(up)]
        if item.seq > expected:
            self._up = None
            self.uploads_rejected += 1
            self._say(f"Mission rejected: item {item.seq} out of sequence (expected {expected})")
            return [self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE)]
        result, reason = self._validate(item)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self._up = None
            self.uploads_rejected += 1
            self._say(f"Mission rejected: item {item.seq}: {reason}")
            return [self._ack(peer, result)]
        up.items.append(item)
        up.last_rx_s = now_s
        up.tries = 0
        if len(up.items) < up.count:
            return [self._request(up)]
        self._up = None
        self._commit(list(up.items))
        self._last_done = (peer, up.count, now_s)
        self.uploads_accepted += 1
        return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED)]

    def poll(self, now_s: float) -> list[Out]:
        """Re-request a stalled upload item; cancel the transfer after the retries."""
        up = self._up
        if up is None or now_s - up.last_rx_s < self.retry_s:
            return []
        up.tries += 1
        up.last_rx_s = now_s
        if up.tries > self.retries:
            self._up = None
            self.uploads_rejected += 1
            self._say("Mission upload timed out")
            return [self._ack(up.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED)]
        return [self._request(up)]

    # ---- download / clear -------------------------------------------------------------------------------
    def on_request_list(self, peer, mission_type: int) -> list[Out]:
        n = len(self._items()) if mission_type == mavlink.MAV_MISSION_TYPE_MISSION else 0
        return [Out(peer, "mission_count", {"count": n, "mission_type": mission_type})]

    def on_request(self, peer, seq: int, mission_type: int, *, want_int: bool) -> list[Out]:
        if self._up is not None and peer == self._up.peer and mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            # a request while we are receiving makes no sense: ignore, as PX4 does
            return []
        items = self._items() if mission_type == mavlink.MAV_MISSION_TYPE_MISSION else []
        if not (0 <= seq < len(items)):
            return [self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
        it = items[seq]
        fields = {"seq": it.seq, "frame": it.frame, "command": it.command, "current": it.current,
                  "autocontinue": it.autocontinue, "param1": it.param1, "param2": it.param2,
                  "param3": it.param3, "param4": it.param4, "mission_type": it.mission_type}
        if want_int:
            fields.update(x=it.x, y=it.y, z=it.z)
            return [Out(peer, "mission_item_int", fields)]
        if it.frame in _GLOBAL_FRAMES:        # MISSION_ITEM carries degrees there, metres elsewhere
            fields.update(x=it.x * 1e-7, y=it.y * 1e-7, z=it.z)
        else:
            fields.update(x=it.x * 1e-4, y=it.y * 1e-4, z=it.z)
        return [Out(peer, "mission_item", fields)]

    def on_clear_all(self, peer, mission_type: int) -> list[Out]:
        if mission_type in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_ALL):
            self._up = None
            self._commit([])
        return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mission_type)]
