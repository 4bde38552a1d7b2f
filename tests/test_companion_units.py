"""Companion pieces without processes: clocks, the config schema (sections, errors naming
file:line:field, one-line section registration), the app lifecycle (start/stop, no stray tasks,
safe ending) against the in-test responder (a test double) over real UDP."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from companion import config as cfgmod
from companion.app import CompanionApp
from companion.clock import ManualClock, ScaledClock
from companion.config import load_config, load_config_text, setting
from asv_common.yamlio import ConfigError
from tests.conftest import CONFIGS, free_udp_port


def test_scaled_clock_runs_faster_and_sleeps_in_its_time():
    async def main():
        c = ScaledClock(20.0)
        t0 = c.now_s()
        loop = asyncio.get_running_loop()
        w0 = loop.time()
        await c.sleep(2.0)                 # 2 s of vehicle time = 0.1 s wall
        return c.now_s() - t0, loop.time() - w0, c.to_wall_s(2.0)

    sim_dt, wall_dt, wall_of_2s = asyncio.run(main())
    assert sim_dt >= 2.0 and wall_of_2s == pytest.approx(0.1)
    with pytest.raises(ValueError):
        ScaledClock(0)


def test_manual_clock_wakes_sleepers_in_order():
    async def main():
        c = ManualClock()
        order = []

        async def sleeper(name, s):
            await c.sleep(s)
            order.append((name, c.now_s()))

        tasks = [asyncio.ensure_future(sleeper("b", 2.0)), asyncio.ensure_future(sleeper("a", 1.0))]
        await asyncio.sleep(0)
        c.advance(0.5)
        await asyncio.sleep(0)
        assert order == []
        c.advance(1.0)
        await asyncio.sleep(0)
        c.advance(1.0)
        await asyncio.gather(*tasks)
        return order

    assert asyncio.run(main()) == [("a", 1.5), ("b", 2.5)]


def test_shipped_config_loads_and_defaults_match_px4_conventions():
    c = load_config(CONFIGS / "companion.yaml")
    assert c.bridge.autopilot_url == "udpin://:14540" and c.bridge.compid == 191
    assert c.bridge.setpoint_rate_hz == 50.0 and c.shutdown.action in ("land", "hold")
    assert load_config(None).zenoh.mode == "peer"
    assert "bridge.deadman_s = 0.5 s" in cfgmod.describe()


@pytest.mark.parametrize("text,where", [
    ("bridge:\n  deadman_s: 0\n", "x.yaml:2: bridge.deadman_s"),
    ("bridge:\n  signing:\n    enabled: yes please\n", "x.yaml:3: bridge.signing.enabled"),
    ("telemetry:\n  pose_hz: 10\n  attitude: 3\n", "x.yaml:3: telemetry.attitude: unknown field"),
    ("nosection:\n  a: 1\n", "x.yaml:1: nosection: unknown field"),
    ("shutdown:\n  action: crash\n", "x.yaml:2: shutdown.action"),
    ("zenoh:\n  listen: tcp/127.0.0.1:7447\n", "x.yaml:2: zenoh.listen"),
    ("companion:\n  speed: -2\n", "x.yaml:2: companion.speed"),
])
def test_config_errors_name_file_line_and_field(text, where):
    with pytest.raises(ConfigError) as ei:
        load_config_text(text, "x.yaml")
    assert str(ei.value).startswith(where), str(ei.value)


@dataclasses.dataclass(frozen=True, slots=True)
class _MappingSettings:
    voxel_m: float = setting(0.1, unit="m", min=0.01, max=1.0, doc="voxel size")
    bounds_min_m: tuple[float, float, float] = setting((-10.0, -10.0, -5.0), unit="m")


def test_adding_a_section_is_one_line(monkeypatch):
    monkeypatch.setitem(cfgmod.SECTIONS, "mapping", f"{__name__}:_MappingSettings")
    c = load_config_text("mapping:\n  voxel_m: 0.2\n  bounds_min_m: [-1, -2, -3]\n", "m.yaml")
    assert c.mapping.voxel_m == 0.2 and c.mapping.bounds_min_m == (-1.0, -2.0, -3.0)
    assert load_config_text("", "m.yaml").mapping.voxel_m == 0.1
    with pytest.raises(ConfigError, match="m.yaml:2: mapping.voxel_m"):
        load_config_text("mapping:\n  voxel_m: 5\n", "m.yaml")


def test_app_lifecycle_starts_stops_components_and_leaves_no_tasks(tmp_path):
    from mavlink_bridge import System
    from mavlink_bridge.responder import Responder

    port = free_udp_port()

    class Probe:
        def __init__(self):
            self.log = []

        async def start(self, tg):
            self.log.append("start")
            tg.create_task(asyncio.sleep(3600))      # a forgotten task: the group must still end

        async def stop(self):
            self.log.append("stop")

    async def main():
        with Responder(port):
            system = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5)
            cfg = load_config(None)
            app = CompanionApp(cfg, ScaledClock(1.0), system, None, run_dir=tmp_path)
            probe = app.add(Probe())
            with pytest.raises(TypeError):
                app.add(object())
            runner = asyncio.ensure_future(app.run())
            await asyncio.sleep(0.3)
            app.request_stop("test")
            await asyncio.wait_for(runner, 10)
            others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            return probe.log, others, system

    log, others, system = asyncio.run(main())
    assert log == ["start", "stop"] and others == []
    text = (tmp_path / "events.jsonl").read_text()
    assert '"kind": "started"' in text and '"kind": "safe_ending"' in text and '"kind": "stopped"' in text


def test_a_failing_component_ends_the_run_safely(tmp_path):
    from mavlink_bridge import System
    from mavlink_bridge.responder import Responder

    port = free_udp_port()

    class Crasher:
        async def start(self, tg):
            async def boom():
                await asyncio.sleep(0.2)
                raise RuntimeError("planner thread died")
            tg.create_task(boom())

        async def stop(self):
            pass

    async def main():
        with Responder(port):
            system = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5)
            app = CompanionApp(load_config(None), ScaledClock(1.0), system, None, run_dir=tmp_path)
            app.add(Crasher())
            await asyncio.wait_for(app.run(), 10)
            return app

    app = asyncio.run(main())
    assert app.failed and "planner thread died" in app.stop_reason
    text = (tmp_path / "events.jsonl").read_text()
    assert '"kind": "component_failed"' in text and '"kind": "safe_ending"' in text


@pytest.mark.parametrize("action,expect_cmd", [("land", 21), ("hold", 176), ("none", None)])
def test_safe_ending_follows_the_config_when_flying(tmp_path, action, expect_cmd):
    """SIGTERM/stop while armed in the air: land (NAV_LAND=21), hold (DO_SET_MODE=176 AUTO.LOITER) or
    nothing, as configured; the responder (a test double) records what it was told."""
    from mavlink_bridge import System
    from mavlink_bridge.responder import Responder
    from asv_common.px4 import custom_mode

    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            r.armed = True
            r.custom_mode = custom_mode("POSCTL")
            system = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5)
            await system.wait_for(lambda s: s.armed, 5)
            cfg = load_config_text(f"shutdown:\n  action: {action}\n")
            app = CompanionApp(cfg, ScaledClock(1.0), system, None, run_dir=tmp_path)
            runner = asyncio.ensure_future(app.run())
            await asyncio.sleep(0.2)
            n0 = len(r.log.commands)
            app.request_stop("SIGTERM")
            await asyncio.wait_for(runner, 10)
            return [c for c, _ in r.log.commands[n0:] if c != 512], r.custom_mode

    cmds, mode = asyncio.run(main())
    if expect_cmd is None:
        assert cmds == [] and mode == custom_mode("POSCTL")
    else:
        assert cmds[:1] == [expect_cmd]
    if action == "hold":
        assert mode == custom_mode("AUTO.LOITER")
