"""PX4 SITL and ``asv sim`` flying the same scenario, side by side (issue 11): the figures a companion meets.

The scenario is ``asv bench px4``'s (``asv.bench.px4.fly_autopilot``), on both autopilots in one test, in real
time, through ``mavlink_bridge`` exactly as the companion flies: command round trip (REQUEST_MESSAGE ->
COMMAND_ACK), take-off to 3 m through AUTO.TAKEOFF, OFFBOARD entry (stream first), then cont1 (e_max 0.25 m,
0.5 m/s) with the parameters the companion writes on PX4 SIH (``px4_sih_params``: the profile's limits with
speed headroom and the position/velocity gains - ``asv sim`` takes the same MPC_* parameters as PX4): a hover, a
leg out and back and a circle (position + velocity + acceleration feed-forward at 50 Hz), then the offboard
loss (the stream stops) until the autopilot leaves OFFBOARD, and landing.

asv sim flies it with ``ASV_EST_NOISE`` = ``SIH_LIKE_EST_NOISE_M`` (a position estimate that wanders as PX4
SIH's does; asv sim's default is a perfect estimate, with which its tracking error is about a quarter of PX4's:
0.05 against 0.21 m p95 in one run, docs/px4.md).  Asserted, with the tolerances of what remains different
(docs/px4.md, "Where PX4 and asv sim differ"):
- both answer every command, round trip p50 under 100 ms (PX4 2-12 ms, asv sim 3-40 ms on this shared machine);
- take-off to 3 m: asv sim within 0.35-1.5x PX4's time (PX4 7.5-12.5 s: spool-up, MPC_TKO_RAMP_T, climb, and a
  settle that its height estimate's noise stretches; asv sim 5.7-7.3 s);
- tracking: both keep flying in OFFBOARD; asv sim's hover floor and p95 within 0.5x-1.5x PX4's (+ 0.05 m), its
  max within 1.5x PX4's + 0.1 m, the best-fit velocity lag within 0.3 s of PX4's;
- offboard loss: both leave OFFBOARD for POSCTL (COM_OBL_RC_ACT 0) between COM_OF_LOSS_T (1 s) and 2.6 s after
  the last setpoint (PX4 shows its mode change in its next 1 Hz heartbeat: 1.0-2.0 s; asv sim at once).
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import pytest

from tests.px4fixture import require_sitl

# px4 and slow: it flies 3-4 min in real time, and once in six runs asv sim's side did not show leaving OFFBOARD
# within 10 s of the stream's stop (not reproduced since; issue 11's report): `scripts/test.sh --all` runs it
pytestmark = [pytest.mark.px4, pytest.mark.slow]


def _args() -> argparse.Namespace:
    from asv.bench.px4 import SIH_LIKE_EST_NOISE_M
    a = argparse.Namespace(profiles="cont1", tunings="px4-sih", speed_fraction=None, hover_s=4.0, alt=3.0,
                           sim_speed=1.0, rtt_count=10, sim_est_noise=SIH_LIKE_EST_NOISE_M,
                           takeoff_tol_m=0.3)      # PX4's height estimate (GNSS, 0.5 m noise) settles within 0.15 m
                                                   # only now and then: one run never did in 60 s
    a.profile_list = ["cont1"]
    a.tuning_list = ["px4-sih"]
    return a


def _by_name(figs, autopilot: str) -> dict[str, float]:
    out = {}
    for f in figs:
        if f.context.get("autopilot") == autopilot and f.name not in out:
            out[f.name] = f.value
            if f.name == "offboard loss -> left OFFBOARD":
                out["new_mode"] = f.context.get("new_mode")
    return out


def test_px4_and_asv_sim_fly_the_same_scenario_alike():
    require_sitl()
    from asv.bench.px4 import _run_px4, _run_sim, summary
    args = _args()
    with tempfile.TemporaryDirectory(prefix="asv-side-by-side-") as d:
        figs = _run_px4(args, Path(d) / "px4") + _run_sim(args, Path(d) / "sim")
    print("\n" + summary(figs))
    px4, sim = _by_name(figs, "px4"), _by_name(figs, "sim")
    for name, ap in (("px4", px4), ("sim", sim)):
        assert "run stopped: the autopilot left the flight" not in ap, (name, ap)
        assert ap["still flying in OFFBOARD after the flight"] == 1.0, name
        assert ap["command round trip p50"] < 100.0, (name, ap["command round trip p50"])
        assert math.isfinite(ap["take-off to 3 m"]), name
        assert 1.0 <= ap["offboard loss -> left OFFBOARD"] <= 2.6, (name, ap["offboard loss -> left OFFBOARD"])
        assert ap["new_mode"] == "POSCTL", name
    # PX4's climb ends in a settle its height estimate's noise stretches (7.5-12.5 s seen); asv sim 5.7-7.3 s
    assert 0.35 * px4["take-off to 3 m"] <= sim["take-off to 3 m"] <= 1.5 * px4["take-off to 3 m"]
    for fig in ("hover error p95 (floor)", "tracking error p95"):
        assert 0.5 * px4[fig] <= sim[fig] <= 1.5 * px4[fig] + 0.05, (fig, sim[fig], px4[fig])
    assert sim["tracking error max"] <= 1.5 * px4["tracking error max"] + 0.1
    assert abs(sim["velocity lag (best-fit delay)"] - px4["velocity lag (best-fit delay)"]) <= 0.3
