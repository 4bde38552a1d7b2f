"""The sim launcher for tests (shipped code: ``asv.launchers.sim``) and a bare pymavlink client.

``start_sim(tmp_path, speed=3.0)`` starts ``asv sim`` (see ``asv/launchers/sim.py``).  ``MavClient(sim.api_port)``
(or ``sim.gcs_port``) is a bare pymavlink client for tests: ``wait`` for a message, ``latest`` (after reading the
backlog), ``command`` → MAV_RESULT, ``set_mode``/``wait_mode`` by PX4 mode name, ``set_param``/``get_param`` with
PX4's bytewise INT32, optional ``signing_key``.
"""

from __future__ import annotations

import os
import time

from asv.launchers.sim import READY_MARK, LaunchError, SimProcess, sim_command, start_sim  # noqa: F401


# ---- a bare pymavlink client for tests ------------------------------------------------------------------

class MavClient:
    """A minimal pymavlink GCS/API client on a sim link: ``MavClient(sim.api_port)``.

    Listens on 127.0.0.1:port (the sim sends there), learns the sim's address from its first packet,
    keeps the latest message of each type (``last``) and every STATUSTEXT (``texts``).
    """

    def __init__(self, port: int, *, sysid: int = 245, compid: int = 190, wait_heartbeat_s: float = 20.0,
                 signing_key: bytes | None = None):
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil
        self.mavutil = mavutil
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="common")
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=lambda m, i: False)
        self.mav = self.conn.mav
        self.last: dict = {}
        self.texts: list[str] = []
        self.acks: list = []
        self.hb_log: list = []
        if wait_heartbeat_s:
            self.wait("HEARTBEAT", timeout_s=wait_heartbeat_s)

    def close(self) -> None:
        self.conn.close()

    def _note(self, m) -> None:
        t = m.get_type()
        self.last[t] = m
        if t == "STATUSTEXT":
            self.texts.append(m.text)
        elif t == "COMMAND_ACK":
            self.acks.append(m)
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.hb_log.append((time.monotonic(), m))

    def pump(self, duration_s: float = 0.0) -> None:
        """Read everything already waiting, then keep reading for ``duration_s`` more."""
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                break
            self._note(m)
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=max(0.01, min(0.1, end - time.monotonic())))
            if m is not None:
                self._note(m)

    def latest(self, mtype: str, timeout_s: float = 10.0):
        """The most recent message of ``mtype`` (after reading the backlog), waiting for one if none yet."""
        self.pump()
        m = self.last.get(mtype)
        return m if m is not None else self.wait(mtype, timeout_s=timeout_s)

    def wait(self, mtype, cond=lambda m: True, timeout_s: float = 10.0, *, fresh: bool = False):
        """The next message of ``mtype`` (a name or a list) satisfying ``cond``; AssertionError on timeout.

        ``fresh``: skip (but record) what is already queued, so the answer arrived after this call.
        """
        if fresh:
            self.pump()
        types = [mtype] if isinstance(mtype, str) else list(mtype)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=min(0.2, max(0.01, end - time.monotonic())))
            if m is None:
                continue
            self._note(m)
            if m.get_type() in types and cond(m):
                return m
        raise AssertionError(f"no {types} matching within {timeout_s} s (last texts: {self.texts[-5:]})")

    def command(self, command: int, *params: float, confirmation: int = 0, timeout_s: float = 5.0,
                target=(1, 1)) -> int:
        """COMMAND_LONG; returns the MAV_RESULT of its ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.pump()
        self.mav.command_long_send(target[0], target[1], command, confirmation, *p)
        ack = self.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s)
        return ack.result

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0,
                    timeout_s: float = 5.0) -> int:
        self.pump()
        self.mav.command_int_send(1, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z)
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s).result

    # ---- modes -------------------------------------------------------------------------------------------
    @staticmethod
    def mode_of(hb) -> str | None:
        from asv_common.px4 import mode_from_custom
        return mode_from_custom(hb.custom_mode)

    def mode(self) -> str | None:
        """The mode of the latest heartbeat (the sim sends one at once on every change)."""
        return self.mode_of(self.latest("HEARTBEAT"))

    def armed(self) -> bool:
        return bool(self.latest("HEARTBEAT").base_mode & 128)

    def wait_mode(self, name: str, timeout_s: float = 20.0):
        """The first heartbeat (queued or new) showing ``name``."""
        return self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and self.mode_of(m) == name, timeout_s)

    def set_mode(self, name: str) -> int:
        from asv_common.px4 import PX4_MODES
        main, sub = PX4_MODES[name]
        return self.command(176, 1, main, sub)

    def set_param(self, name: str, value: float, *, int32: bool | None = None, timeout_s: float = 5.0):
        """PARAM_SET (INT32 bytewise when ``int32``); returns the PARAM_VALUE answer, decoded."""
        import struct as _s
        if int32 is None:
            int32 = isinstance(value, int)
        self.pump()
        if int32:
            wire = _s.unpack("<f", _s.pack("<i", int(value)))[0]
            self.mav.param_set_send(1, 1, name.encode(), wire, 6)
        else:
            self.mav.param_set_send(1, 1, name.encode(), float(value), 9)
        m = self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)
        return decode_param(m)

    def get_param(self, name: str, timeout_s: float = 5.0):
        self.pump()
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        return decode_param(self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s))

    def wait_position(self, cond, timeout_s: float = 30.0):
        return self.wait("LOCAL_POSITION_NED", cond, timeout_s, fresh=True)


def decode_param(m):
    """A PARAM_VALUE's value as the vehicle meant it (PX4: INT32 bytewise in the float)."""
    import struct as _s
    if m.param_type in (1, 2, 3, 4, 5, 6):
        raw = _s.pack("<f", m.param_value)
        return _s.unpack("<I" if m.param_type == 5 else "<i", raw)[0]
    return m.param_value
