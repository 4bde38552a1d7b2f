"""The mapper's configuration schema (the ``mapper:`` section of ``configs/companion.yaml``), validated with
errors naming the field.

Consumes: the ``mapper:`` YAML mapping (or nothing: every field has a default).  Produces a frozen
``MapperConfig``.  Probabilities follow OctoMap's defaults (Hornung et al. 2013, "OctoMap: an efficient
probabilistic 3D mapping framework based on octrees"): hit 0.7, miss 0.4, clamping 0.12 / 0.97,
occupied above 0.5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

from mapper.types import PriorFreeSpace
from asv_common.yamlio import ConfigError, Fields, load_yaml

#: log-odds are stored as int8 multiples of this quantum (value -128 marks "unknown")
LOGODDS_QUANTUM = 0.05


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@dataclass(frozen=True, slots=True)
class MapperConfig:
    """Occupancy-map settings.  Every field: unit in the name, bounds checked in ``validate``."""

    #: edge of one cubic cell, metres (0.02 … 2.0)
    resolution_m: float = 0.1
    #: fixed map box in local NED metres; None = the world's ``bounds_ned_m``
    bounds_min_ned_m: tuple[float, float, float] | None = None
    bounds_max_ned_m: tuple[float, float, float] | None = None
    #: probability that a cell holding a ray end is occupied (0.5, 1)
    prob_hit: float = 0.7
    #: probability that a cell a ray passed through is occupied (0, 0.5)
    prob_miss: float = 0.4
    #: clamping of a cell's probability, so that it can change again quickly (0 < min < 0.5 < max < 1)
    clamp_min: float = 0.12
    clamp_max: float = 0.97
    #: a cell is occupied when its probability is above this
    occupied_threshold: float = 0.5
    #: points closer than this to the camera are ignored (m)
    min_range_m: float = 0.2
    #: rays longer than this are cut: free space up to here, no hit (m)
    max_range_m: float = 6.0
    #: clearance is exact up to this distance and reported as this beyond it (m)
    max_clearance_m: float = 2.0
    #: prior: what to do with cells the known geometry does not occupy
    prior_free_space: PriorFreeSpace = PriorFreeSpace.UNKNOWN
    #: prior: rasterize the ground (z = 0) as occupied
    prior_include_ground: bool = True
    #: frames older than this against the caller's clock are dropped as stale (s)
    max_frame_age_s: float = 2.0
    #: rolling window: the box follows the camera (``MapUpdater`` recentres it) instead of staying fixed
    rolling_window: bool = False
    #: rolling window: recentre when the camera is this far (per axis) from the box centre (m)
    recenter_distance_m: float = 4.0

    def validate(self) -> None:
        def bad(name: str, msg: str) -> ConfigError:
            return ConfigError(msg, source="mapper config", field=name)

        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise bad(f.name, f"must be finite, got {v!r}")
        if not 0.02 <= self.resolution_m <= 2.0:
            raise bad("resolution_m", f"{self.resolution_m} must be within [0.02, 2.0] m")
        if not 0.5 < self.prob_hit < 1.0:
            raise bad("prob_hit", f"{self.prob_hit} must be within (0.5, 1)")
        if not 0.0 < self.prob_miss < 0.5:
            raise bad("prob_miss", f"{self.prob_miss} must be within (0, 0.5)")
        if not 0.0 < self.clamp_min < self.occupied_threshold < self.clamp_max < 1.0:
            raise bad("clamp_min", "need 0 < clamp_min < occupied_threshold < clamp_max < 1")
        if abs(logit(self.clamp_min)) > 6.0 or abs(logit(self.clamp_max)) > 6.0:
            raise bad("clamp_max", "clamping log-odds must stay within +-6 (stored as int8)")
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise bad("max_range_m", "need 0 <= min_range_m < max_range_m")
        if self.max_range_m > 100.0:
            raise bad("max_range_m", f"{self.max_range_m} m is beyond any stereo camera (max 100)")
        if self.max_range_m / self.resolution_m > 250:
            raise bad("max_range_m", f"max_range_m / resolution_m = {self.max_range_m / self.resolution_m:.0f} "
                      "exceeds 250 cells (a scan's scratch box would be too large)")
        if not self.resolution_m <= self.max_clearance_m <= 20.0:
            raise bad("max_clearance_m", f"{self.max_clearance_m} must be within [resolution_m, 20] m")
        if self.max_clearance_m / self.resolution_m > 250:
            raise bad("max_clearance_m", "max_clearance_m / resolution_m must not exceed 250 cells")
        if self.max_frame_age_s <= 0:
            raise bad("max_frame_age_s", "must be positive")
        if self.recenter_distance_m < self.resolution_m:
            raise bad("recenter_distance_m", "must be at least one cell")
        if (self.bounds_min_ned_m is None) != (self.bounds_max_ned_m is None):
            raise bad("bounds_max_ned_m", "give both bounds_min_ned_m and bounds_max_ned_m, or neither")
        if self.bounds_min_ned_m is not None:
            if any(lo >= hi for lo, hi in zip(self.bounds_min_ned_m, self.bounds_max_ned_m)):
                raise bad("bounds_max_ned_m", "every max must exceed its min")
        if not isinstance(self.prior_free_space, PriorFreeSpace):
            raise bad("prior_free_space", f"must be one of {[p.value for p in PriorFreeSpace]}")

    # quantized log-odds (int8 units of LOGODDS_QUANTUM)
    @property
    def hit_q(self) -> int:
        return max(1, round(logit(self.prob_hit) / LOGODDS_QUANTUM))

    @property
    def miss_q(self) -> int:
        return min(-1, round(logit(self.prob_miss) / LOGODDS_QUANTUM))

    @property
    def clamp_min_q(self) -> int:
        return round(logit(self.clamp_min) / LOGODDS_QUANTUM)

    @property
    def clamp_max_q(self) -> int:
        return round(logit(self.clamp_max) / LOGODDS_QUANTUM)

    @property
    def occupied_q(self) -> int:
        return round(logit(self.occupied_threshold) / LOGODDS_QUANTUM)


def parse_mapper_config(data, source: str = "<mapper config>") -> MapperConfig:
    """Build a config from a YAML mapping (already loaded); unknown keys are errors."""
    f = Fields(data if data is not None else {}, source, "mapper")
    d = MapperConfig()
    kw = dict(
        resolution_m=f.float("resolution_m", d.resolution_m, min=0.02, max=2.0),
        prob_hit=f.float("prob_hit", d.prob_hit, min=0.5, max=1.0, exclusive_min=True),
        prob_miss=f.float("prob_miss", d.prob_miss, min=0.0, max=0.5, exclusive_min=True),
        clamp_min=f.float("clamp_min", d.clamp_min, min=0.0, max=0.5, exclusive_min=True),
        clamp_max=f.float("clamp_max", d.clamp_max, min=0.5, max=1.0),
        occupied_threshold=f.float("occupied_threshold", d.occupied_threshold, min=0.0, max=1.0),
        min_range_m=f.float("min_range_m", d.min_range_m, min=0.0),
        max_range_m=f.float("max_range_m", d.max_range_m, min=0.0, max=100.0, exclusive_min=True),
        max_clearance_m=f.float("max_clearance_m", d.max_clearance_m, min=0.0, max=20.0, exclusive_min=True),
        prior_free_space=PriorFreeSpace(f.str("prior_free_space", d.prior_free_space.value,
                                             choices=[p.value for p in PriorFreeSpace])),
        prior_include_ground=f.bool("prior_include_ground", d.prior_include_ground),
        max_frame_age_s=f.float("max_frame_age_s", d.max_frame_age_s, min=0.0, exclusive_min=True),
        rolling_window=f.bool("rolling_window", d.rolling_window),
        recenter_distance_m=f.float("recenter_distance_m", d.recenter_distance_m, min=0.0, exclusive_min=True),
    )
    if f.has("bounds_ned_m"):
        b = f.sub("bounds_ned_m")
        kw["bounds_min_ned_m"], kw["bounds_max_ned_m"] = b.vec("min", 3), b.vec("max", 3)
        b.done()
    else:
        f.raw("bounds_ned_m", None)
    f.done()
    cfg = MapperConfig(**kw)
    try:
        cfg.validate()
    except ConfigError as exc:
        raise ConfigError(str(exc).split(": ", 2)[-1], source=source, field=f"mapper.{exc.field}") from None
    return cfg


def load_mapper_config(path: str | Path) -> MapperConfig:
    """Load a mapper config file (top-level key ``mapper``)."""
    data = load_yaml(path)
    top = Fields(data if data is not None else {}, str(path))
    inner = top.raw("mapper", {})
    top.done()
    return parse_mapper_config(inner, str(path))
