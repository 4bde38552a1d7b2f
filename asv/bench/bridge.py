"""``asv bench bridge``: setpoint-interval jitter at 50 Hz with the other core busy, and command round trips.

Setup: the autopilot side is ``mavlink_bridge.responder`` in its own process (so its receive timestamps
do not share a GIL with the sender); the bridge streams SET_POSITION_TARGET_LOCAL_NED through
``SetpointStreamer`` (its thread engine and its asyncio engine) while a third process spins a busy loop
(the "other core busy" condition), or while another task blocks the bridge's own event loop 15 ms
every 40 ms (a component computing in the loop); the responder records every setpoint's arrival time.
Baseline in the same run: a naive asyncio loop that sends then ``sleep(period)`` (drifts by the send
and wake-up time each cycle); and each without the extra load (the machine is shared: ``loadavg_1m``
says how loaded it was).
Command round trip: COMMAND_LONG -> COMMAND_ACK through ``CommandSender`` (ms, p50/p99), beside a raw
blocking-socket pymavlink round trip as the floor.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import os
import socket
import subprocess
import sys
import time

from asv.bench.report import Figure, percentile


def add_arguments(p) -> None:
    p.add_argument("--seconds", type=float, default=5.0, help="streaming time per condition")
    p.add_argument("--rate", type=float, default=50.0, help="setpoint rate, Hz")
    p.add_argument("--commands", type=int, default=200, help="command round trips to time")


def _responder_proc(bridge_port: int, seconds: float, q) -> None:
    os.environ["MAVLINK20"] = "1"
    from mavlink_bridge.responder import Responder

    with Responder(bridge_port, heartbeat_hz=5.0) as r:
        q.put(("ready", r.sock.getsockname()[1]))
        time.sleep(seconds)
        q.put(("setpoints", [t for t, _ in r.log.setpoints]))


def _busy() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _loop_hog(block_s: float, every_s: float) -> None:
    """Another component doing blocking work in the event loop (pure Python, holds the GIL)."""
    while True:
        await asyncio.sleep(every_s)
        t_end = time.perf_counter() + block_s
        x = 0
        while time.perf_counter() < t_end:
            x += 1


async def _stream(port: int, rate: float, seconds: float, engine: str, loop_busy: bool) -> None:
    from asv_common.setpoint import TrajectorySetpoint, encode_set_position_target
    from mavlink_bridge import System

    s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=15, setpoint_rate_hz=rate, deadman_s=1.0)
    hog = asyncio.ensure_future(_loop_hog(0.015, 0.04)) if loop_busy else None
    try:
        sp = TrajectorySetpoint(0.0, position_ned_m=(1.0, 2.0, -3.0), yaw_rad=0.0)
        if engine == "naive":
            c = s.conn
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                c.send(encode_set_position_target(c.mav, sp, time_boot_ms=0, target_system=c.target_system,
                                                  target_component=c.target_component))
                await asyncio.sleep(1.0 / rate)
        else:
            s.offboard.configure(threaded=engine == "thread")
            s.offboard.feed(sp)
            await s.offboard.start(set_mode=False)
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                s.offboard.feed(sp)
                await asyncio.sleep(0.01)
            await s.offboard.stop()
    finally:
        if hog is not None:
            hog.cancel()
        await s.close()


def _jitter_run(rate: float, seconds: float, busy: bool, engine: str, loop_busy: bool = False) -> list[float]:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    port = _free_port()
    proc = ctx.Process(target=_responder_proc, args=(port, seconds + 6.0, q), daemon=True)
    proc.start()
    hog = _busy() if busy else None
    try:
        assert q.get(timeout=30)[0] == "ready"
        asyncio.run(_stream(port, rate, seconds, engine, loop_busy))
        kind, stamps = q.get(timeout=seconds + 30)
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
        proc.join(10)
        if proc.is_alive():
            proc.terminate()
    return [b - a for a, b in zip(stamps, stamps[1:])]


async def _command_rtts(port: int, n: int) -> list[float]:
    from mavlink_bridge import System
    from asv_common.mavlink import mavlink

    s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=15)
    out = []
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            await s.commands.long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            out.append(time.perf_counter() - t0)
    finally:
        await s.close()
    return out


def _raw_rtts(port: int, n: int) -> list[float]:
    """The floor: a blocking socket + pymavlink, PARAM_REQUEST_READ -> PARAM_VALUE."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import common as mavlink

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(5)
    mav = mavlink.MAVLink(None, 245, 191)
    data, peer = sock.recvfrom(65536)
    out = []
    for _ in range(n):
        pkt = mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(mav)
        t0 = time.perf_counter()
        sock.sendto(pkt, peer)
        while True:
            data, _ = sock.recvfrom(65536)
            msgs = mav.parse_buffer(data) or []
            if any(m.get_type() == "COMMAND_ACK" for m in msgs):
                break
        out.append(time.perf_counter() - t0)
    sock.close()
    return out


def _rtt_run(n: int, raw: bool, busy: bool) -> list[float]:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    port = _free_port()
    proc = ctx.Process(target=_responder_proc, args=(port, 60.0, q), daemon=True)
    proc.start()
    hog = _busy() if busy else None
    try:
        assert q.get(timeout=30)[0] == "ready"
        return _raw_rtts(port, n) if raw else asyncio.run(_command_rtts(port, n))
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
        proc.terminate()
        proc.join(10)


def run(args) -> list[Figure]:
    figs: list[Figure] = []
    period_ms = 1000.0 / args.rate
    conditions = [("+busy-loop process", True, False), ("no extra load", False, False),
                  ("event loop blocked 15 ms every 40 ms", False, True)]
    for method, engine in (("SetpointStreamer thread", "thread"), ("SetpointStreamer asyncio", "asyncio"),
                           ("naive sleep loop", "naive")):
        for label, busy, loop_busy in conditions:
            if engine == "naive" and loop_busy:
                continue
            iv = [x * 1000.0 for x in _jitter_run(args.rate, args.seconds, busy, engine, loop_busy)]
            ctx = {"method": method, "load": label, "rate_hz": args.rate, "samples": len(iv),
                   "loadavg_1m": round(os.getloadavg()[0], 2)}
            dev = [abs(x - period_ms) for x in iv]
            achieved = 1000.0 / (sum(iv) / len(iv)) if iv else float("nan")
            figs += [Figure("setpoint interval p50", percentile(iv, 50), "ms", ctx),
                     Figure("setpoint interval p99", percentile(iv, 99), "ms", ctx),
                     Figure("setpoint jitter |dt-T| p99", percentile(dev, 99), "ms", ctx),
                     Figure("setpoint rate achieved", achieved, "Hz", ctx)]
    for method, raw in (("CommandSender (asyncio)", False), ("raw blocking socket (floor)", True)):
        rtt = [x * 1000.0 for x in _rtt_run(args.commands, raw, busy=True)]
        ctx = {"method": method, "load": "+busy-loop process", "samples": len(rtt),
               "loadavg_1m": round(os.getloadavg()[0], 2)}
        figs += [Figure("command round trip p50", percentile(rtt, 50), "ms", ctx),
                 Figure("command round trip p99", percentile(rtt, 99), "ms", ctx)]
    return figs
