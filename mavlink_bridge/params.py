"""Parameter client: read and write autopilot parameters with PX4's bytewise INT32 encoding.

Consumes: PARAM_VALUE from the autopilot.  Produces: ``get(name) -> int | float``, ``set(name, value)``
(waits for the echo and checks it), ``get_all()``.  PX4 puts the bytes of an integer parameter into
PARAM_VALUE's float field unchanged (MAVSDK decodes them so); REAL32 parameters are plain floats.  The
codec is the shared one (``asv_common.px4.encode_param_value`` / ``decode_param_value``).
Retries: ``retries`` re-sends after ``timeout_s`` each.  Spec: https://mavlink.io/en/services/parameter.html
"""

from __future__ import annotations

import asyncio
import math

from asv_common.px4 import ParamCodecError, decode_param_value, encode_param_value
from mavlink_bridge.connection import MavConnection
from mavlink_bridge.errors import ParamError


def _name(m) -> str:
    pid = m.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")


class ParamClient:
    def __init__(self, conn: MavConnection, *, timeout_s: float = 0.7, retries: int = 3):
        self.conn = conn
        self.timeout_s = timeout_s
        self.retries = retries
        self.types: dict[str, int] = {}     # learnt parameter types
        self.values: dict[str, int | float] = {}
        conn.subscribe("PARAM_VALUE", self._on_value)

    def _on_value(self, m) -> None:
        if m.get_srcSystem() != self.conn.target_system:
            return
        name = _name(m)
        self.types[name] = m.param_type
        self.values[name] = decode_param_value(m.param_value, m.param_type)

    @staticmethod
    def _check_name(name: str) -> None:
        if not isinstance(name, str) or not 0 < len(name) <= 16 or not name.isascii():
            raise ParamError(f"parameter name must be 1..16 ASCII characters, got {name!r}")

    async def _request(self, name: str):
        c = self.conn
        for _ in range(self.retries + 1):
            c.send(c.mav.param_request_read_encode(c.target_system, c.target_component, name.encode("ascii"), -1))
            m = await c.wait_message("PARAM_VALUE", lambda m: _name(m) == name
                                     and m.get_srcSystem() == c.target_system, self.timeout_s)
            if m is not None:
                return m
        return None

    async def get(self, name: str) -> int | float:
        self._check_name(name)
        m = await self._request(name)
        if m is None:
            raise ParamError(f"parameter {name}: no answer after {self.retries + 1} requests (unknown name?)")
        return decode_param_value(m.param_value, m.param_type)

    async def set(self, name: str, value: int | float, *, param_type: int | None = None) -> int | float:
        """Write ``name``; returns the value the autopilot reports back.  The type is learnt from the
        autopilot (a read first) unless given."""
        self._check_name(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParamError(f"parameter {name}: value must be a finite number, got {value!r}")
        if param_type is None:
            param_type = self.types.get(name)
            if param_type is None:
                await self.get(name)
                param_type = self.types[name]
        try:
            raw = encode_param_value(value, param_type)
        except ParamCodecError as exc:
            raise ParamError(f"parameter {name}: {exc}") from None
        c = self.conn
        want = decode_param_value(raw, param_type)
        loop = asyncio.get_running_loop()
        reported = None
        for _ in range(self.retries + 1):
            c.send(c.mav.param_set_encode(c.target_system, c.target_component, name.encode("ascii"), raw, param_type))
            deadline = loop.time() + self.timeout_s
            while (remaining := deadline - loop.time()) > 0:
                m = await c.wait_message("PARAM_VALUE", lambda m: _name(m) == name
                                         and m.get_srcSystem() == c.target_system, remaining)
                if m is None:
                    break
                got = decode_param_value(m.param_value, m.param_type)
                if got == want or (isinstance(got, float) and math.isclose(got, want, rel_tol=1e-6, abs_tol=1e-9)):
                    return got
                # another value may be a late or duplicated answer to an earlier read (lossy links
                # reorder and repeat packets): keep waiting and retrying; only an autopilot that keeps
                # reporting another value has refused (or clamped) the write
                reported = got
        if reported is not None:
            raise ParamError(f"parameter {name}: set to {value!r} but the autopilot reports {reported!r}")
        raise ParamError(f"parameter {name}: no answer to PARAM_SET after {self.retries + 1} attempts")

    async def get_all(self, *, timeout_s: float = 10.0) -> dict[str, int | float]:
        """PARAM_REQUEST_LIST, then re-read missing indices one by one."""
        import asyncio
        import time

        c = self.conn
        seen: dict[int, str] = {}
        total = [None]
        out: dict[str, int | float] = {}

        def on(m) -> None:
            if m.get_srcSystem() != c.target_system:
                return
            total[0] = m.param_count
            if m.param_index != 65535:
                seen[m.param_index] = _name(m)
            out[_name(m)] = decode_param_value(m.param_value, m.param_type)

        unsub = c.subscribe("PARAM_VALUE", on)
        try:
            c.send(c.mav.param_request_list_encode(c.target_system, c.target_component))
            deadline = time.monotonic() + timeout_s
            quiet_since = time.monotonic()
            last_n = 0
            while time.monotonic() < deadline:
                await asyncio.sleep(0.05)
                if len(seen) != last_n:
                    last_n, quiet_since = len(seen), time.monotonic()
                if total[0] is not None and len(seen) >= total[0]:
                    return out
                if total[0] is not None and time.monotonic() - quiet_since > 0.5:
                    for idx in range(total[0]):
                        if idx not in seen:
                            c.send(c.mav.param_request_read_encode(c.target_system, c.target_component, b"", idx))
                    quiet_since = time.monotonic()
            raise ParamError(f"parameter list incomplete: {len(seen)} of {total[0]} after {timeout_s} s")
        finally:
            unsub()
