"""Battery with internal resistance (paper eqs. 6-7): OCV(SOC), terminal current for a power demand.

Signs: terminal power P and current I are positive when the battery discharges (drives the car),
negative when it is charged by recuperation. P = V_oc·I − I²·R_i (eq. 6); the ideal power
P_id = V_oc·I drains the state of charge (eq. 7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from biro_core.profile import Profile


@dataclass
class BatteryResult:
    """Per-sample battery quantities for a terminal power demand."""

    current_a: Any  # positive discharging
    voltage_v: Any  # terminal voltage
    ocv_v: Any  # open-circuit voltage
    ideal_power_w: Any  # V_oc·I, what leaves the cells' chemistry
    loss_w: Any  # I²·R_i
    over_demand: Any  # the pack cannot deliver (or absorb) this power within its limits


class Battery:
    """A pack of cells in series with one series resistance; the limits come from the profile."""

    def __init__(self, profile: Profile, r_i_ohm: float = 0.0) -> None:
        b = profile.battery
        self.cells = int(b["cells_in_series"])
        self.energy_j = profile.energy_j
        self.r_i_ohm = float(r_i_ohm)
        self.v_min = b["min_voltage_v"]
        self.v_max = b["max_voltage_v"]
        self.i_max_discharge = b["max_discharge_current_a"]
        self.i_max_charge = b["max_charge_current_a"]
        self._soc = profile.ocv_soc
        self._cell_v = profile.ocv_cell_v

    def ocv(self, soc: Any) -> Any:
        """Open-circuit pack voltage for SOC (fraction), linear between the profile's points."""
        return self.cells * np.interp(soc, self._soc, self._cell_v)

    def ocv_casadi(self, soc: Any) -> Any:
        """The same piecewise-linear OCV as a CasADi expression (for the MPC)."""
        import casadi as ca

        f = ca.interpolant("ocv", "linear", [list(self._soc)], list(self.cells * self._cell_v))
        return f(soc)

    def current_casadi(self, power_w: Any, soc: Any, disc_floor_v2: float = 1.0, r_i_ohm: Any = None) -> Any:
        """Eq. 6's stable root as a CasADi expression (the MPC), the same as `solve`: I = (V_oc − sqrt(V_oc² −
        4·R·P)) / (2R). The discriminant is floored at `disc_floor_v2` (V²), not 0, so that a plan's gradient
        stays finite at the pack's maximum-power point instead of leaving the solver's domain. `r_i_ohm`: a
        resistance for the state (`Model.internal_resistance` on CASADI, e.g. a cold pack's), else the constant."""
        import casadi as ca

        v_oc = self.ocv_casadi(soc)
        if r_i_ohm is not None and self.r_i_ohm > 0:
            r = r_i_ohm
            return (v_oc - ca.sqrt(ca.fmax(v_oc * v_oc - 4.0 * r * power_w, disc_floor_v2))) / (2.0 * r)
        r = self.r_i_ohm
        if r > 0:
            return (v_oc - ca.sqrt(ca.fmax(v_oc * v_oc - 4.0 * r * power_w, disc_floor_v2))) / (2.0 * r)
        return power_w / v_oc

    def solve(self, power_w: Any, soc: Any, r_i_ohm: Any = None) -> BatteryResult:
        """Current that delivers terminal power `power_w` at `soc`, solving eq. 6 for I (numpy).

        I = (V_oc − sqrt(V_oc² − 4·R·P)) / (2R), the root on the stable branch. Where V_oc² < 4RP the
        pack cannot deliver P at any current: the current is held at the maximum-power point V_oc/2R
        and the sample is flagged, never silently clipped. `r_i_ohm`: the series resistance per sample (Ω,
        `Model.internal_resistance`: a cold pack's is higher); None = the pack's constant `self.r_i_ohm`.
        """
        p = np.asarray(power_w, dtype=float)
        if r_i_ohm is not None:
            r = np.asarray(r_i_ohm, dtype=float)
            if self.r_i_ohm > 0 and np.all(np.isfinite(r) & (r > 0)):
                return self._solve(p, self.ocv(soc), np.sqrt, np.maximum, r)
        return self._solve(p, self.ocv(soc), np.sqrt, np.maximum)

    def solve_one(self, power_w: float, soc: float, r_i_ohm: float | None = None) -> BatteryResult:
        """`solve` for one sample on plain floats (the live node calls it 50 times a second)."""
        r = None if r_i_ohm is None or not (self.r_i_ohm > 0 and math.isfinite(r_i_ohm) and r_i_ohm > 0) else r_i_ohm
        return self._solve(float(power_w), float(self.ocv(soc)), math.sqrt, max, r)

    def _solve(self, p: Any, v_oc: Any, sqrt: Any, maximum: Any, r_i_ohm: Any = None) -> BatteryResult:
        r = self.r_i_ohm if r_i_ohm is None else r_i_ohm
        if r_i_ohm is not None or r > 0:
            disc = v_oc * v_oc - 4.0 * r * p
            impossible = disc < 0
            current = (v_oc - sqrt(maximum(disc, 0.0))) / (2.0 * r)
        else:
            impossible = p != p  # False, in the type of p
            current = p / v_oc
        voltage = v_oc - current * r
        over = impossible | (current > self.i_max_discharge) | (current < -self.i_max_charge) | (voltage < self.v_min)
        return BatteryResult(
            current_a=current,
            voltage_v=voltage,
            ocv_v=v_oc,
            ideal_power_w=v_oc * current,
            loss_w=current * current * r,
            over_demand=over,
        )

    def soc_trajectory(self, t_s: np.ndarray, ideal_power_w: np.ndarray, soc0: float) -> np.ndarray:
        """SOC over time by eq. 7, trapezoidal integration of P_id (fraction 0..1)."""
        from biro_core.numerics import cumulative_trapezoid

        return soc0 - cumulative_trapezoid(ideal_power_w, t_s) / self.energy_j
