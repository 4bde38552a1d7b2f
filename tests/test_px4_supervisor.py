"""The companion's Primitive Supervisor flying a real PX4 SITL: FlyLinearTo legs and a FlyCircular at the
cont1 and transit profiles' table speeds, with the PX4 parameters that PX4 SIH needs to keep them
(``asv.bench.px4.px4_sih_params``: the profile's limits inside PX4's ranges, the position/velocity gains
and a speed limit with headroom - docs/px4.md).  The Control Manager here selects and limits only
(``params=None``): the parameters are written by the test, as the PX4 mapping of the Control Manager
will write them."""

from __future__ import annotations

import math

import pytest

from asv.bench.px4 import px4_sih_params
from asv_common.profiles import load_profiles
from companion.control_manager import ControlManager
from companion.supervisor import PrimitiveStatus, PrimitiveSupervisor
from planner.primitives import FlyCircular, FlyLinearTo
from tests.px4fixture import connect, hover, land, px4, run  # noqa: F401

pytestmark = pytest.mark.px4


def test_supervisor_flies_legs_and_a_circle_within_e_max_on_px4(px4):  # noqa: F811  (px4 fixture)
    async def main():
        from mavlink_bridge.connection import MonotonicClock
        clock = MonotonicClock()
        s = await connect(px4, clock=clock)
        table = load_profiles()
        cm = ControlManager(table, None, speed_margin=1.0)
        sup = PrimitiveSupervisor(s, clock, cm)
        results = []
        try:
            st = await hover(s, 3.0)
            p = st.position_ned_m
            await sup.start()
            for name, k in (("cont1", 2.0), ("transit", 4.0)):
                prof = table.by_name(name)
                for key, value in px4_sih_params(prof, min(prof.max_vel_m_s[:2])).items():
                    await s.params.set(key, value)
                z = p[2]
                legs = FlyLinearTo([(p[0] + k, p[1], z), (p[0] + k, p[1] + k / 2, z), (p[0], p[1], z)])
                circle = FlyCircular((p[0], p[1], z), (p[0] + k / 2, p[1] + k / 2, z), (p[0], p[1] + k, z))
                for prim in (legs, circle):
                    r = await sup.execute(prim, profile=name)
                    results.append((name, r))
                    assert r.status is PrimitiveStatus.SUCCEEDED, (name, r)
                    # the supervisor's own bound: never beyond 2 x e_max for more than its grace time
                    assert r.max_tracking_error_m < 2 * prof.e_max_m, (name, r)
                    assert math.dist(r.final_pos_ned_m, (p[0], p[1], z)) < prof.e_max_m + 0.1
            await sup.stop()
            await land(s)
        finally:
            await sup.stop()
            await s.close()
        return results

    results = run(main(), timeout_s=240)
    assert [n for n, _ in results] == ["cont1", "cont1", "transit", "transit"]
