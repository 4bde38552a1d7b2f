"""Random worlds in the world-file schema, for flying the whole stack over geometry nobody chose by hand.

What it is for: ``asv bench safety`` (issue 13) flies TakeOff -> MoveTo a far goal -> Land over many of these;
the project is meant to be flown over worlds nobody here has seen, so the generator ships with it.
Consumes: a seed and ``WorldGenConfig`` (sizes, counts, shares).  Produces: the world as YAML text (the same
schema as ``configs/worlds/*.yaml``, validated by ``asv_common.world.load_world_text``) and the mission's
start and goal (local NED metres).

A world is a corridor from the start (0, 0) to a goal ``goal_distance_m`` north (east offset random within
``goal_east_spread_m``), with obstacles between ``keep_out_m`` from either end: pillars (vertical
cylinders), slabs (thin boxes, upright or overhead), boxes (crates, yawed) and walls with a window (four boxes
round an opening, not spanning the corridor: a way round and a way through).  ``unknown_share`` of the
obstacles are ``known: false`` (only the stereo camera reveals them) and ``popups`` further unknown pillars or
boxes appear at scripted times (``appears_at_s``, the script clock of asv_common/world.py: seconds since the
take-off), one of them possibly on the straight line.  Nothing is placed within ``keep_out_m`` of the start or
the goal, so both are free.  Deterministic for a seed (``random.Random(seed)``).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from asv_common.world import World, load_world_text

ORIGIN = "{lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}"


@dataclass(frozen=True, slots=True)
class WorldGenConfig:
    goal_distance_m: float = 35.0       # start (0, 0) to the goal, mostly north
    goal_east_spread_m: float = 4.0     # the goal's east offset is uniform within +- this
    flight_alt_m: float = 2.0           # the mission's altitude (the goal's height)
    half_width_m: float = 12.0          # the corridor (the world's bounds) east and west of the line
    keep_out_m: float = 3.5             # nothing within this of the start or the goal (horizontally)
    obstacles: tuple[int, int] = (6, 10)  # how many (pillars, slabs, boxes, walls), inclusive range
    unknown_share: float = 1.0 / 3.0    # of the obstacles, known: false
    popups: tuple[int, int] = (1, 2)    # scripted pop-ups (unknown), inclusive range
    popup_time_s: tuple[float, float] = (8.0, 30.0)   # appears_at_s range (script clock: s since take-off)

    def __post_init__(self) -> None:
        if not (self.goal_distance_m > 2 * self.keep_out_m > 0):
            raise ValueError("worldgen: goal_distance_m must exceed twice keep_out_m (> 0)")
        if not (0.0 <= self.unknown_share <= 1.0):
            raise ValueError("worldgen: unknown_share must be within 0..1")
        for name in ("obstacles", "popups"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi):
                raise ValueError(f"worldgen: {name} must be (lo, hi) with 0 <= lo <= hi")


@dataclass(frozen=True, slots=True)
class GeneratedWorld:
    seed: int
    yaml_text: str
    start_ned_m: tuple[float, float, float]
    goal_ned_m: tuple[float, float, float]
    kinds: tuple[str, ...]              # what was placed, one word per obstacle (pillar, slab, box, wall, popup)

    def world(self, source: str = "<generated>") -> World:
        return load_world_text(self.yaml_text, source)


def _v(xs) -> str:
    return "[" + ", ".join(f"{x:.4f}" for x in xs) + "]"


def generate_world(seed: int, cfg: WorldGenConfig = WorldGenConfig()) -> GeneratedWorld:
    """One random world (see the module docstring); its YAML loads with ``asv_common.world``."""
    rng = random.Random(seed)

    def u(lo: float, hi: float) -> float:
        """Uniform, to the centimetre (sizes exact in the file: their halves and quarters are exact at 4 decimals)."""
        return round(rng.uniform(lo, hi), 2)
    goal_e = rng.uniform(-cfg.goal_east_spread_m, cfg.goal_east_spread_m)
    start = (0.0, 0.0, -cfg.flight_alt_m)
    goal = (cfg.goal_distance_m, goal_e, -cfg.flight_alt_m)
    lines: list[str] = []
    kinds: list[str] = []
    n_obst = rng.randint(*cfg.obstacles)
    n_unknown = round(n_obst * cfg.unknown_share)
    unknown_idx = set(rng.sample(range(n_obst), n_unknown)) if n_obst else set()

    def free_of_ends(n: float, e: float, reach: float) -> bool:
        return (math.hypot(n - start[0], e - start[1]) > cfg.keep_out_m + reach
                and math.hypot(n - goal[0], e - goal[1]) > cfg.keep_out_m + reach)

    def along_line(lo: float = 0.15, hi: float = 0.85, spread: float = 5.0) -> tuple[float, float]:
        """A point near the straight start-goal line (where it matters), spread sideways."""
        a = rng.uniform(lo, hi)
        lim = cfg.half_width_m - 2.0
        return round(a * goal[0], 2), round(min(lim, max(-lim, a * goal[1] + rng.gauss(0.0, spread))), 2)

    k = 0
    tries = 0
    while k < n_obst and tries < 200:
        tries += 1
        kind = rng.choices(("pillar", "slab", "box", "wall"), weights=(4, 2, 3, 1))[0]
        n, e = along_line()
        flags = ", known: false" if k in unknown_idx else ""
        name = f"{kind}_{k}"
        if kind == "pillar":
            r, h = u(0.15, 0.6), u(3.0, 8.0)
            if not free_of_ends(n, e, r):
                continue
            lines.append(f"  - {{name: {name}, type: cylinder, center_ned_m: {_v((n, e, -h / 2))}, "
                         f"radius_m: {r:.2f}, height_m: {h:.2f}{flags}}}")
        elif kind == "slab":
            if rng.random() < 0.5:           # upright: a partition
                size = (u(0.15, 0.4), u(2.0, 6.0), u(2.5, 5.0))
                z = -size[2] / 2
            else:                             # overhead: a platform to fly under (or over)
                size = (u(2.0, 5.0), u(2.0, 5.0), u(0.2, 0.4))
                z = -u(3.2, 4.5)
            yaw = u(-math.pi, math.pi)
            if not free_of_ends(n, e, math.hypot(size[0], size[1]) / 2):
                continue
            lines.append(f"  - {{name: {name}, type: box, center_ned_m: {_v((n, e, z))}, size_m: {_v(size)}, "
                         f"yaw_rad: {yaw:.3f}{flags}}}")
        elif kind == "box":
            size = (u(0.6, 2.5), u(0.6, 2.5), u(0.6, 3.0))
            yaw = u(-math.pi, math.pi)
            if not free_of_ends(n, e, math.hypot(size[0], size[1]) / 2):
                continue
            lines.append(f"  - {{name: {name}, type: box, center_ned_m: {_v((n, e, -size[2] / 2))}, "
                         f"size_m: {_v(size)}, yaw_rad: {yaw:.3f}{flags}}}")
        else:                                 # a wall across the line with a window, shorter than the corridor
            n, _ = along_line(0.3, 0.7, 0.0)
            width, height, thick = u(6.0, 14.0), u(4.0, 6.0), 0.3
            e_c = goal[1] * n / goal[0] + u(-3.0, 3.0)
            win_w, win_h = u(1.6, 2.6), u(1.6, 2.2)
            win_e = e_c + u(-(width - win_w) / 2 + 0.5, (width - win_w) / 2 - 0.5)
            win_z = -cfg.flight_alt_m + u(-0.4, 0.4)       # the window's centre height (NED)
            if not free_of_ends(n, e_c, width / 2):
                continue
            west, east = e_c - width / 2, e_c + width / 2
            wl, wr = win_e - win_w / 2, win_e + win_w / 2
            bottom, top = win_z + win_h / 2, win_z - win_h / 2      # NED: the sill's z > the lintel's z
            parts = [("w", (n, (west + wl) / 2, -height / 2), (thick, wl - west, height)),
                     ("e", (n, (wr + east) / 2, -height / 2), (thick, east - wr, height)),
                     ("sill", (n, win_e, bottom / 2), (thick, win_w, -bottom)),
                     ("lintel", (n, win_e, (top - height) / 2), (thick, win_w, height + top))]
            for suffix, c, size in parts:
                lines.append(f"  - {{name: {name}_{suffix}, type: box, center_ned_m: {_v(c)}, "
                             f"size_m: {_v(size)}{flags}}}")
        kinds.append(kind)
        k += 1
    for j in range(rng.randint(*cfg.popups)):
        t = u(*cfg.popup_time_s)
        n, e = along_line(0.3, 0.8, 1.5 if j == 0 else 4.0)
        if not free_of_ends(n, e, 0.6):
            continue
        if rng.random() < 0.6:
            r, h = u(0.2, 0.5), u(3.5, 8.0)
            lines.append(f"  - {{name: popup_{j}, type: cylinder, center_ned_m: {_v((n, e, -h / 2))}, "
                         f"radius_m: {r:.2f}, height_m: {h:.2f}, appears_at_s: {t:.1f}}}")
        else:
            size = (u(0.6, 1.5), u(0.6, 1.5), u(2.5, 4.0))
            lines.append(f"  - {{name: popup_{j}, type: box, center_ned_m: {_v((n, e, -size[2] / 2))}, "
                         f"size_m: {_v(size)}, appears_at_s: {t:.1f}}}")
        kinds.append("popup")
    lo = (-cfg.keep_out_m - 3.0, -cfg.half_width_m, -10.0)
    hi = (cfg.goal_distance_m + cfg.keep_out_m + 3.0, cfg.half_width_m, 0.0)
    text = "\n".join([f"# asv_common.worldgen seed {seed}: start {_v(start)}, goal {_v(goal)}",
                      f"name: random_{seed}", f"origin: {ORIGIN}",
                      f"bounds_ned_m: {{min: {_v(lo)}, max: {_v(hi)}}}", "objects:"] + lines) + "\n"
    load_world_text(text, f"<worldgen seed {seed}>")        # it must be a valid world file
    return GeneratedWorld(seed, text, start, goal, tuple(kinds))


def mission_yaml(gw: GeneratedWorld, world_path: str, *, min_clearance_m: float = 0.6,
                 timeout_s: float = 600.0) -> str:
    """TakeOff -> MoveTo the goal -> Land over a generated world (the mission schema of
    companion/executive/missions.py)."""
    g = gw.goal_ned_m
    return (f"name: safety_{gw.seed}\nworld: {world_path}\n"
            f"constraints: {{min_clearance_m: {min_clearance_m:g}, timeout_s: {timeout_s:g}}}\n"
            "on_failure: land\ntasks:\n"
            f"  - {{task: TakeOff, alt_m: {-gw.start_ned_m[2]:g}}}\n"
            f"  - {{task: MoveTo, label: far goal, pos: [{g[0]:.2f}, {g[1]:.2f}, {g[2]:.2f}, 0.0]}}\n"
            "  - {task: Land}\n")


__all__ = ["GeneratedWorld", "WorldGenConfig", "generate_world", "mission_yaml"]
