"""Contact between the vehicle and the world geometry: spring-damper normal force, Coulomb friction,
and collision detection.

What it is for: the seed's contact operative mode (docking, pushing against a wall for inspection and
manipulation) and honest collisions in free flight.  The ground is not handled here: JSBSim's gear
contacts carry the vehicle on the ground (sim_autopilot/dynamics.py).

Consumes: ``asv_common.world.World`` (``signed_distance_m``, ``normal_at``; objects only, no ground), the
vehicle's position and velocity (local NED).  Produces: ``ContactResult`` with the force on the vehicle
(N, NED), the normal force magnitude, whether it touches, and whether this step began a collision.

Model: the body is a sphere of radius ``body_radius_m`` (arm tips + propeller guard) around the CG.
Penetration depth delta = radius - distance; normal force F_n = max(0, k delta - c v_n) along the outward
normal (v_n the velocity along it, negative when approaching); friction opposes the tangential velocity
with magnitude mu F_n, smoothed below ``stiction_speed_m_s`` (regularized Coulomb).  A new contact whose
approach speed exceeds ``collision_speed_m_s`` counts as a collision; bounces within ``collision_rearm_s`` of
the last contact belong to the same collision.  Every new contact of the body, at any speed, is a *touch*
(``new_touch``): the body is never meant to touch anything (issue 13: any touch in free flight counts).
Intended contact — docking, pushing on a wall — is the probe tip's (``sim_autopilot/probe.py``), which
reaches 2 cm beyond this sphere and is a separate model, so a docking push touches with the tip only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class ContactConfig:
    body_radius_m: float = 0.3
    stiffness_n_m: float = 2000.0
    damping_n_s_m: float = 90.0
    friction_coeff: float = 0.5
    stiction_speed_m_s: float = 0.02
    collision_speed_m_s: float = 0.35
    release_margin_m: float = 0.01   # contact ends only this far out (no chatter at the boundary)
    collision_rearm_s: float = 1.0   # a bounce within this time after contact is the same collision

    def __post_init__(self):
        for name in ("body_radius_m", "stiffness_n_m", "damping_n_s_m", "friction_coeff",
                     "stiction_speed_m_s", "collision_speed_m_s", "release_margin_m",
                     "collision_rearm_s"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"contact config: {name} must be a finite number >= 0, got {v!r}")
        if self.body_radius_m <= 0:
            raise ValueError("contact config: body_radius_m must be > 0")


@dataclass(frozen=True, slots=True)
class ContactResult:
    force_ned_n: tuple[float, float, float]
    normal_force_n: float
    in_contact: bool
    new_collision: bool
    approach_speed_m_s: float      # normal speed toward the surface when contact began (else 0)
    object_name: str = ""
    distance_m: float = math.inf   # CG to the nearest object surface
    new_touch: bool = False        # this step began a body contact (any speed; rearmed like collisions)


class NearObjects:
    """The world's objects that may be within ``reach_m`` of a point at a vehicle time: a cheap pre-filter on
    each object's axis-aligned box inflated by the reach.  Static objects' boxes are computed once; scripted
    ones (``WorldObject.scripted``: pop-ups, moving, falling) are placed where they are at that time, and left
    out while they have not appeared."""

    def __init__(self, world, reach_m: float):
        objs = list(world.objects) if world is not None else []
        self.reach_m = reach_m
        self._static = [(o, o.aabb_ned_m()[0] - reach_m, o.aabb_ned_m()[1] + reach_m) for o in objs
                        if not o.scripted]
        self._scripted = [o for o in objs if o.scripted]

    def __bool__(self) -> bool:
        return bool(self._static or self._scripted)

    def near(self, p, time_s: float) -> list:
        out = [o for o, lo, hi in self._static
               if lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] and lo[2] <= p[2] <= hi[2]]
        r = self.reach_m
        for o in self._scripted:
            x = o.at(time_s)
            if x is None:
                continue
            lo, hi = x.aabb_ned_m()
            if all(lo[i] - r <= p[i] <= hi[i] + r for i in range(3)):
                out.append(x)
        return out


class ContactModel:
    """Stateful only in 'are we touching' (for the collision edge)."""

    def __init__(self, world, config: ContactConfig | None = None):
        self.world = world
        self.cfg = config or ContactConfig()
        self.in_contact = False
        self._since_contact_s = math.inf
        # cheap pre-filter: each object's AABB inflated by the body radius and a margin
        self._near = NearObjects(world, self.cfg.body_radius_m + 0.5)

    def reset(self) -> None:
        self.in_contact = False
        self._since_contact_s = math.inf

    def update(self, pos_ned_m, vel_ned_m_s, dt_s: float = 0.0, time_s: float = 0.0) -> ContactResult:
        """One physics step at vehicle time ``time_s`` (where scripted objects are then); the normal speed is
        the vehicle's relative to the object it touches (a moving object pushes)."""
        c = self.cfg
        if self.in_contact:
            self._since_contact_s = 0.0
        else:
            self._since_contact_s += dt_s
        near = self._near.near(pos_ned_m, time_s)
        if not near:
            self.in_contact = False
            return ContactResult((0.0, 0.0, 0.0), 0.0, False, False, 0.0)
        p = np.asarray(pos_ned_m, dtype=float).reshape(1, 3)
        best, dist = None, math.inf
        for o in near:
            d = float(o.signed_distance_m(p)[0])
            if d < dist:
                best, dist = o, d
        depth = c.body_radius_m - dist
        touching = depth > 0 or (self.in_contact and depth > -c.release_margin_m)
        if not touching or best is None:
            self.in_contact = False
            return ContactResult((0.0, 0.0, 0.0), 0.0, False, False, 0.0, "", dist)
        n = _normal(best, p[0])
        v = np.asarray(vel_ned_m_s, dtype=float) - np.asarray(best.velocity_at(time_s))
        v_n = float(v @ n)
        f_n = max(0.0, c.stiffness_n_m * max(depth, 0.0) - c.damping_n_s_m * v_n)
        v_t = v - v_n * n
        s_t = float(np.linalg.norm(v_t))
        if s_t > 1e-9 and f_n > 0:
            f_t = -c.friction_coeff * f_n * v_t / max(s_t, c.stiction_speed_m_s)
        else:
            f_t = np.zeros(3)
        force = f_n * n + f_t
        new_collision = new_touch = False
        approach = 0.0
        if not self.in_contact:
            approach = max(0.0, -v_n)
            new_touch = self._since_contact_s >= c.collision_rearm_s
            new_collision = new_touch and approach > c.collision_speed_m_s
        self.in_contact = True
        return ContactResult((float(force[0]), float(force[1]), float(force[2])), f_n, True,
                             new_collision, approach, best.name, dist, new_touch)


def _normal(obj, point, eps_m: float = 1e-4) -> np.ndarray:
    """Outward normal of one object at a point (finite differences of its SDF)."""
    offs = np.eye(3) * eps_m
    pts = np.concatenate([point + offs, point - offs])
    d = obj.signed_distance_m(pts)
    g = (d[:3] - d[3:]) / (2 * eps_m)
    nrm = float(np.linalg.norm(g))
    return g / nrm if nrm > 0 else np.array([0.0, 0.0, -1.0])


__all__ = ["ContactConfig", "ContactModel", "ContactResult", "NearObjects"]
