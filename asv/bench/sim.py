"""``asv bench sim``: real-time factor of ``asv sim`` (camera off and on) and its MAVLink stream rates.

Starts ``asv sim`` as a process on free ports (as tests do), flies it with a bare pymavlink client
(arm, take off, hover), and measures, in the same run:

- ``rtf`` at each requested ``--speed``: simulated seconds (ATTITUDE.time_boot_ms) per wall second while
  hovering, for the camera off and, when the camera module exists, on (it renders in a worker thread);
  the highest requested speed shows what the machine can do;
- ``stream_rate``: messages per wall second of each stream on the API link against the PX4 onboard rate
  requested, and one stream after SET_MESSAGE_INTERVAL asks for more;
- ``command_ack_rtt_p50/p95``: COMMAND_LONG → COMMAND_ACK round trip seen by the client, while hovering.

Context fields: ``speed_requested``, ``camera``, ``stream``, ``requested_hz``.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from asv.bench.report import Figure



def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=4.0, help="wall seconds measured per setting")
    parser.add_argument("--speeds", default="1,5,200", help="requested speeds, comma separated")
    parser.add_argument("--no-camera-run", action="store_true", help="skip the camera-on runs")


def _free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Sim:
    def __init__(self, state_dir: Path, speed: float, camera: bool):
        self.api_port = _free_port()
        self.gcs_port = _free_port()
        self.err = state_dir / f"sim_{self.api_port}.stderr"
        cmd = [sys.executable, "-m", "asv", "sim", "--api-port", str(self.api_port), "--gcs-port",
               str(self.gcs_port), "--speed", str(speed), "--state-dir", str(state_dir),
               "--zenoh-listen", f"tcp/127.0.0.1:{_free_port(socket.SOCK_STREAM)}",
               "--camera" if camera else "--no-camera"]
        env = dict(os.environ, MAVLINK20="1")       # the child imports asv as this process does
        with open(self.err, "wb") as fh:
            self.proc = subprocess.Popen(cmd, stdout=fh, stderr=fh, stdin=subprocess.DEVNULL, env=env)
        end = time.monotonic() + 60
        while "asv sim: ready" not in self.err.read_text(errors="replace"):
            if self.proc.poll() is not None or time.monotonic() > end:
                raise RuntimeError(f"asv sim did not start: {self.err.read_text(errors='replace')[-2000:]}")
            time.sleep(0.05)

    def camera_on(self) -> bool:
        return "camera on" in self.err.read_text(errors="replace")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _client(port: int):
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
    if c.recv_match(type="HEARTBEAT", blocking=True, timeout=20) is None:
        raise RuntimeError("no heartbeat from asv sim")
    return c


def _command(c, cmd: int, *params: float) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    c.mav.command_long_send(1, 1, cmd, 0, *p)
    end = time.monotonic() + 5
    while time.monotonic() < end:
        m = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if m is not None and m.command == cmd:
            return m.result
    return -1


def _hover(c, alt_m: float = 2.0) -> bool:
    """Arm and take off; True once the vehicle is above half the altitude (at high speed the preflight
    auto-disarm would fire between the commands, so it is switched off first)."""
    c.mav.param_set_send(1, 1, b"COM_DISARM_PRFLT", -1.0, 9)
    c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", alt_m, 9)
    time.sleep(0.2)
    _command(c, 400, 1)
    _command(c, 22, *[math.nan] * 7)
    end = time.monotonic() + 30
    while time.monotonic() < end:
        m = c.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
        if m is not None and m.z < -alt_m / 2:
            return True
    return False


def _count(c, seconds: float) -> tuple[dict[str, int], float, float]:
    """Messages per type over ``seconds`` of wall time; and sim seconds elapsed (ATTITUDE time_boot_ms)."""
    counts: dict[str, int] = {}
    t_first = t_last = None
    end = time.monotonic() + seconds
    w0 = time.monotonic()
    while time.monotonic() < end:
        m = c.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        t = m.get_type()
        counts[t] = counts.get(t, 0) + 1
        if t == "ATTITUDE":
            t_first = m.time_boot_ms if t_first is None else t_first
            t_last = m.time_boot_ms
    wall = time.monotonic() - w0
    sim = (t_last - t_first) / 1000.0 if t_first is not None and t_last is not None else float("nan")
    return counts, wall, sim


def run(args) -> list[Figure]:
    from sim_autopilot.mav_telemetry import ONBOARD_RATES_HZ
    figures: list[Figure] = []
    speeds = [float(s) for s in str(args.speeds).split(",") if s.strip()]
    with tempfile.TemporaryDirectory(prefix="asv-bench-sim-") as tmp:
        tmp_path = Path(tmp)
        settings = [(s, False) for s in speeds]
        if not args.no_camera_run:
            settings += [(s, True) for s in (speeds[0], speeds[-1])]
        for speed, camera in settings:
            sim = _Sim(tmp_path, speed, camera)
            try:
                if camera and not sim.camera_on():
                    figures.append(Figure("rtf", float("nan"), "x",
                                          {"speed_requested": speed, "camera": "unavailable"}))
                    continue
                c = _client(sim.api_port)
                flying = _hover(c)
                _count(c, min(3.0, 8.0 / speed + 0.5))       # finish the climb
                counts, wall, sim_s = _count(c, args.seconds)
                figures.append(Figure("rtf", sim_s / wall if wall > 0 else float("nan"), "x",
                                      {"speed_requested": speed, "camera": "on" if camera else "off",
                                       "state": "hover" if flying else "on the ground (takeoff failed)"}))
                if speed == speeds[0] and not camera:
                    for name, hz in ONBOARD_RATES_HZ.items():
                        figures.append(Figure("stream_rate", counts.get(name, 0) / wall, "Hz",
                                              {"stream": name, "requested_hz": hz, "link": "api"}))
                    figures.append(Figure("stream_rate", counts.get("HEARTBEAT", 0) / wall, "Hz",
                                          {"stream": "HEARTBEAT", "requested_hz": 1.0, "link": "api"}))
                    rtts = []
                    for _ in range(50):                    # command round trip: COMMAND_LONG → COMMAND_ACK
                        t0 = time.perf_counter()
                        if _command(c, 510, 30) == 0:      # GET_MESSAGE_INTERVAL: no side effect
                            rtts.append((time.perf_counter() - t0) * 1000.0)
                    if rtts:
                        from asv.bench.report import percentile
                        figures.append(Figure("command_ack_rtt_p50", percentile(rtts, 50), "ms",
                                              {"link": "api", "n": len(rtts)}))
                        figures.append(Figure("command_ack_rtt_p95", percentile(rtts, 95), "ms",
                                              {"link": "api", "n": len(rtts)}))
                    _command(c, 511, 32, 1e6 / 100.0)     # LOCAL_POSITION_NED at 100 Hz
                    counts, wall, _ = _count(c, args.seconds)
                    figures.append(Figure("stream_rate", counts.get("LOCAL_POSITION_NED", 0) / wall, "Hz",
                                          {"stream": "LOCAL_POSITION_NED (SET_MESSAGE_INTERVAL)",
                                           "requested_hz": 100.0, "link": "api"}))
                c.close()
            finally:
                sim.close()
    return figures
