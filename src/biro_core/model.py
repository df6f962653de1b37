"""The energy model: a set of catalog effects with parameter values, evaluated in one fixed pipeline.

`Model.point(state, ops)` is the whole physics for one instant (or a vector of instants) and is
written once against `ops`: numpy for rides, floats for the forward simulation, CasADi for the MPC.
`Model.evaluate(inputs)` adds what needs the whole time series: SOC by eq. 7, energies.

Pipeline (contract §2): mass and air speed and road-load factor from the modifiers → road-load
forces (positive opposing motion; their sum is the wheel force the drive train must deliver,
negative when braking) → the motors take the propelling force and, up to the regen limit, the
braking force; friction brakes take the rest → motor + inverter loss for the motor torque → plus
auxiliary power → battery terminal power → current, voltage, SOC (eq. 6-7). Below the standstill
speed the brakes hold the car: no traction force, no drive loss; auxiliaries still draw.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from biro_core.battery import Battery
from biro_core.effects import CATALOG, Context, Effect, RideState, effect_class
from biro_core.errors import BiroInputError
from biro_core.numerics import integrate
from biro_core.ops import NUMPY
from biro_core.profile import Profile, load_profile


@dataclass
class PointResult:
    """The physics at one instant (or element-wise for arrays). Powers in W, forces in N."""

    forces: dict[str, Any]  # per force effect, positive opposing motion
    wheel_force: Any  # Σ forces: what the drive train must put on the road (negative = braking)
    motor_force: Any  # the motors' share (propelling, or recuperating up to the regen limit)
    friction_force: Any  # friction brake force (≤ 0)
    drive_loss: Any  # motor + inverter loss while the motors work
    drive_power: Any  # electrical power into the motors + inverters (negative = recuperated)
    aux_power: Any
    terminal_power: Any  # what the battery delivers at its terminals
    mass_kg: Any
    air_speed: Any

    def power_by_effect(self, speed: Any, battery_loss: Any = 0.0) -> dict[str, Any]:
        """Power of each part of the chain (W), one accounting for the offline breakdown and the live node.

        Each force effect: F·v (signed: a descent or a slow-down returns power); friction_brake: −F_fr·v
        (≥ 0, dissipated); drive_loss: electrical drive power − motor force·v (≥ 0 driving, and what
        recuperation loses); aux; battery_loss: I²R. They sum to the ideal (cell) power V_oc·I."""
        out = {name: f * speed for name, f in self.forces.items()}
        out["friction_brake"] = -self.friction_force * speed
        out["drive_loss"] = self.drive_power - self.motor_force * speed
        out["aux"] = self.aux_power
        out["battery_loss"] = battery_loss
        return out


@dataclass
class RideInputs:
    """A ride as the model needs it: SI arrays on one time base (see biro_core.ride for building one)."""

    t_s: np.ndarray
    speed: np.ndarray  # m/s ≥ 0
    accel: np.ndarray  # m/s²
    slope: np.ndarray  # rise/run, positive uphill
    crew_mass_kg: float = 80.0
    heading: np.ndarray | None = None  # rad, 0 = north, clockwise
    ambient_temp_k: np.ndarray | None = None
    air_density: np.ndarray | float | None = None  # None: the profile's default
    soc_measured: np.ndarray | None = None  # fraction, as the car reports it
    soc0: float | None = None  # initial SOC for eq. 7; default: first measured, else 0.8
    aux_known_w: np.ndarray | None = None  # logged auxiliary power (a known load, not diagnosed)
    battery_temp_k: np.ndarray | None = None  # cell (pack) temperature, K; None: its effects are inactive

    def __len__(self) -> int:
        return int(self.t_s.size)

    def subset(self, mask: np.ndarray) -> RideInputs:
        """The samples where mask is true (arrays sliced, scalars kept)."""
        out = copy.copy(self)
        for name in ("t_s", "speed", "accel", "slope", "heading", "ambient_temp_k", "soc_measured", "aux_known_w",
                     "battery_temp_k"):
            val = getattr(self, name)
            if isinstance(val, np.ndarray):
                setattr(out, name, val[mask])
        if isinstance(self.air_density, np.ndarray):
            out.air_density = self.air_density[mask]
        return out


@dataclass
class Evaluation:
    """A whole ride evaluated: per-sample arrays and energies (J)."""

    t_s: np.ndarray
    point: PointResult
    battery_power: np.ndarray  # terminal power, W, positive discharging
    current: np.ndarray  # A, positive discharging
    voltage: np.ndarray  # V, terminal
    ocv: np.ndarray
    ideal_power: np.ndarray  # V_oc·I
    battery_loss: np.ndarray  # I²R
    soc: np.ndarray  # modeled, fraction
    over_demand: np.ndarray  # bool per sample
    speed: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def battery_energy_j(self) -> float:
        return integrate(self.battery_power, self.t_s)

    def energy_by_effect(self) -> dict[str, float]:
        """Energy of each part of the chain over the ride (J), a closed sum: the parts add up to the
        energy drawn from the cells, ∫V_oc·I dt (see `PointResult.power_by_effect`)."""
        n = self.speed.size
        parts = self.point.power_by_effect(self.speed, self.battery_loss)
        return {k: integrate(np.broadcast_to(np.asarray(v, dtype=float), (n,)), self.t_s) for k, v in parts.items()}

    @property
    def recuperated_j(self) -> float:
        """Electrical energy the motors returned to the battery (≤ 0); inside the forces' parts already."""
        return integrate(np.minimum(np.asarray(self.point.drive_power, dtype=float), 0.0), self.t_s)


class Model:
    """A set of catalog effects with parameter values, on a vehicle profile."""

    def __init__(
        self,
        profile: Profile | str = "biro",
        effects: list[str] | None = None,
        values: dict[str, dict[str, float]] | None = None,
    ) -> None:
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        names = list(self.profile.model if effects is None else effects)
        self.effects: dict[str, Effect] = {}
        self.values: dict[str, dict[str, float]] = {}
        for name in names:
            self._add(name, (values or {}).get(name))
        v = self.profile.vehicle
        self.vehicle_mass = v["mass_kg"]
        self.wheel_radius = v["wheel_radius_m"]
        self.standstill = v["standstill_speed_mps"]

    # composition --------------------------------------------------------------------------------
    def _add(self, name: str, values: dict[str, float] | None) -> None:
        cls = effect_class(name)
        vals = self.profile.effect_values(cls.name)
        for key, val in (values or {}).items():
            cls.param(key)
            vals[key] = float(val)
        self.effects[cls.name] = cls()
        self.values[cls.name] = vals
        self._plan_key = None

    @property
    def names(self) -> list[str]:
        return list(self.effects)

    def has(self, name: str) -> bool:
        return name in self.effects

    def copy(self) -> Model:
        new = Model.__new__(Model)
        new.__dict__.update(self.__dict__)
        new.effects = dict(self.effects)
        new.values = copy.deepcopy(self.values)
        new._plan_key = None
        return new

    def with_effect(self, name: str, values: dict[str, float] | None = None) -> Model:
        """This model plus effect `name` (or with its values replaced if it is already in)."""
        new = self.copy()
        new._add(name, {**new.values.get(name, {}), **(values or {})} if name in new.values else values)
        return new

    def without(self, name: str) -> Model:
        effect_class(name)
        if name not in self.effects:
            raise BiroInputError(f"effect '{name}' is not in the model ({', '.join(self.names)})")
        new = self.copy()
        del new.effects[name]
        del new.values[name]
        return new

    def battery(self) -> Battery:
        r = sum(e.internal_resistance_ohm(self.values[n]) for n, e in self.effects.items())
        return Battery(self.profile, r)

    def resistance_factor(self, st: RideState, ops: Any = NUMPY) -> Any:
        """The factor on the battery's series resistance for the state (1.0 when no effect sets one, e.g. the cell
        temperature of `battery_resistance_temp`): R_i(state) = `battery().r_i_ohm` × this, on any ops."""
        factor = 1.0
        for e, p in self._plan()[7]:
            factor = factor * e.resistance_factor(p, st, ops)
        return factor

    def internal_resistance(self, st: RideState, ops: Any = NUMPY) -> Any:
        """The pack's series resistance R_i (Ω) for the state: `battery().r_i_ohm` × `resistance_factor`; a float
        when no effect depends on the state (then exactly the constant of before)."""
        r = self.battery().r_i_ohm
        return r if not self._plan()[7] else r * self.resistance_factor(st, ops)

    # physics ------------------------------------------------------------------------------------
    def _plan(self) -> tuple:
        """Effects grouped by hook, so a simulation step does not scan every effect for every hook."""
        key = tuple(self.effects)
        if getattr(self, "_plan_key", None) != key:
            items = [(n, e, self.values[n]) for n, e in self.effects.items()]
            over = lambda hook: [(e, p) for _n, e, p in items if type(e).__dict__.get(hook) is not None]  # noqa: E731
            self._plan_cache = (
                over("extra_mass_kg"), over("air_speed_delta"), over("road_load_increase"),
                [(n, e, p) for n, e, p in items if e.has_force], over("regen_force_limit_n"),
                [(e, p) for _n, e, p in items if e.has_drive_loss], over("aux_power_w"),
                over("resistance_factor"), over("regen_power_limit_w"),
            )
            self._plan_key = key
        return self._plan_cache

    def mechanics(self, st: RideState, crew_mass_kg: float, ops: Any = NUMPY) -> tuple:
        """The mechanical half of `point`: (mass, air speed, moving, forces by effect, wheel force).

        The forward simulation needs only this, once per step."""
        masses, winds, colds, force_effects = self._plan()[:4]
        mass = self.vehicle_mass + crew_mass_kg
        for e, p in masses:
            mass = mass + e.extra_mass_kg(p)
        air_speed = st.speed
        for e, p in winds:
            air_speed = air_speed + e.air_speed_delta(p, st, ops)
        road_factor = 1.0
        for e, p in colds:
            road_factor = road_factor + e.road_load_increase(p, st, ops)
        cx = Context(mass_kg=mass, alpha=ops.atan(st.slope), air_speed=air_speed, road_load_factor=road_factor)
        moving = ops.gt(st.speed, self.standstill)
        forces = {n: ops.where(moving, e.force_n(p, st, cx, ops), 0.0) for n, e, p in force_effects}
        wheel = 0.0 * st.speed
        for f in forces.values():
            wheel = wheel + f
        return mass, air_speed, moving, forces, wheel

    def point(self, st: RideState, crew_mass_kg: float, ops: Any = NUMPY) -> PointResult:
        """The physics of one instant (element-wise on arrays), written once for every ops."""
        regens, losses, auxes, _factors, caps = self._plan()[4:9]
        mass, air_speed, moving, forces, wheel = self.mechanics(st, crew_mass_kg, ops)
        regen_limit = 0.0
        for e, p in regens:
            regen_limit = regen_limit + e.regen_force_limit_n(p, st, ops)
        for e, p in caps:  # a power cap at the motor shaft (cold_regen_limit) is a force cap P/v at speed v
            regen_limit = ops.minimum(regen_limit, e.regen_power_limit_w(p, st, ops) / ops.maximum(st.speed, 0.5))
        motor = ops.where(ops.gt(wheel, 0.0), wheel, ops.maximum(wheel, -regen_limit))
        friction = wheel - motor
        r = self.wheel_radius
        omega, torque = st.speed / r, motor * r
        p_mech = motor * st.speed
        loss = 0.0
        for e, p in losses:
            loss = loss + e.drive_loss_w(p, omega, torque, p_mech, ops)
        drive = ops.where(
            ops.gt(motor, 0.0),
            p_mech + loss,
            ops.where(ops.lt(motor, 0.0), ops.minimum(0.0, p_mech + loss), 0.0),
        )
        drive = ops.where(moving, drive, 0.0)
        aux = 0.0
        for e, p in auxes:
            aux = aux + e.aux_power_w(p, st, ops)
        return PointResult(
            forces=forces, wheel_force=wheel, motor_force=motor, friction_force=friction, drive_loss=loss,
            drive_power=drive, aux_power=aux, terminal_power=drive + aux, mass_kg=mass, air_speed=air_speed,
        )

    def state(self, inputs: RideInputs, soc: np.ndarray | float) -> RideState:
        rho = self.profile.vehicle["air_density_kg_m3"] if inputs.air_density is None else inputs.air_density
        return RideState(
            speed=inputs.speed, accel=inputs.accel, slope=inputs.slope, heading=inputs.heading,
            ambient_temp_k=inputs.ambient_temp_k, air_density=rho, soc=soc, battery_temp_k=inputs.battery_temp_k,
        )

    def evaluate(self, inputs: RideInputs) -> Evaluation:
        """Evaluate a whole ride (numpy). SOC follows eq. 7 from soc0; regen is gated by the SOC the
        car reports when it does (that is what its inverter sees), else by the modeled SOC. Two
        passes settle the weak coupling of SOC and V_oc (a third changes energies by < 1e-9)."""
        n = len(inputs)
        if n == 0:
            raise BiroInputError("the ride has no samples to evaluate")
        battery = self.battery()
        soc0 = inputs.soc0
        if soc0 is None:
            meas = inputs.soc_measured
            finite = meas[np.isfinite(meas)] if meas is not None else np.zeros(0)
            soc0 = float(finite[0]) if finite.size else 0.8
        soc = np.full(n, soc0)
        r_i = None  # the battery's constant R_i, unless an effect makes it depend on the state
        for _ in range(2):
            gate = soc
            if inputs.soc_measured is not None:
                gate = np.where(np.isfinite(inputs.soc_measured), inputs.soc_measured, soc)
            st = self.state(inputs, gate)
            pt = self.point(st, inputs.crew_mass_kg, NUMPY)
            terminal = np.broadcast_to(np.asarray(pt.terminal_power, dtype=float), (n,)).astype(float)
            if inputs.aux_known_w is not None:
                terminal = terminal + np.nan_to_num(inputs.aux_known_w)
            if self._plan()[7]:
                r_i = np.broadcast_to(np.asarray(self.internal_resistance(st, NUMPY), dtype=float), (n,))
            res = battery.solve(terminal, soc, r_i)
            soc = battery.soc_trajectory(inputs.t_s, res.ideal_power_w, soc0)
        pt.aux_power = np.broadcast_to(np.asarray(pt.aux_power, dtype=float), (n,)) + (
            0.0 if inputs.aux_known_w is None else np.nan_to_num(inputs.aux_known_w)
        )
        return Evaluation(
            t_s=inputs.t_s, point=pt, battery_power=terminal, current=res.current_a, voltage=res.voltage_v,
            ocv=res.ocv_v, ideal_power=res.ideal_power_w, battery_loss=res.loss_w, soc=soc,
            over_demand=np.asarray(res.over_demand), speed=inputs.speed,
        )


def default_model(profile: str | Profile = "biro") -> Model:
    """The profile's default model (for `biro`: the paper's loss model)."""
    return Model(profile)


LOSSLESS = ["inertia", "rolling", "aero", "grade"]  # paper Fig. 4: resistances only


def lossless_model(profile: str | Profile = "biro", max_recuperation: bool = True) -> Model:
    """Paper Fig. 4: driving resistances only. With `max_recuperation` every braking force is
    recuperated loss-free (the maximum possible recuperation the paper's lossless model shows)."""
    model = Model(profile, LOSSLESS + (["regen"] if max_recuperation else []))
    if max_recuperation:
        model.values["regen"].update(max_force_n=effect_class("regen").param("max_force_n").upper, soc_limit=1.0)
    return model


__all__ = ["Model", "RideInputs", "Evaluation", "PointResult", "default_model", "lossless_model", "CATALOG"]
