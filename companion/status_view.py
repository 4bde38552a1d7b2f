"""``asv op status`` (live) and ``asv op teleop``: the operator's terminal views, built on ``rich``.

``run_live_status(client)``: subscribes to the vehicle's telemetry, events, intention stack and autonomy state
over zenoh and redraws a view (vehicle pose and mode, autonomy level and who holds control, open proposals,
goals with their intention stacks, the active controller profile, link health, the last events) until Ctrl-C.
``run_teleop(client, ...)``: the keyboard as a velocity stick (keys auto-repeat while held; releasing them stops
the vehicle within the companion's teleop dead-man), or JSON commands from stdin.
Consumes: an ``OpClient``.  Produces: terminal output and teleop commands.
"""

from __future__ import annotations

import json
import select
import sys
import threading
import time
from collections import deque

KEYS = {"w": (1, 0, 0, 0), "s": (-1, 0, 0, 0), "d": (0, 1, 0, 0), "a": (0, -1, 0, 0),
        "f": (0, 0, 1, 0), "r": (0, 0, -1, 0), "e": (0, 0, 0, 1), "q": (0, 0, 0, -1)}


def _fmt(v, nd=2) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def run_live_status(client) -> int:
    from rich.console import Group
    from rich.live import Live
    from rich.panel import Panel
    from rich.table import Table

    latest: dict[str, dict] = {}
    events: deque[str] = deque(maxlen=10)
    lock = threading.Lock()

    def on_tel(sample) -> None:
        try:
            d = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with lock:
            latest[str(sample.key_expr).split(f"{client.prefix}/", 1)[-1]] = d

    def on_ev(sample) -> None:
        try:
            e = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        t = e.get("time_s", e.get("t_s", 0)) or 0
        rest = " ".join(f"{k}={str(v)[:40]}" for k, v in e.items()
                        if k not in ("time_s", "t_s", "kind", "wall_time", "source"))
        with lock:
            events.append(f"{t:9.2f}  {e.get('kind', '?'):<18} {rest[:110]}")

    s = client.session
    subs = [s.declare_subscriber(f"{client.prefix}/telemetry/*", on_tel),
            s.declare_subscriber(f"{client.prefix}/executive/*", on_tel),
            s.declare_subscriber(f"{client.prefix}/events", on_ev)]

    def view():
        with lock:
            d = dict(latest)
            ev = list(events)
        p, m, ln = d.get("telemetry/pose", {}), d.get("telemetry/mode", {}), d.get("telemetry/landed", {})
        b, lk = d.get("telemetry/battery", {}), d.get("telemetry/link", {})
        au = d.get("executive/autonomy") or d.get("telemetry/autonomy") or {}
        ctl = d.get("telemetry/control", {})
        top = Table.grid(padding=(0, 2))
        top.add_row("vehicle", f"{client.vehicle_id}   mode {m.get('mode', '-')}   "
                    f"armed {d.get('telemetry/armed', {}).get('armed', '-')}   landed {ln.get('landed_state', '-')}")
        top.add_row("pose NED", f"{_fmt(p.get('north_m'))} {_fmt(p.get('east_m'))} {_fmt(p.get('down_m'))} m   "
                    f"yaw {_fmt(p.get('yaw_rad'))} rad")
        top.add_row("autonomy", f"{au.get('level', '-')}   control: {au.get('holder', '-')}   "
                    f"executive level {au.get('executive_level', '-')}")
        top.add_row("controller", f"profile {ctl.get('profile', '-')}   mode {ctl.get('operative_mode', '-')}   "
                    f"primitive {ctl.get('primitive', '-')}   error {_fmt(ctl.get('tracking_error_m'), 3)} m")
        top.add_row("battery / link", f"{_fmt(b.get('voltage_v'))} V {_fmt(b.get('remaining'))}   "
                    f"link ok={lk.get('ok', '-')} hb_age={_fmt(lk.get('heartbeat_age_s'))} s "
                    f"offboard={lk.get('offboard', '-')}")
        goals = Table("goal", "label", "status", "intention stack", box=None, pad_edge=False)
        for g in (d.get("executive/intentions", {}) or {}).get("goals", [])[:12]:
            goals.add_row(str(g.get("id")), str(g.get("label"))[:28], str(g.get("status")),
                          " > ".join(g.get("stack", []))[:80])
        prop = d.get("executive/proposal", {})
        parts = [Panel(top, title=f"asv {client.vehicle_id}"), Panel(goals, title="mission "
                 + str((d.get("executive/intentions", {}) or {}).get("mission", "-")))]
        if prop and prop.get("decision") == "open":
            parts.append(Panel(f"[{prop.get('id')}] {prop.get('kind')}: {prop.get('reason')}\n"
                               f"asv op call approve '{{\"proposal_id\": {prop.get('id')}}}'  |  veto",
                               title="proposal waiting for you"))
        parts.append(Panel("\n".join(ev) or "(none yet)", title="events"))
        return Group(*parts)

    try:
        with Live(view(), refresh_per_second=4, screen=False) as live:
            while True:
                time.sleep(0.25)
                live.update(view())
    except KeyboardInterrupt:
        return 0
    finally:
        for sub in subs:
            sub.undeclare()


def run_teleop(client, *, speed_m_s: float = 0.5, take: bool = False, stdin_json: bool = False,
               rate_hz: float = 10.0) -> int:
    import zenoh
    if not (0.01 <= speed_m_s <= 10):
        print("asv op teleop: --speed must be within 0.01 .. 10 m/s", file=sys.stderr)
        return 2
    if take:
        rep = client.call("takeover", {})
        if not rep.get("accepted") and "already holds" not in str(rep.get("reason")):
            print(f"asv op teleop: takeover refused: {rep.get('reason')}", file=sys.stderr)
            return 1
    key = f"{client.prefix}/teleop" + (f"/@{client.user}" if client.user else "")
    pub = client.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
    seq = 0
    if stdin_json:
        for line in sys.stdin:
            line = line.strip()
            if not line:
                continue
            try:
                json.loads(line)
            except ValueError:
                print(f"asv op teleop: not JSON, skipped: {line[:60]}", file=sys.stderr)
                continue
            pub.put(line.encode())
        return 0
    import termios
    import tty
    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    cmd = (0.0, 0.0, 0.0, 0.0)
    last_key = 0.0
    print("teleop: w/s forward/back, a/d left/right, r/f up/down, q/e yaw, space stop, x quit\r")
    try:
        tty.setcbreak(fd)
        while True:
            r, _, _ = select.select([sys.stdin], [], [], 1.0 / rate_hz)
            now = time.monotonic()
            if r:
                ch = sys.stdin.read(1)
                if ch in ("x", "\x03"):
                    break
                if ch == " ":
                    cmd = (0.0, 0.0, 0.0, 0.0)
                elif ch in KEYS:
                    k = KEYS[ch]
                    cmd = (k[0] * speed_m_s, k[1] * speed_m_s, k[2] * speed_m_s, k[3] * 0.5)
                    last_key = now
            if now - last_key > 0.35:      # the key was released (no more auto-repeat): stop
                cmd = (0.0, 0.0, 0.0, 0.0)
            seq += 1
            pub.put(json.dumps({"vel_frd_m_s": list(cmd[:3]), "yaw_rate_rad_s": cmd[3], "seq": seq}).encode())
            sys.stdout.write(f"\r forward {cmd[0]:+.2f}  right {cmd[1]:+.2f}  down {cmd[2]:+.2f}  "
                             f"yaw rate {cmd[3]:+.2f}   ")
            sys.stdout.flush()
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)
        for _ in range(3):
            pub.put(json.dumps({"vel_frd_m_s": [0, 0, 0], "yaw_rate_rad_s": 0, "seq": seq + 1}).encode())
        pub.undeclare()
        print()
    return 0


__all__ = ["run_live_status", "run_teleop"]
