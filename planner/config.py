"""Planner configuration: weights of the seed's cost c(path), constraints, and the search settings.

For: ``RefineRRT`` (planner/rrt.py), the macro expansion (planner/macro.py), the replanner
(planner/replan.py) and the path monitor (companion/monitor.py).
Consumes: the ``planner:`` section of the companion config (``configs/companion.yaml``) or any file or dict with
one.  Produces: a frozen, validated ``PlannerConfig``.
Every field states its unit; bad values raise ``PlannerConfigError`` naming the field and the file.

Paper: AIRobots (seed), "Path Planner": c(path) = c_lng·p_lng + c_ang·p_ang + c_way·p_way + c_obs·p_obs +
c_unk·p_unk, constraints (minimum obstacle distance, maximum yaw and pitch angles, timeout, threshold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from asv_common.yamlio import ConfigError, load_yaml

ALGORITHMS = ("refine_rrt", "rrtconnect", "rrtstar", "informed_rrtstar", "bitstar")
UNKNOWN_MODES = ("forbid", "penalise")


class PlannerConfigError(ValueError):
    """A planner config value that makes no sense; the message names the field."""


@dataclass(frozen=True, slots=True)
class CostWeights:
    """The seed's p_lng, p_ang, p_way, p_obs, p_unk (all >= 0, not all zero)."""

    length: float = 1.0          # per metre of path
    angular: float = 0.5         # per radian of yaw change or heading turn
    waypoints: float = 0.2       # per intermediate waypoint
    obstacle: float = 3.0        # per metre flown "near" an obstacle (see obstacle_range_m)
    unknown: float = 10.0        # per metre flown through unknown space (when unknown is penalised)


@dataclass(frozen=True, slots=True)
class SpeedBand:
    """Segments whose minimum clearance is below ``below_clearance_m`` get these constraints."""

    below_clearance_m: float
    max_speed_m_s: float
    e_max_m: float


def _default_bands() -> tuple[SpeedBand, ...]:
    # The seed's controller table: Cont.3 (0.1 m, 0.1 m/s), Cont.2 (0.15 m, 0.25 m/s), Cont.1 (0.25 m, 0.5 m/s).
    return (SpeedBand(1.0, 0.1, 0.1), SpeedBand(2.0, 0.25, 0.15), SpeedBand(math.inf, 0.5, 0.25))


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """All planner settings.  Lengths in metres, angles in radians, times in seconds."""

    algorithm: str = "refine_rrt"          # refine_rrt | rrtconnect | rrtstar | informed_rrtstar | bitstar
    min_clearance_m: float = 0.5           # minimum obstacle distance of every point of the path, measured
                                           # from the vehicle's body (its centre keeps body_radius_m more)
    body_radius_m: float = 0.3             # the vehicle's size: centre to the tip of its arms or guards (the
                                           # F450: ~0.30 m; configs/vehicle.yaml contact.body_radius_m), 0..5 m
    grid_resolution_m: float = 0.2         # clearance lookup grid (at least the map's resolution)
    block_cells: int = 8                   # fine cells per lazy block edge (coarse cell = block_cells·res)
    check_step_m: float = 0.05             # motion validation step along segments
    max_yaw_change_rad: float = math.pi / 2    # per segment
    max_climb_angle_rad: float = math.radians(60.0)  # |climb or dive| of a segment vs the horizontal
    yaw_weight_m_per_rad: float = 0.5      # how far one radian of yaw counts in the planner's metric
    unknown: str = "penalise"              # penalise (the seed's c_unk term) | forbid: never-observed space
    obstacle_range_m: float = 1.5          # proximity cost grows inside this clearance
    weights: CostWeights = field(default_factory=CostWeights)
    range_m: float = 2.0                   # RRT extension length (m); 0 = OMPL's default (0.2 x the extent)
    ompl_objective: str = "seed"           # optimizing planners: seed (c(path) per motion, in Python) | length
                                           # (OMPL's C++ path length; c(path) is still what is reported)
    simplify: bool = True                  # OMPL PathSimplifier (shortcutting) after each solve
    refine_passes: int = 40                # cost-aware shortcut/perturb attempts per solve (refine_rrt)
    max_iterations: int = 0                # RRT solves per plan() call; 0 = until threshold/timeout/stop
    stall_iterations: int = 12             # also stop after this many solves without a better path (0 = off;
                                           # ignored when plan() is given max_iterations)
    solve_steps: int = 1000                # an RRT solve restarts after this many planner steps, the next
                                           # failed one gets twice as many (cuts heavy tails, deterministic)
    goal_tolerance_m: float = 0.05         # accepted distance of the path's end to the goal
    guide_max_expansions: int = 200000     # refine_rrt: cells the A* guide (planner/guide.py) may expand
                                           # before the RRT solves take over (0 = no guide)
    guide_after_steps: int = 300           # refine_rrt: the guide runs when a first RRT solve of this many
                                           # planner steps found nothing (0 = the guide first)
    speed_bands: tuple[SpeedBand, ...] = field(default_factory=_default_bands)
    # path monitor (companion/monitor.py) and replanning (planner/replan.py)
    monitor_latency_s: float = 0.2         # detection + command latency added to the time to brake
    escape_distance_m: float = 1.5         # how far an Escape retreats
    escape_speed_m_s: float = 0.5          # speed assumed for the time to escape
    replan_time_min_s: float = 0.05        # smallest budget given to a replan
    replan_time_max_s: float = 1.0         # largest budget given to a replan
    replan_time_per_m_s: float = 0.01      # estimatedRepTime without measurements: extra budget per metre to go
    replan_time_factor: float = 2.0        # estimatedRepTime from measurements: this many times the p95 of
                                           # recent first-solution times (1..20)

    def __post_init__(self) -> None:
        validate(self)

    def with_(self, **changes: Any) -> "PlannerConfig":
        return replace(self, **changes)

    @property
    def centre_clearance_m(self) -> float:
        """The distance the vehicle's centre keeps from obstacles: body radius + minimum clearance (m).
        The map's ``clearance_m`` is a point's distance, so this is what it is compared with."""
        return self.body_radius_m + self.min_clearance_m


def _bad(field_name: str, msg: str, source: str = "") -> PlannerConfigError:
    where = f"{source}: " if source else ""
    return PlannerConfigError(f"{where}{field_name}: {msg}")


def _num(name: str, v: Any, *, lo: float | None = None, hi: float | None = None, strict_lo: bool = False,
         allow_inf: bool = False) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _bad(name, f"must be a number, got {v!r}")
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise _bad(name, f"must be finite, got {v!r}")
    if lo is not None and (v <= lo if strict_lo else v < lo):
        raise _bad(name, f"must be {'>' if strict_lo else '>='} {lo}, got {v!r}")
    if hi is not None and v > hi:
        raise _bad(name, f"must be <= {hi}, got {v!r}")


def validate(c: PlannerConfig) -> None:
    if c.algorithm not in ALGORITHMS:
        raise _bad("algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {c.algorithm!r}")
    if c.ompl_objective not in ("seed", "length"):
        raise _bad("ompl_objective", f"must be seed or length, got {c.ompl_objective!r}")
    if c.unknown not in UNKNOWN_MODES:
        raise _bad("unknown", f"must be one of {', '.join(UNKNOWN_MODES)}, got {c.unknown!r}")
    _num("min_clearance_m", c.min_clearance_m, lo=0.0)
    _num("body_radius_m", c.body_radius_m, lo=0.0, hi=5.0)
    _num("grid_resolution_m", c.grid_resolution_m, lo=0.01, hi=5.0)
    if not isinstance(c.block_cells, int) or isinstance(c.block_cells, bool) or not 2 <= c.block_cells <= 32:
        raise _bad("block_cells", f"must be an integer in 2..32, got {c.block_cells!r}")
    _num("check_step_m", c.check_step_m, lo=0.001, hi=1.0)
    _num("max_yaw_change_rad", c.max_yaw_change_rad, lo=0.0, hi=2 * math.pi, strict_lo=True)
    _num("max_climb_angle_rad", c.max_climb_angle_rad, lo=0.0, hi=math.pi / 2, strict_lo=True)
    _num("yaw_weight_m_per_rad", c.yaw_weight_m_per_rad, lo=0.0, hi=10.0, strict_lo=True)
    _num("obstacle_range_m", c.obstacle_range_m, lo=0.0, strict_lo=True)
    _num("range_m", c.range_m, lo=0.0)
    _num("goal_tolerance_m", c.goal_tolerance_m, lo=0.0, strict_lo=True)
    for n in ("refine_passes", "max_iterations", "solve_steps", "stall_iterations", "guide_max_expansions",
              "guide_after_steps"):
        v = getattr(c, n)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise _bad(n, f"must be an integer >= 0, got {v!r}")
    if not isinstance(c.simplify, bool):
        raise _bad("simplify", f"must be true or false, got {c.simplify!r}")
    w = c.weights
    for f in fields(CostWeights):
        _num(f"weights.{f.name}", getattr(w, f.name), lo=0.0)
    if all(getattr(w, f.name) == 0 for f in fields(CostWeights)):
        raise _bad("weights", "at least one weight must be > 0")
    if not c.speed_bands:
        raise _bad("speed_bands", "needs at least one band")
    prev = -math.inf
    for i, b in enumerate(c.speed_bands):
        _num(f"speed_bands[{i}].below_clearance_m", b.below_clearance_m, lo=0.0, allow_inf=True)
        _num(f"speed_bands[{i}].max_speed_m_s", b.max_speed_m_s, lo=0.0, strict_lo=True)
        _num(f"speed_bands[{i}].e_max_m", b.e_max_m, lo=0.0, strict_lo=True)
        if b.below_clearance_m <= prev:
            raise _bad("speed_bands", "below_clearance_m must increase from band to band")
        prev = b.below_clearance_m
    if not math.isinf(c.speed_bands[-1].below_clearance_m):
        raise _bad("speed_bands", "the last band must have below_clearance_m: .inf (it covers open space)")
    _num("monitor_latency_s", c.monitor_latency_s, lo=0.0)
    _num("escape_distance_m", c.escape_distance_m, lo=0.0, strict_lo=True)
    _num("escape_speed_m_s", c.escape_speed_m_s, lo=0.0, strict_lo=True)
    _num("replan_time_min_s", c.replan_time_min_s, lo=0.0, strict_lo=True)
    _num("replan_time_max_s", c.replan_time_max_s, lo=c.replan_time_min_s)
    _num("replan_time_per_m_s", c.replan_time_per_m_s, lo=0.0)
    _num("replan_time_factor", c.replan_time_factor, lo=1.0, hi=20.0)


def config_from_dict(data: Any, source: str = "<planner config>") -> PlannerConfig:
    """Build a config from a mapping (the YAML's ``planner:`` section or the whole file)."""
    if isinstance(data, dict) and set(data) == {"planner"}:
        data = data["planner"]
    if not isinstance(data, dict):
        raise _bad("planner", f"must be a mapping, got {type(data).__name__}", source)
    known = {f.name for f in fields(PlannerConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise _bad(unknown[0], f"unknown key (known: {', '.join(sorted(known))})", source)
    kw: dict[str, Any] = dict(data)
    try:
        if "weights" in kw:
            wd = kw["weights"]
            if not isinstance(wd, dict):
                raise _bad("weights", "must be a mapping", source)
            wk = {f.name for f in fields(CostWeights)}
            bad = sorted(set(wd) - wk)
            if bad:
                raise _bad(f"weights.{bad[0]}", f"unknown key (known: {', '.join(sorted(wk))})", source)
            kw["weights"] = CostWeights(**wd)
        if "speed_bands" in kw:
            bands = []
            for i, bd in enumerate(kw["speed_bands"] or []):
                if not isinstance(bd, dict) or set(bd) != {"below_clearance_m", "max_speed_m_s", "e_max_m"}:
                    raise _bad(f"speed_bands[{i}]", "needs exactly below_clearance_m, max_speed_m_s, e_max_m",
                               source)
                bands.append(SpeedBand(float(bd["below_clearance_m"]), bd["max_speed_m_s"], bd["e_max_m"]))
            kw["speed_bands"] = tuple(bands)
        return PlannerConfig(**kw)
    except PlannerConfigError as exc:
        if source and not str(exc).startswith(source):
            raise PlannerConfigError(f"{source}: {exc}") from None
        raise
    except TypeError as exc:
        raise _bad("planner", str(exc), source) from None


def load_planner_config(path: str | Path) -> PlannerConfig:
    """Read and validate a planner config file (a ``planner:`` mapping; read through ``asv_common.yamlio``:
    capped, UTF-8, bounded; a file that cannot be read or parsed is a ``PlannerConfigError`` naming file and
    line)."""
    p = Path(path)
    try:
        data = load_yaml(p)
    except ConfigError as exc:
        raise PlannerConfigError(str(exc)) from None
    return config_from_dict(data, str(p))
