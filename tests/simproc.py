"""Start ``asv sim`` as its own process for tests (the one helper every test that flies the sim uses).

    with start_sim(tmp_path, speed=3.0) as sim:
        # the sim's API link sends to 127.0.0.1:sim.api_port: listen there (udpin://:api_port)
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sim.api_port}")
        ...
    # on exit: SIGTERM, wait, kill if needed; asserts a clean exit (rc 0) unless check_exit=False

The process runs ``[sys.executable, "-m", "asv", "sim", "--api-port", P, "--gcs-port", Q,
"--zenoh-listen", "tcp/127.0.0.1:Z", "--state-dir", tmp_path/..., ...]`` with free ports, logs its
stderr to a file under ``tmp_path`` (``stderr_text()``), and is "up" when it writes its ready line
(``asv sim: ready``) to stderr, which it does once both MAVLink links are bound and the loop runs.
Parameters persist in the state dir, so two ``start_sim`` calls with the same ``tmp_path`` (and
``state_name``) see each other's parameter changes, like restarts of a real autopilot.

``MavClient(sim.api_port)`` (or ``sim.gcs_port``) is a bare pymavlink client for tests: ``wait`` for a
message, ``latest`` (after reading the backlog), ``command`` → MAV_RESULT, ``set_mode``/``wait_mode``
by PX4 mode name, ``set_param``/``get_param`` with PX4's bytewise INT32, optional ``signing_key``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

from tests.conftest import ROOT, free_tcp_port, free_udp_port

READY_MARK = "asv sim: ready"


class SimProcess:
    """A running ``asv sim``: ports, endpoints, its stderr; a context manager that stops it."""

    def __init__(self, proc: subprocess.Popen, *, api_port: int, gcs_port: int, zenoh_endpoint: str,
                 stderr_path: Path, state_dir: Path, speed: float, check_exit: bool = True):
        self.proc = proc
        self.api_port = api_port
        self.gcs_port = gcs_port
        self.zenoh_endpoint = zenoh_endpoint
        self.stderr_path = stderr_path
        self.state_dir = state_dir
        self.speed = speed
        self.check_exit = check_exit
        self.returncode: int | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def api_url(self) -> str:
        """MAVSDK-style URL a client listens on to talk to the API link."""
        return f"udpin://0.0.0.0:{self.api_port}"

    @property
    def gcs_url(self) -> str:
        return f"udpin://0.0.0.0:{self.gcs_port}"

    def stderr_text(self) -> str:
        try:
            return self.stderr_path.read_text(errors="replace")
        except OSError:
            return ""

    def _ready_field(self, pattern: str) -> int:
        import re
        m = re.search(pattern, self.stderr_text())
        if m is None:
            raise AssertionError("asv sim's ready line does not name its local ports")
        return int(m.group(1))

    @property
    def api_local_port(self) -> int:
        """The sim's own UDP port of the API link (where it receives; clients normally just reply)."""
        return self._ready_field(r"api->\S+ \(local (\d+)\)")

    @property
    def gcs_local_port(self) -> int:
        return self._ready_field(r"gcs->\S+ \(local (\d+)\)")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        """Signal the process, wait for it, kill it if it does not end; returns the exit code."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
                self.returncode = self.proc.returncode
                raise AssertionError(f"asv sim did not stop within {timeout_s} s of signal {sig}; killed.\n"
                                     f"stderr:\n{self.stderr_text()[-4000:]}")
        self.returncode = self.proc.returncode
        return self.returncode

    def __enter__(self) -> "SimProcess":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        rc = self.stop()
        if self.check_exit and exc_type is None:
            assert rc == 0, f"asv sim exited with {rc}; stderr:\n{self.stderr_text()[-4000:]}"


def sim_command(*, api_port: int, gcs_port: int, zenoh_endpoint: str, state_dir: Path, speed: float = 1.0,
                world: str | os.PathLike | None = None, camera: bool = False,
                extra_args: Sequence[str] = ()) -> list[str]:
    cmd = [sys.executable, "-m", "asv", "sim", "--api-port", str(api_port), "--gcs-port", str(gcs_port),
           "--speed", repr(float(speed)), "--zenoh-listen", zenoh_endpoint, "--state-dir", str(state_dir),
           "--camera" if camera else "--no-camera"]
    if world is not None:
        cmd += ["--world", str(world)]
    cmd += [str(a) for a in extra_args]
    return cmd


def start_sim(tmp_path: str | os.PathLike, *, speed: float = 1.0, world: str | os.PathLike | None = None,
              extra_args: Sequence[str] = (), camera: bool = False, check_exit: bool = True,
              state_name: str = "sim_state", ready_timeout_s: float = 60.0,
              env: dict | None = None) -> SimProcess:
    """Launch ``asv sim`` with free ports and wait until it says it is ready.

    Raises ``AssertionError`` with the sim's stderr if it exits or is not ready within
    ``ready_timeout_s`` (generous: the machine is shared).
    """
    tmp_path = Path(tmp_path)
    tmp_path.mkdir(parents=True, exist_ok=True)
    api_port, gcs_port = free_udp_port(), free_udp_port()
    while gcs_port == api_port:
        gcs_port = free_udp_port()
    zenoh_endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    state_dir = tmp_path / state_name
    n = 0
    while (stderr_path := tmp_path / f"asv_sim_{api_port}_{n}.stderr").exists():
        n += 1
    cmd = sim_command(api_port=api_port, gcs_port=gcs_port, zenoh_endpoint=zenoh_endpoint,
                      state_dir=state_dir, speed=speed, world=world, camera=camera, extra_args=extra_args)
    full_env = dict(os.environ)
    full_env["MAVLINK20"] = "1"
    full_env["PYTHONUNBUFFERED"] = "1"
    full_env["PYTHONPATH"] = str(ROOT) + (os.pathsep + full_env["PYTHONPATH"] if full_env.get("PYTHONPATH") else "")
    if env:
        full_env.update(env)
    err = open(stderr_path, "wb")
    try:
        proc = subprocess.Popen(cmd, cwd=str(ROOT), stdin=subprocess.DEVNULL, stdout=err, stderr=err,
                                env=full_env)
    finally:
        err.close()
    sim = SimProcess(proc, api_port=api_port, gcs_port=gcs_port, zenoh_endpoint=zenoh_endpoint,
                     stderr_path=stderr_path, state_dir=state_dir, speed=speed, check_exit=check_exit)
    deadline = time.monotonic() + ready_timeout_s
    while True:
        text = sim.stderr_text()
        if READY_MARK in text:
            return sim
        if proc.poll() is not None:
            raise AssertionError(f"asv sim exited with {proc.returncode} before it was ready: {' '.join(cmd)}\n"
                                 f"stderr:\n{text[-4000:]}")
        if time.monotonic() > deadline:
            sim.check_exit = False
            try:
                sim.stop()
            finally:
                raise AssertionError(f"asv sim not ready within {ready_timeout_s} s\nstderr:\n{text[-4000:]}")
        time.sleep(0.05)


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
