"""Wind and gusts for the simulated vehicle, and the body drag they act through.

What it is for: disturbances the low-level controllers must reject, reproducibly (seeded RNG).
Consumes: dt, the vehicle's velocity (local NED m/s).  Produces: the wind velocity (NED m/s) and the
drag force on the body (N, NED) that ``sim_autopilot.vehicle`` applies through JSBSim's external forces.

Model: mean wind + gusts as a first-order Gauss-Markov (Ornstein-Uhlenbeck) process per axis with
standard deviation ``gust_std_m_s`` and correlation time ``gust_tau_s`` (a simple stand-in for the
Dryden spectrum); drag F = -(c_lin * v_rel + 0.5 rho Cd A |v_rel| v_rel), v_rel = v - wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class WindConfig:
    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0
    gust_tau_s: float = 2.0
    drag_area_m2: float = 0.06       # frontal area x Cd
    drag_linear_n_s_m: float = 0.15  # rotor (induced) drag, linear in airspeed
    air_density_kg_m3: float = 1.225

    def __post_init__(self):
        vals = (*self.mean_ned_m_s, self.gust_std_m_s, self.gust_tau_s, self.drag_area_m2,
                self.drag_linear_n_s_m, self.air_density_kg_m3)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError("wind config: every value must be finite")
        if self.gust_std_m_s < 0 or self.gust_tau_s <= 0 or self.drag_area_m2 < 0 or self.drag_linear_n_s_m < 0:
            raise ValueError("wind config: gust_std_m_s, drag terms must be >= 0 and gust_tau_s > 0")


class Wind:
    """Seeded wind; ``step(dt)`` advances gusts, ``drag_force_n(vel)`` gives the force on the body."""

    def __init__(self, config: WindConfig | None = None, rng: np.random.Generator | None = None):
        self.cfg = config or WindConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.gust = [0.0, 0.0, 0.0]
        self.extra_ned_m_s = (0.0, 0.0, 0.0)      # a scripted gust event (sim_autopilot/faults.py)

    @property
    def wind_ned_m_s(self) -> tuple[float, float, float]:
        m = self.cfg.mean_ned_m_s
        x = self.extra_ned_m_s
        return (m[0] + self.gust[0] + x[0], m[1] + self.gust[1] + x[1], m[2] + self.gust[2] + x[2])

    def step(self, dt_s: float) -> tuple[float, float, float]:
        c = self.cfg
        if c.gust_std_m_s > 0:
            a = math.exp(-dt_s / c.gust_tau_s)
            s = c.gust_std_m_s * math.sqrt(1.0 - a * a)
            n = self.rng.standard_normal(3)
            # vertical gusts are weaker near the ground
            self.gust = [a * self.gust[0] + s * n[0], a * self.gust[1] + s * n[1],
                         a * self.gust[2] + 0.3 * s * n[2]]
        return self.wind_ned_m_s

    def drag_force_n(self, vel_ned_m_s) -> tuple[float, float, float]:
        c = self.cfg
        w = self.wind_ned_m_s
        rx, ry, rz = vel_ned_m_s[0] - w[0], vel_ned_m_s[1] - w[1], vel_ned_m_s[2] - w[2]
        sp = math.sqrt(rx * rx + ry * ry + rz * rz)
        k = 0.5 * c.air_density_kg_m3 * c.drag_area_m2 * sp + c.drag_linear_n_s_m
        return (-k * rx, -k * ry, -k * rz)


__all__ = ["Wind", "WindConfig"]
