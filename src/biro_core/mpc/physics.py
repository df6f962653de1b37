"""The controller's physics: the profile's `Model` evaluated on CasADi symbols, compiled once.

Nothing here writes a force or a loss: `Model.mechanics` and `Model.point` run on the CASADI ops
namespace (biro_core.ops) and the battery on `Battery.ocv_casadi` + eq. 6, so a fitted profile or an
effect that `biro diagnose --add` found changes the controller as well.

Signs as everywhere: speed ≥ 0 along travel, slope positive uphill, wheel force positive propelling,
powers positive drawn from the battery.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from biro_core.atmosphere import P0_SEA_LEVEL, ZERO_C_K, air_density
from biro_core.driver import DriveLimits
from biro_core.effects import RideState
from biro_core.model import Model
from biro_core.ops import CASADI, NUMPY


@dataclass(frozen=True)
class Conditions:
    """What the controller knows of the day: crew mass, air, temperature (SI)."""

    crew_mass_kg: float
    ambient_temp_k: float = 15.0 + ZERO_C_K
    air_density: float = float(air_density(P0_SEA_LEVEL, 15.0 + ZERO_C_K))
    battery_temp_k: float | None = None  # the cells' temperature, K (None: unknown, the effects that need it rest)

    @classmethod
    def for_model(cls, model: Model, crew_mass_kg: float | None = None, ambient_temp_c: float = 15.0) -> Conditions:
        crew = model.profile.vehicle["crew_mass_kg"] if crew_mass_kg is None else float(crew_mass_kg)
        temp_k = ambient_temp_c + ZERO_C_K
        return cls(crew, temp_k, float(air_density(P0_SEA_LEVEL, temp_k)))


class MpcPhysics:
    """CasADi functions of the model, built once per (model, conditions).

    - `resist(v, slope)`: the wheel force at zero acceleration, N (what the car's mechanics oppose);
    - `dresist(v, slope)`: its derivative in v, for the linearised prediction;
    - `cell_power(v, a, slope, soc)`: the power that leaves the cells, V_oc·I, W, for the motion
      (v, a): road-load forces, motor split with regen (SOC gate and force limit), drive loss, aux,
      battery resistance (eq. 6);
    - `wheel(v, a, slope)`: the wheel force the drive train must deliver for (v, a), N.
    `eff_mass` is J·m, read off the model as ∂wheel/∂a (inertia is the only effect in a).
    """

    def __init__(self, model: Model, cond: Conditions) -> None:
        import casadi as ca

        self.model = model
        self.cond = cond
        self.limits = DriveLimits.from_profile(model.profile)
        self.standstill = model.standstill
        v, a, s, soc = (ca.SX.sym(n) for n in ("v", "a", "slope", "soc"))
        # the controller plans as if rolling: the brakes' hold of a standing car is no force it can use
        rolling = ca.fmax(v, 2.0 * model.standstill)
        st = RideState(
            speed=rolling, accel=a, slope=s, heading=None, air_density=cond.air_density, soc=soc,
            ambient_temp_k=cond.ambient_temp_k if model.has("cold_road_load") else None,
            battery_temp_k=cond.battery_temp_k,
        )
        pt = model.point(st, cond.crew_mass_kg, CASADI)
        wheel = pt.wheel_force
        rest = ca.substitute(wheel, a, 0.0)
        battery = model.battery()
        self._battery = battery
        v_oc = battery.ocv_casadi(soc)
        p_term = pt.terminal_power
        # eq. 6, the battery's own (its stable root), with the model's R_i for the state (the constant unless an
        # effect such as battery_resistance_temp makes it depend on the cells' temperature)
        current = battery.current_casadi(p_term, soc, r_i_ohm=model.internal_resistance(st, CASADI))
        self.resist = ca.Function("resist", [v, s], [rest])
        self.dresist = ca.Function("dresist", [v, s], [ca.jacobian(rest, v)])
        self.wheel = ca.Function("wheel", [v, a, s], [wheel])
        self.cell_power = ca.Function("cell_power", [v, a, s, soc], [v_oc * current])
        self.terminal_power = ca.Function("terminal_power", [v, a, s, soc], [p_term])
        jac = ca.Function("dwda", [v, s], [ca.jacobian(wheel, a)])
        self.eff_mass = float(jac(1.0, 0.0))  # J·m (moving, level road)
        self._mapped: dict[int, Any] = {}
        # the profile's drive force over speed, tabulated once (2 mm/s steps: < 0.01 N from the function)
        lim = self.limits
        self._v_tab = np.linspace(0.0, lim.top_speed_mps, int(lim.top_speed_mps / 0.002) + 1)
        self._f_tab = np.array([lim.drive_force_available(float(x)) for x in self._v_tab])

    def drive_force_np(self, v: np.ndarray) -> np.ndarray:
        """`DriveLimits.drive_force_available` on arrays (tabulated; 0 above top speed)."""
        return np.interp(v, self._v_tab, self._f_tab, right=0.0)

    def cell_power_np(self, v: np.ndarray, a: np.ndarray, slope: np.ndarray, soc: float) -> np.ndarray:
        """`cell_power` on numpy arrays (any common shape) through the same `Model.point` (NUMPY ops):
        the eco planner evaluates whole tables of transitions at once. The inputs keep their own
        broadcastable shapes (a speed per node, a slope per step), so an effect of the speed and slope alone
        is computed once per node, not once per transition: element-wise, the same numbers."""
        shape = np.broadcast(v, a, slope).shape
        v, a, slope = (np.asarray(x, dtype=float) for x in (v, a, slope))
        st = RideState(
            speed=np.maximum(v, 2.0 * self.standstill), accel=a, slope=slope, heading=None,
            air_density=self.cond.air_density, soc=soc,
            ambient_temp_k=self.cond.ambient_temp_k if self.model.has("cold_road_load") else None,
            battery_temp_k=self.cond.battery_temp_k,
        )
        pt = self.model.point(st, self.cond.crew_mass_kg, NUMPY)
        terminal = np.broadcast_to(np.asarray(pt.terminal_power, dtype=float), shape)
        res = self._battery.solve(terminal, soc, self.model.internal_resistance(st, NUMPY))
        return np.asarray(res.ideal_power_w, dtype=float)  # of `shape`: the terminal power's

    def resist_np(self, v: np.ndarray, slope: np.ndarray) -> np.ndarray:
        """`resist` on numpy arrays (the same `Model.mechanics`, NUMPY ops)."""
        v, slope = np.broadcast_arrays(np.asarray(v, dtype=float), np.asarray(slope, dtype=float))
        st = RideState(speed=np.maximum(v, 2.0 * self.standstill), accel=np.zeros_like(v), slope=slope,
                       heading=None, air_density=self.cond.air_density, soc=0.5,
                       ambient_temp_k=self.cond.ambient_temp_k if self.model.has("cold_road_load") else None)
        return np.broadcast_to(np.asarray(self.model.mechanics(st, self.cond.crew_mass_kg, NUMPY)[4], dtype=float),
                               v.shape)

    def linearisation(self, n: int) -> Any:
        """(resist, dresist) on n points in one call: v[n], slope[n] -> R[n], dR/dv[n]."""
        f = self._mapped.get(n)
        if f is None:
            import casadi as ca

            v, s = ca.MX.sym("v", n), ca.MX.sym("s", n)
            both = ca.Function("lin", [self.resist.sx_in(0), self.resist.sx_in(1)],
                               [self.resist(*self.resist.sx_in()), self.dresist(*self.resist.sx_in())])
            mapped = both.map(n)
            r, dr = mapped(v.T, s.T)
            f = ca.Function("lin_n", [v, s], [r.T, dr.T]).expand()
            self._mapped[n] = f
        return f
