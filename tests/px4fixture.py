"""A real PX4 SITL for tests (``asv.launchers.px4``): one PX4 per test module, its own instance.

    from tests.px4fixture import px4, run   # noqa: F401  (the fixture is found by name)

    pytestmark = pytest.mark.px4

    def test_x(px4):
        async def main():
            s = await System.connect(px4.api_url)
            ...
        run(main())

The fixture skips - the one skip these tests allow - when ``../shared/px4-sitl`` is missing, saying so;
any other launch failure (PX4 exits early, not ready in time, no free instance) is an error with PX4's
log.  A PX4 run costs ~5-8 s to start and flies in real time, so each module shares one.
"""

from __future__ import annotations

import asyncio
import math
import os

import pytest

from asv.launchers.px4 import Px4Sitl, Px4SitlMissing, check_sitl_dir, start_px4


def require_sitl() -> None:
    try:
        check_sitl_dir()
    except Px4SitlMissing as exc:
        if os.environ.get("CI"):      # CI has ../shared: a missing PX4 there is a broken set-up, not a skip
            pytest.fail(f"PX4 SITL not available in CI: {exc}")
        pytest.skip(f"PX4 SITL not available: {exc}")


@pytest.fixture(scope="module")
def px4(tmp_path_factory) -> Px4Sitl:
    require_sitl()
    with start_px4(tmp_path_factory.mktemp("px4")) as p:
        yield p
        assert p.alive(), f"PX4 died during the tests:\n{p.log_tail()}"


def run(coro, timeout_s: float = 180.0):
    return asyncio.run(asyncio.wait_for(coro, timeout_s))


async def connect(px4: Px4Sitl, **kw):
    """``mavlink_bridge.System`` on the PX4's API link, healthy and with a position (<= 30 s)."""
    from mavlink_bridge import System
    s = await System.connect(px4.api_url, timeout_s=30, **kw)
    await s.wait_for(lambda st: st.health.all_ok and st.position_ned_m is not None, 30)
    return s


async def hover(s, alt_m: float, tol_m: float = 0.25, timeout_s: float = 40.0):
    """Arm, take off (AUTO.TAKEOFF through MIS_TAKEOFF_ALT) and wait until within ``tol_m`` of ``alt_m``
    above home with the climb over.  (PX4's local origin is the EKF's, not the ground: on the ground SIH
    reads z = +0.1..0.3 m, so heights are taken from HOME_POSITION's z.)"""
    st = await s.wait_for(lambda st: st.home is not None, 20)
    ground_z = st.home.position_ned_m[2]
    await s.action.arm()
    await s.action.takeoff(alt_m)
    return await s.wait_for(lambda st: st.position_ned_m is not None
                            and abs(ground_z - st.position_ned_m[2] - alt_m) < tol_m
                            and st.velocity_ned_m_s is not None and abs(st.velocity_ned_m_s[2]) < 0.2, timeout_s)


async def land(s, timeout_s: float = 60.0):
    from mavlink_bridge.types import LandedState
    await s.action.land()
    if s.offboard.streaming:
        await s.offboard.stop()
    return await s.wait_for(lambda st: st.landed_state == LandedState.ON_GROUND and not st.armed, timeout_s)


def horizontal_distance(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
