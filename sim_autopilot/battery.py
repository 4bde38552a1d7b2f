"""Battery of the simulated vehicle: a LiPo pack whose voltage sags with current and whose charge
drains with the electrical power the rotors draw.

What it is for: BATTERY_STATUS / SYS_STATUS telemetry and low-battery behaviour of ``asv sim``.
Consumes: rotor thrusts (N) each physics step, the step dt.  Produces: terminal voltage (V), current
(A), remaining fraction (0..1) and consumed charge (mAh).

Model (documented, simple on purpose):
  * electrical power per rotor from momentum theory, P = T^1.5 / sqrt(2 rho A) / (FM * eta_motor),
    plus a constant avionics load;
  * open-circuit voltage: piecewise-linear LiPo curve per cell over state of charge;
  * terminal voltage = OCV - I * R_internal  (I = P / V, solved by fixed-point iteration).
Motors see the model's nominal voltage: thrust does not fade as the pack drains (PX4's battery
thrust scaling would compensate most of it anyway).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# per-cell open-circuit voltage against state of charge (LiPo, typical)
_OCV_CURVE = ((0.0, 3.30), (0.05, 3.50), (0.10, 3.60), (0.20, 3.70), (0.50, 3.80), (0.80, 3.95),
              (0.95, 4.10), (1.0, 4.20))


@dataclass(frozen=True, slots=True)
class BatteryConfig:
    cells: int = 4
    capacity_mah: float = 5000.0
    internal_resistance_ohm: float = 0.03        # whole pack
    avionics_current_a: float = 0.6
    rotor_disk_area_m2: float = 0.0448           # 9.4 in propeller
    figure_of_merit: float = 0.55
    motor_efficiency: float = 0.8
    air_density_kg_m3: float = 1.225
    initial_remaining: float = 1.0


def _ocv_per_cell(soc: float) -> float:
    soc = min(1.0, max(0.0, soc))
    for (s0, v0), (s1, v1) in zip(_OCV_CURVE, _OCV_CURVE[1:]):
        if soc <= s1:
            return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
    return _OCV_CURVE[-1][1]


class Battery:
    """Stepped with explicit dt; ``voltage_v``, ``current_a``, ``remaining`` after each step."""

    def __init__(self, config: BatteryConfig | None = None):
        self.cfg = config or BatteryConfig()
        if not (0.0 <= self.cfg.initial_remaining <= 1.0):
            raise ValueError("initial_remaining must be within 0..1")
        self.remaining = self.cfg.initial_remaining
        self.consumed_mah = 0.0
        self.current_a = 0.0
        self.voltage_v = self.open_circuit_v()

    def open_circuit_v(self) -> float:
        return self.cfg.cells * _ocv_per_cell(self.remaining)

    def power_w(self, rotor_thrust_n) -> float:
        c = self.cfg
        k = 1.0 / (math.sqrt(2.0 * c.air_density_kg_m3 * c.rotor_disk_area_m2) * c.figure_of_merit
                   * c.motor_efficiency)
        return sum(max(0.0, t) ** 1.5 for t in rotor_thrust_n) * k

    def step(self, dt_s: float, rotor_thrust_n) -> None:
        c = self.cfg
        ocv = self.open_circuit_v()
        p = self.power_w(rotor_thrust_n)
        v = self.voltage_v if self.voltage_v > 0.5 * ocv else ocv
        i = c.avionics_current_a
        for _ in range(3):
            i = c.avionics_current_a + p / max(v, 1e-3)
            v = max(0.0, ocv - i * c.internal_resistance_ohm)
        self.current_a = i
        self.voltage_v = v
        used = i * dt_s / 3.6      # mAh
        self.consumed_mah += used
        self.remaining = max(0.0, self.remaining - used / c.capacity_mah)


__all__ = ["Battery", "BatteryConfig"]
