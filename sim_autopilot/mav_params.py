"""The MAVLink parameter protocol of ``asv sim``: PARAM_REQUEST_LIST / READ / SET → PARAM_VALUE.

For: the MAVLink server; values and persistence live in ``sim_autopilot.params.ParamStore``.
Outputs are ``(name, fields)`` pairs for the server to encode (``param_value``, ``statustext``).

Spec: https://mavlink.io/en/services/parameter.html with PX4's conventions: INT32 values are
encoded bytewise in the float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ``_HASH_CHECK``
(read by name) returns a UINT32 hash of the whole set so a client can keep a cached list; the list
is streamed a few values per loop so a burst does not overflow the client's socket.  As PX4 (measured on
the SITL): a value outside PX4's range is stored and echoed; an unknown name or a PARAM_SET of the wrong
type (REAL32 for an INT32 parameter, or the other way) gets no PARAM_VALUE.  A set the simulator refuses
(read-only, NaN/inf, an ``ASV_*`` value out of its range) is answered with the unchanged current value and
a STATUSTEXT saying why.
"""

from __future__ import annotations

import math
from typing import Callable

from asv_common.mavlink import mavlink
from asv_common.px4 import (HASH_CHECK_INDEX, HASH_CHECK_PARAM, decode_param_value, encode_hash_check,
                            encode_param_value)
from sim_autopilot.mav_types import StatusText
from sim_autopilot.params import INT32, ParamError, ParamStore


class ParamProtocol:
    def __init__(self, store: ParamStore, *, on_set: Callable[[str, float], str | None] = lambda n, v: None,
                 burst: int = 8):
        """``on_set(name, value)`` applies a change (to the vehicle); it may return a refusal reason."""
        self.store = store
        self.on_set = on_set
        self.burst = burst
        self._queues: dict[object, list[int]] = {}
        self.mismatched = 0        # PARAM_SETs ignored for a type that is not the parameter's (as PX4)

    def value_fields(self, name: str) -> dict:
        d = self.store.definition(name)
        value = self.store.get_int(name) if d.type == INT32 else self.store.get(name)
        return {"param_id": name.encode(), "param_value": encode_param_value(value, d.wire_type),
                "param_type": d.wire_type, "param_count": len(self.store), "param_index": self.store.index(name)}

    def hash_fields(self) -> dict:
        h = self.store.hash_value()
        return {"param_id": HASH_CHECK_PARAM.encode(), "param_value": encode_hash_check(h),
                "param_type": mavlink.MAV_PARAM_TYPE_UINT32, "param_count": len(self.store),
                "param_index": HASH_CHECK_INDEX}

    def on_request_list(self, link) -> None:
        self._queues[link] = list(range(len(self.store)))

    def pending(self, link) -> bool:
        return bool(self._queues.get(link))

    def drain(self, link) -> list[tuple[str, dict]]:
        q = self._queues.get(link)
        if not q:
            return []
        out = []
        for _ in range(min(self.burst, len(q))):
            name = self.store.name_at(q.pop(0))
            if name is not None:
                out.append(("param_value", self.value_fields(name)))
        return out

    def on_request_read(self, param_id: str, param_index: int) -> list[tuple[str, dict]]:
        if param_index == -1 or param_index >= 65535 or param_index < 0:
            if param_id == HASH_CHECK_PARAM:
                return [("param_value", self.hash_fields())]
            if param_id in self.store:
                return [("param_value", self.value_fields(param_id))]
            return [("statustext", {"severity": mavlink.MAV_SEVERITY_WARNING,
                                    "text": f"unknown parameter {param_id}"[:50].encode()})]
        name = self.store.name_at(param_index)
        if name is None:
            return [("statustext", {"severity": mavlink.MAV_SEVERITY_WARNING,
                                    "text": f"no parameter index {param_index}".encode()})]
        return [("param_value", self.value_fields(name))]

    def on_set_request(self, param_id: str, value: float,
                       wire_type: int) -> tuple[list[tuple[str, dict]], StatusText | None]:
        """Apply a PARAM_SET; returns the messages to send (the stored value) and a warning.

        As PX4 (measured on the SITL): an unknown parameter, or a PARAM_SET whose type is not the parameter's
        (a REAL32 for an INT32 parameter or the other way round), gets no answer at all; a value outside PX4's
        range is stored and echoed."""
        if param_id not in self.store:
            return [], StatusText(mavlink.MAV_SEVERITY_WARNING, f"Param set: unknown parameter {param_id}")
        d = self.store.definition(param_id)
        want = mavlink.MAV_PARAM_TYPE_INT32 if d.type == INT32 else mavlink.MAV_PARAM_TYPE_REAL32
        if int(wire_type) != want:
            self.mismatched += 1
            return [], None
        try:
            v = float(decode_param_value(value, wire_type)) if d.type == INT32 else float(value)
            if not math.isfinite(v):
                raise ParamError(f"{param_id}: value is not finite")
            v = self.store.check(param_id, v)
            why = self.on_set(param_id, v)
            if why:
                raise ParamError(f"{param_id}: {why}")
            self.store.set(param_id, v)
            return [("param_value", self.value_fields(param_id))], None
        except ParamError as exc:
            return ([("param_value", self.value_fields(param_id))],
                    StatusText(mavlink.MAV_SEVERITY_WARNING, f"Param rejected: {exc}"))
