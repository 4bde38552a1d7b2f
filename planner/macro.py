"""Macro-action expansion: the seed's MoveTo, MoveCircular, Scan and Inspect tasks → waypoints.

For: the executive's task decomposition ("The Path Planner expands each macro-action into
micro-actions", AIRobots seed).  Each expansion checks every waypoint against the map with the same
constraints the planner uses (bounds, ``min_clearance_m`` from the body, unknown space when forbidden); a waypoint that
fails is shifted (away from the surface, or to another radius) or dropped, and the result says which
and why.  Straight legs between consecutive waypoints are checked too (``leg_clear``): the caller flies a
clear leg directly and asks ``RefineRRT`` for the others.
Consumes: a ``ClearanceMap`` and a ``PlannerConfig``; geometry in local NED metres, yaw in radians.
Produces: ``Expansion`` (waypoints as ``Pose4D``, the dropped/shifted report, ranked alternatives).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.config import PlannerConfig
from planner.cost import densify
from planner.types import ClearanceMap, Pose4D

SIDES = ("+x", "-x", "+y", "-y")


@dataclass(frozen=True, slots=True)
class Surface:
    """A vertical rectangle to scan: its centre, outward horizontal unit normal, width and height (m)."""

    center_ned_m: tuple[float, float, float]
    normal_ned: tuple[float, float, float]
    width_m: float
    height_m: float


@dataclass(frozen=True, slots=True)
class Expansion:
    """Waypoints of one macro action and what had to change to make them feasible."""

    ok: bool                                   # at least one feasible waypoint and nothing required missing
    waypoints: tuple[Pose4D, ...]
    leg_clear: tuple[bool, ...] = ()           # straight leg waypoints[i] → [i+1] keeps the clearance
    dropped: tuple[tuple[int, str], ...] = ()  # (index in the nominal pattern, reason)
    shifted: tuple[tuple[int, float], ...] = ()  # (index, metres moved away from the surface / centre)
    alternatives: tuple[Pose4D, ...] = ()      # further feasible choices, best first (Inspect)
    radius_m: float = math.nan                 # MoveCircular: the radius chosen
    message: str = ""


def _yaw_towards(frm, to) -> float:
    return math.atan2(to[1] - frm[1], to[0] - frm[0])


class MacroExpander:
    """Expands macro actions on one map with the planner's constraints."""

    def __init__(self, cmap: ClearanceMap, config: PlannerConfig | None = None):
        self.map = cmap
        self.config = config if config is not None else PlannerConfig()

    # ---- checks --------------------------------------------------------------------------------------
    def why_infeasible(self, pts: np.ndarray) -> list[str]:
        """'' for each feasible point, else the reason."""
        p = np.asarray(pts, dtype=float).reshape(-1, 3)
        lo = np.asarray(self.map.bounds_min_ned_m, dtype=float)
        hi = np.asarray(self.map.bounds_max_ned_m, dtype=float)
        out = [""] * len(p)
        finite = np.all(np.isfinite(p), axis=1)
        inb = finite & np.all((p >= lo) & (p <= hi), axis=1)
        safe = np.where(finite[:, None], p, 0.0)
        clr = np.asarray(self.map.clearance_m(safe), dtype=float)
        unk = (np.asarray(self.map.unknown_mask(safe), dtype=bool) if self.config.unknown == "forbid"
               else np.zeros(len(p), dtype=bool))
        for i in range(len(p)):
            if not finite[i]:
                out[i] = "not finite"
            elif not inb[i]:
                out[i] = "outside the map bounds"
            elif clr[i] < self.config.centre_clearance_m:
                out[i] = (f"clearance {clr[i] - self.config.body_radius_m:.2f} m from the body "
                          f"< {self.config.min_clearance_m} m")
            elif unk[i]:
                out[i] = "in unknown space"
        return out

    def leg_clear(self, a, b) -> bool:
        d, _ = densify(np.array([a, b], dtype=float), min(0.05, self.config.check_step_m))
        return not any(self.why_infeasible(d))

    def _finish(self, wps: list[Pose4D], dropped, shifted, **kw) -> Expansion:
        legs = tuple(self.leg_clear(a.pos_ned_m, b.pos_ned_m) for a, b in zip(wps[:-1], wps[1:]))
        ok = bool(wps) and kw.pop("ok", True)
        msg = kw.pop("message", "")
        if not msg:
            msg = f"{len(wps)} waypoints" + (f", {len(dropped)} dropped" if dropped else "") + (
                f", {len(shifted)} shifted" if shifted else "")
        return Expansion(ok=ok, waypoints=tuple(wps), leg_clear=legs, dropped=tuple(dropped),
                         shifted=tuple(shifted), message=msg, **kw)

    # ---- MoveTo ------------------------------------------------------------------------------------------
    def move_to(self, goal: Pose4D) -> Expansion:
        why = self.why_infeasible(np.array([goal.pos_ned_m]))[0]
        if why:
            return Expansion(ok=False, waypoints=(), dropped=((0, why),), message=f"MoveTo goal infeasible: {why}")
        return self._finish([goal], [], [])

    # ---- MoveCircular ----------------------------------------------------------------------------------
    def move_circular(self, center_ned_m, radius_min_m: float, radius_max_m: float, *, down_m: float | None = None,
                      spacing_m: float = 1.0, start_angle_rad: float = 0.0, clockwise: bool = True,
                      radius_step_m: float = 0.25) -> Expansion:
        """A full circle facing the centre, at the smallest radius in [min, max] whose waypoints are all
        feasible (else the radius with most feasible waypoints, the rest dropped)."""
        c = np.asarray(center_ned_m, dtype=float).reshape(3)
        vals = [radius_min_m, radius_max_m, spacing_m, radius_step_m, start_angle_rad]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals) or not np.all(np.isfinite(c)):
            return Expansion(ok=False, waypoints=(), message="MoveCircular: non-finite argument")
        if radius_min_m <= 0 or radius_max_m < radius_min_m or spacing_m <= 0 or radius_step_m <= 0:
            return Expansion(ok=False, waypoints=(), message="MoveCircular: need 0 < radius_min <= radius_max, "
                                                              "spacing > 0, radius_step > 0")
        z = float(c[2] if down_m is None else down_m)
        radii = list(np.arange(radius_min_m, radius_max_m + 1e-9, radius_step_m))
        if not radii or abs(radii[-1] - radius_max_m) > 1e-9:
            radii.append(radius_max_m)
        best = None
        sgn = 1.0 if clockwise else -1.0  # NED, seen from above: clockwise = increasing angle
        for r in radii:
            n = max(4, int(math.ceil(2 * math.pi * r / spacing_m)))
            ang = start_angle_rad + sgn * 2 * math.pi * np.arange(n) / n
            pts = np.stack([c[0] + r * np.cos(ang), c[1] + r * np.sin(ang), np.full(n, z)], axis=1)
            why = self.why_infeasible(pts)
            nbad = sum(1 for w in why if w)
            if best is None or nbad < best[0]:
                best = (nbad, r, pts, why)
            if nbad == 0:
                break
        nbad, r, pts, why = best
        wps, dropped = [], []
        for i, (p, w) in enumerate(zip(pts, why)):
            if w:
                dropped.append((i, w))
            else:
                wps.append(Pose4D(float(p[0]), float(p[1]), float(p[2]), _yaw_towards(p, c)))
        if wps:
            wps.append(wps[0])  # close the circle
        return self._finish(wps, dropped, [], radius_m=float(r), ok=bool(wps))

    # ---- Scan --------------------------------------------------------------------------------------------
    @staticmethod
    def surface_of_box(center_ned_m, size_m, yaw_rad: float, side: str) -> Surface:
        """The vertical face of a box on ``side`` (+x, -x, +y, -y of the box's own axes) as a Surface."""
        if side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {side!r}")
        c = np.asarray(center_ned_m, dtype=float)
        sx, sy, sz = (float(v) for v in size_m)
        cy, syw = math.cos(yaw_rad), math.sin(yaw_rad)
        ax = {"+x": (cy, syw), "-x": (-cy, -syw), "+y": (-syw, cy), "-y": (syw, -cy)}[side]
        half = sx / 2 if side in ("+x", "-x") else sy / 2
        width = sy if side in ("+x", "-x") else sx
        n = np.array([ax[0], ax[1], 0.0])
        fc = c + n * half
        return Surface(tuple(map(float, fc)), tuple(map(float, n)), float(width), float(sz))

    def scan(self, surface: Surface, *, standoff_m: float, lane_spacing_m: float = 1.0,
             point_spacing_m: float = 0.0, margin_m: float = 0.0, max_shift_m: float = 1.0,
             shift_step_m: float = 0.1, min_altitude_m: float = 1.0) -> Expansion:
        """Lawnmower over the face at ``standoff_m``: horizontal rows ``lane_spacing_m`` apart, alternating
        direction, facing the surface.  Infeasible points are pushed outward (up to ``max_shift_m``) or
        dropped."""
        n = np.asarray(surface.normal_ned, dtype=float)
        fc = np.asarray(surface.center_ned_m, dtype=float)
        vals = [standoff_m, lane_spacing_m, point_spacing_m, margin_m, max_shift_m, shift_step_m, min_altitude_m,
                surface.width_m, surface.height_m]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals) or not (
                np.all(np.isfinite(n)) and np.all(np.isfinite(fc))):
            return Expansion(ok=False, waypoints=(), message="Scan: non-finite argument")
        n[2] = 0.0
        if np.linalg.norm(n) < 1e-9 or standoff_m <= 0 or lane_spacing_m <= 0 or shift_step_m <= 0:
            return Expansion(ok=False, waypoints=(), message="Scan: need a horizontal normal, standoff > 0, "
                                                              "lane spacing > 0")
        n /= np.linalg.norm(n)
        u = np.array([-n[1], n[0], 0.0])  # along the face, horizontal
        half_w = max(0.0, surface.width_m / 2 - margin_m)
        half_h = max(0.0, surface.height_m / 2 - margin_m)
        top = fc[2] - half_h
        bottom = min(fc[2] + half_h, -min_altitude_m)
        if bottom < top:
            return Expansion(ok=False, waypoints=(), message="Scan: the surface lies below the minimum altitude")
        nrows = max(1, int(math.floor((bottom - top) / lane_spacing_m + 1e-9)) + 1)
        if nrows > 1:
            rows = top + (np.arange(nrows) + 0.5) * ((bottom - top) / nrows)
        else:
            rows = np.array([(top + bottom) / 2])
        if point_spacing_m > 0:
            k = max(1, int(math.ceil(2 * half_w / point_spacing_m)))
            along = np.linspace(-half_w, half_w, k + 1)
        else:
            along = np.array([-half_w, half_w])
        yaw = math.atan2(-n[1], -n[0])
        nominal = []
        for ri, z in enumerate(rows):
            seq = along if ri % 2 == 0 else along[::-1]
            for s in seq:
                p = fc + n * standoff_m + u * s
                nominal.append(np.array([p[0], p[1], z]))
        wps, dropped, shifted = [], [], []
        for i, p in enumerate(nominal):
            moved = 0.0
            why = self.why_infeasible(p[None])[0]
            while why and moved < max_shift_m - 1e-9:
                moved = min(max_shift_m, moved + shift_step_m)
                why = self.why_infeasible((p + n * moved)[None])[0]
            if why:
                dropped.append((i, why))
                continue
            q = p + n * moved
            if moved > 0:
                shifted.append((i, moved))
            wps.append(Pose4D(float(q[0]), float(q[1]), float(q[2]), yaw))
        return self._finish(wps, dropped, shifted, ok=bool(wps))

    # ---- Inspect -----------------------------------------------------------------------------------------
    def inspect(self, target_ned_m, *, distance_m: float, normal_ned=None, from_ned_m=None,
                offsets_deg=(0, 30, -30, 60, -60, 90, -90), elevations_deg=(0, 20, -20)) -> Expansion:
        """Viewpoints at ``distance_m`` from the target facing it, ranked: along the normal first (else
        from the side of ``from_ned_m``, e.g. the vehicle, else from the north), then turned in azimuth and
        elevation; the first feasible is the waypoint, the other feasible ones are the alternatives."""
        t = np.asarray(target_ned_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(t)) or not (isinstance(distance_m, (int, float)) and math.isfinite(distance_m)
                                               and distance_m > 0):
            return Expansion(ok=False, waypoints=(), message="Inspect: need a finite target and distance > 0")
        if normal_ned is None and from_ned_m is not None and np.all(np.isfinite(np.asarray(from_ned_m, float))):
            fr = np.asarray(from_ned_m, dtype=float).reshape(3)
            base = math.atan2(fr[1] - t[1], fr[0] - t[0])
        elif normal_ned is None:
            base = 0.0
        else:
            nn = np.asarray(normal_ned, dtype=float)
            base = math.atan2(nn[1], nn[0])
        cands, labels = [], []
        for el in elevations_deg:
            for off in offsets_deg:
                az = base + math.radians(off)
                e = math.radians(el)
                d = np.array([math.cos(az) * math.cos(e), math.sin(az) * math.cos(e), -math.sin(e)])
                cands.append(t + d * distance_m)
                labels.append((off, el))
        why = self.why_infeasible(np.array(cands))
        feas, dropped = [], []
        for i, (p, w) in enumerate(zip(cands, why)):
            if w:
                dropped.append((i, f"azimuth {labels[i][0]:+d} deg, elevation {labels[i][1]:+d} deg: {w}"))
            else:
                feas.append(Pose4D(float(p[0]), float(p[1]), float(p[2]), _yaw_towards(p, t)))
        if not feas:
            return Expansion(ok=False, waypoints=(), dropped=tuple(dropped),
                             message="Inspect: no feasible viewpoint at that distance")
        return self._finish([feas[0]], dropped, [], alternatives=tuple(feas[1:]))
