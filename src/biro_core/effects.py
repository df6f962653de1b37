"""The effect catalog (contract §2): every physical effect written once.

Each effect is a small class with named, bounded parameters and one or more *hooks* that the model
pipeline (`biro_core.model`) calls in a fixed order:

1. `extra_mass_kg`       mass beyond vehicle + crew (extra_mass)
2. `air_speed_delta`     added to the vehicle speed to give the air speed (wind)
3. `road_load_increase`  relative increase of the road-load forces (cold_road_load)
4. `force_n`             a force the drive train must overcome, N, positive opposing motion
                         (inertia, rolling, aero, grade, road_load)
5. `regen_force_limit_n` how much braking force the motors may recuperate (regen)
6. `drive_loss_w`        electrical loss of motors + inverters for a wheel torque (motor_losses,
                         drive_efficiency)
7. `aux_power_w`         electrical power of on-board consumers (aux_load)
8. `internal_resistance_ohm`  the battery's series resistance (battery_resistance)
9. `regen_power_limit_w` a cap on the recuperated power at the motor shaft, W (cold_regen_limit); the
                         regen force limit becomes min(Σ regen_force_limit_n, cap / v)
10. `resistance_factor`  a factor on the series resistance for the state, e.g. the cell temperature
                         (battery_resistance_temp)

Hooks take `ops` (`biro_core.ops`) so the same line evaluates a ride on numpy arrays, a simulation
step on floats and the MPC on CasADi symbols. Signs: speed ≥ 0 along travel; slope = rise/run,
positive uphill; heading 0 = north, clockwise; forces positive when they oppose motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from biro_core.errors import BiroInputError

G = 9.81  # m/s², contract §2


@dataclass(frozen=True)
class Param:
    """One parameter of an effect: SI unit, physical bounds (fits stay inside) and a default."""

    name: str
    unit: str
    default: float
    lower: float
    upper: float
    doc: str
    fit: bool = True  # whether diagnosis/fitting may estimate it from a ride


@dataclass
class RideState:
    """The measured or simulated state at one or many instants (numpy arrays, floats or CasADi)."""

    speed: Any  # m/s, ≥ 0 along travel
    accel: Any  # m/s², positive when speeding up
    slope: Any  # rise over run, positive uphill
    heading: Any = None  # rad, 0 = north, clockwise; None = unknown
    ambient_temp_k: Any = None  # K; None = unknown
    air_density: Any = 1.2  # kg/m³
    soc: Any = 0.8  # state of charge used for regen gating, fraction 0..1
    battery_temp_k: Any = None  # cell (pack) temperature, K; None = unknown: its effects are inactive


@dataclass
class Context:
    """Quantities derived once per evaluation from the state and the modifying effects."""

    mass_kg: Any
    alpha: Any  # road angle, rad, positive uphill
    air_speed: Any  # m/s, relative to the air along the vehicle axis
    road_load_factor: Any  # ≥ 1
    g: float = G


class Effect:
    """Base class: a named physical effect with parameters and hooks (all hooks default to 'none')."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()
    # inputs the effect needs from a ride beyond speed/acceleration, used to say what cannot be judged
    needs: ClassVar[tuple[str, ...]] = ()

    has_force: ClassVar[bool] = False
    has_drive_loss: ClassVar[bool] = False

    # hooks ------------------------------------------------------------------------------------
    def extra_mass_kg(self, p: dict[str, Any]) -> float:
        return 0.0

    def air_speed_delta(self, p: dict[str, Any], st: RideState, ops: Any) -> Any:
        return 0.0

    def road_load_increase(self, p: dict[str, Any], st: RideState, ops: Any) -> Any:
        return 0.0

    def force_n(self, p: dict[str, Any], st: RideState, cx: Context, ops: Any) -> Any:
        return 0.0

    def regen_force_limit_n(self, p: dict[str, Any], st: RideState, ops: Any) -> Any:
        return 0.0

    def drive_loss_w(self, p: dict[str, Any], omega: Any, torque: Any, p_mech: Any, ops: Any) -> Any:
        return 0.0

    def aux_power_w(self, p: dict[str, Any], st: RideState, ops: Any) -> Any:
        return 0.0

    def internal_resistance_ohm(self, p: dict[str, Any]) -> float:
        return 0.0

    def regen_power_limit_w(self, p: dict[str, Any], st: RideState, ops: Any) -> Any:
        return math.inf

    def resistance_factor(self, p: dict[str, Any], st: RideState, ops: Any) -> Any:
        return 1.0

    # helpers ----------------------------------------------------------------------------------
    @classmethod
    def param(cls, name: str) -> Param:
        for prm in cls.params:
            if prm.name == name:
                return prm
        raise BiroInputError(
            f"effect '{cls.name}' has no parameter '{name}'; it has: "
            + (", ".join(p.name for p in cls.params) or "none")
        )

    @classmethod
    def defaults(cls) -> dict[str, float]:
        return {p.name: p.default for p in cls.params}


# --- road-load forces ------------------------------------------------------------------------


class Inertia(Effect):
    name = "inertia"
    summary = "F = J·m·dv/dt, rotating-mass factor J"
    params = (Param("rotating_mass_factor", "-", 1.07, 1.0, 1.5, "J: rotating parts add ~7 % (paper 2.3)"),)
    has_force = True

    def force_n(self, p, st, cx, ops):
        return p["rotating_mass_factor"] * cx.mass_kg * st.accel


class Rolling(Effect):
    name = "rolling"
    summary = "F = m·g·C_r·cos α"
    params = (Param("c_r", "-", 0.032, 0.002, 0.1, "rolling resistance coefficient (paper Table 1, 300 kPa)"),)
    has_force = True

    def force_n(self, p, st, cx, ops):
        return cx.road_load_factor * cx.mass_kg * cx.g * p["c_r"] * ops.cos(cx.alpha)


class Aero(Effect):
    name = "aero"
    summary = "F = ½·ρ·C_a·A·v_air·|v_air|"
    params = (
        Param("c_a", "-", 0.46, 0.1, 1.5, "aerodynamic drag coefficient (paper Table 1)"),
        Param("frontal_area_m2", "m²", 1.3, 0.3, 6.0, "frontal area", fit=False),
    )
    has_force = True

    def force_n(self, p, st, cx, ops):
        return cx.road_load_factor * 0.5 * st.air_density * p["c_a"] * p["frontal_area_m2"] * (
            cx.air_speed * ops.abs(cx.air_speed)
        )


class Grade(Effect):
    name = "grade"
    summary = "F = m·g·sin α, α the road slope (positive uphill)"
    needs = ("slope",)
    has_force = True

    def force_n(self, p, st, cx, ops):
        return cx.mass_kg * cx.g * ops.sin(cx.alpha)


class RoadLoad(Effect):
    name = "road_load"
    summary = "coast-down form F = f0 + f1·v + f2·v_air·|v_air| (replaces rolling + aero, e.g. dynamometer targets)"
    params = (
        Param("f0_n", "N", 105.0, 0.0, 2000.0, "constant term (A)"),
        Param("f1_n_s_per_m", "N·s/m", 6.6, -20.0, 50.0, "linear term (B)"),
        Param("f2_n_s2_per_m2", "N·s²/m²", 0.2604, 0.0, 3.0, "quadratic term (C), at ρ = 1.2 kg/m³"),
    )
    has_force = True

    def force_n(self, p, st, cx, ops):
        rho_ratio = st.air_density / 1.2
        return cx.road_load_factor * (
            p["f0_n"] * ops.cos(cx.alpha)
            + p["f1_n_s_per_m"] * st.speed
            + p["f2_n_s2_per_m2"] * rho_ratio * cx.air_speed * ops.abs(cx.air_speed)
        )


# --- modifiers -------------------------------------------------------------------------------


class Wind(Effect):
    name = "wind"
    summary = "v_air = v + w·cos(β − ψ), wind from β, heading ψ; pure headwind when ψ unknown"
    params = (
        Param("speed_mps", "m/s", 3.0, 0.0, 25.0, "wind speed w"),
        Param("from_deg", "deg", 0.0, 0.0, 360.0, "direction the wind blows from, β (0 = north, clockwise)"),
    )
    needs = ("heading",)

    def air_speed_delta(self, p, st, ops):
        if st.heading is None:
            return p["speed_mps"]
        return p["speed_mps"] * ops.cos(p["from_deg"] * (math.pi / 180.0) - st.heading)


class ExtraMass(Effect):
    name = "extra_mass"
    summary = "mass beyond vehicle + crew, acting in inertia, rolling and grade"
    params = (Param("mass_kg", "kg", 80.0, 0.0, 1500.0, "extra mass (cargo, unreported passenger)"),)

    def extra_mass_kg(self, p):
        return p["mass_kg"]


class ColdRoadLoad(Effect):
    name = "cold_road_load"
    summary = "road-load forces × (1 + k·max(0, 20 °C − T_ambient)): cold tyres, bearings, lubricants"
    params = (Param("per_kelvin", "1/K", 0.01, 0.0, 0.2, "relative road-load increase per kelvin below 20 °C"),)
    needs = ("ambient_temp_c",)

    def road_load_increase(self, p, st, ops):
        if st.ambient_temp_k is None:
            return 0.0
        return p["per_kelvin"] * ops.maximum(0.0, 293.15 - st.ambient_temp_k)


# --- drive train and electrical --------------------------------------------------------------


class MotorLosses(Effect):
    name = "motor_losses"
    summary = "P_loss = c1·ω + c2·T² of motors + inverters (paper Table 2), driving and recuperating"
    params = (
        Param("c1_w_s_per_rad", "W·s/rad", 10.0, 0.0, 100.0, "speed-proportional loss (friction, iron)"),
        Param("c2_w_per_nm2", "W/(N·m)²", 0.0311, 0.0, 1.0, "copper loss per squared total wheel torque"),
    )
    has_drive_loss = True

    def drive_loss_w(self, p, omega, torque, p_mech, ops):
        return loss_map(0.0, p["c1_w_s_per_rad"], p["c2_w_per_nm2"], 0.0, 1.0, omega, torque, p_mech, ops)


def loss_map(c0: Any, c1: Any, c2: Any, k: Any, gear: Any, omega: Any, torque: Any, p_mech: Any, ops: Any) -> Any:
    """Motor + inverter (+ gear) loss: c0 + c1·ω_m + c2·T_m² + k·|P_mech|, ω_m = i·ω, T_m = T/i.

    Written once: `motor_losses` (paper Table 2: i = 1, c0 = k = 0) and `drive_map` are this map."""
    t_m = torque / gear
    return c0 + c1 * omega * gear + c2 * t_m * t_m + k * ops.abs(p_mech)


class DriveEfficiency(Effect):
    name = "drive_efficiency"
    summary = ("constant drive-train efficiency: P_el = P_mech/η_drive driving, P_mech·η_regen recuperating, "
               "plus the idle power of the drive system and 12 V network")
    params = (
        Param("eta_drive", "-", 0.85, 0.3, 1.0, "battery-to-wheel efficiency while driving"),
        Param("eta_regen", "-", 0.75, 0.0, 1.0, "wheel-to-battery efficiency while recuperating"),
        Param("idle_power_w", "W", 0.0, 0.0, 3000.0, "drive system and 12 V network while the car is on"),
    )
    has_drive_loss = True

    def aux_power_w(self, p, st, ops):
        return p["idle_power_w"]

    def drive_loss_w(self, p, omega, torque, p_mech, ops):
        return ops.where(
            ops.gt(p_mech, 0.0), p_mech * (1.0 / p["eta_drive"] - 1.0), -p_mech * (1.0 - p["eta_regen"])
        )


class Regen(Effect):
    name = "regen"
    summary = "recuperation while braking or descending, only while SOC < limit; friction brakes otherwise"
    params = (
        Param("max_force_n", "N", 400.0, 0.0, 20000.0, "largest recuperating force at the wheels", fit=False),
        Param("soc_limit", "-", 0.85, 0.0, 1.0, "recuperation only below this SOC (fraction)", fit=False),
    )

    def regen_force_limit_n(self, p, st, ops):
        return ops.where(ops.lt(st.soc, p["soc_limit"]), p["max_force_n"], 0.0)


class AuxLoad(Effect):
    name = "aux_load"
    summary = "constant electrical power of on-board equipment"
    params = (Param("power_w", "W", 100.0, 0.0, 10000.0, "auxiliary power drawn from the battery"),)

    def aux_power_w(self, p, st, ops):
        return p["power_w"]


class BatteryResistance(Effect):
    name = "battery_resistance"
    summary = "P_terminal = V_oc(SOC)·I − I²·R_i; SOC from ideal power (paper eqs. 6-7)"
    params = (Param("r_i_ohm", "Ω", 0.019, 0.0, 0.5, "pack internal resistance (fitted to paper Table 2)"),)

    def internal_resistance_ohm(self, p):
        return p["r_i_ohm"]


T_REF_K = 298.15  # 25 °C: the temperature a pack's datasheet resistance is stated at


class BatteryResistanceTemp(Effect):
    """R_i(T) = R_i · exp(B · (1/T_cell − 1/T_ref)): the series resistance of `battery_resistance` at the cell
    temperature. Why: the electrolyte's ionic conductivity and the charge-transfer kinetics are thermally
    activated (Arrhenius), so a Li-ion cell's resistance roughly doubles from 25 °C to 5 °C; B = E_a/R_gas in K
    (E_a ≈ 20-40 kJ/mol for the pulse resistance of NMC/graphite cells, B ≈ 2400-4800 K). `battery_resistance`'s
    r_i_ohm is then the value at T_ref. Without a cell temperature (`battery_temp_c` column) the factor is 1.
    I²R is lost inside the cells: it moves the voltage, the current and the SOC (eq. 6-7), never the terminal
    power V·I, so a power residual cannot judge it (the voltage does: `fit.fit_resistance_temp`)."""

    name = "battery_resistance_temp"
    summary = "R_i(T_cell) = R_i·exp(B·(1/T_cell − 1/T_ref)) (Arrhenius): a cold pack's resistance rises"
    params = (
        Param("activation_k", "K", 3000.0, 0.0, 8000.0, "B = E_a/R_gas: thermal activation of the resistance"),
        Param("ref_temp_k", "K", T_REF_K, 253.15, 333.15, "T_ref at which battery_resistance's r_i_ohm holds",
              fit=False),
    )
    needs = ("battery_temp",)

    def resistance_factor(self, p, st, ops):
        if st.battery_temp_k is None:
            return 1.0
        # clipped to −40 … 80 °C so a sensor's garbage cannot make the exponent explode (×190 at most)
        t = ops.minimum(ops.maximum(st.battery_temp_k, 233.15), 353.15)
        return ops.exp(p["activation_k"] * (1.0 / t - 1.0 / p["ref_temp_k"]))


class ColdRegenLimit(Effect):
    """The BMS limits the charge current of a cold pack (lithium plating on the graphite anode below ~10-15 °C),
    so the motors may recuperate at most P_max(T) = k·max(0, T_cell − T_0) at the motor shaft; the friction brakes
    take the rest. The regen force limit becomes min(regen's, P_max/v). A linear derating in temperature is what
    BMS charge-current tables approximate between their zero point T_0 and full current; above that the car's own
    `regen` limit (a force) is the smaller one. Without a cell temperature the cap is absent."""

    name = "cold_regen_limit"
    summary = "recuperated power at the motor shaft ≤ k·max(0, T_cell − T_0): the BMS's charge limit when cold"
    params = (
        Param("w_per_kelvin", "W/K", 1000.0, 100.0, 20000.0, "k: allowed recuperation power per kelvin above T_0"),
        Param("zero_temp_k", "K", 268.15, 233.15, 293.15, "T_0: cell temperature at which recuperation stops"),
    )
    # the defaults bind (10 kW at 5 °C, 30 kW at 25 °C) on purpose: a fit or diagnosis starts there, and a cap
    # above every braking power of a ride has no gradient to leave it by
    needs = ("battery_temp",)

    def regen_power_limit_w(self, p, st, ops):
        if st.battery_temp_k is None:
            return math.inf
        return p["w_per_kelvin"] * ops.maximum(0.0, st.battery_temp_k - p["zero_temp_k"])


CATALOG: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (
        Inertia, Rolling, Aero, Grade, MotorLosses, BatteryResistance, Regen, AuxLoad, Wind, ExtraMass,
        ColdRoadLoad, RoadLoad, DriveEfficiency, BatteryResistanceTemp, ColdRegenLimit,
    )
}


class DriveMap(Effect):
    name = "drive_map"
    summary = (
        "loss map of motor + inverter + gear, P_loss = c0 + c1·ω_m + c2·T_m² + k·|P_mech| while the motors "
        "drive or recuperate (ω_m = i·v/r, T_m = F·r/i), plus the idle power of the drive system and 12 V network"
    )
    # Why this form: a constant efficiency charges every watt the same, but a motor's copper loss grows with
    # torque squared, its iron/friction loss with speed, the inverter's switching loss with the current (≈ power)
    # and its control electronics and pumps draw a constant while the motors work. Fitted on real BMW i3 trips
    # the constant-efficiency form ran to its bounds (η_regen = 1); this one gives physical values
    # (docs/real-data.md). Signs: P_mech = F·v, positive driving, negative recuperating; the loss is ≥ 0 in
    # both, so it raises the power drawn while driving and lowers the power recovered while braking.
    params = (
        Param("gear_ratio", "-", 1.0, 0.1, 30.0, "motor revolutions per wheel revolution (BMW i3: 9.665)", fit=False),
        Param("c0_w", "W", 0.0, 0.0, 5000.0, "constant loss while the motors work (inverter, pumps, control)"),
        Param("c1_w_s_per_rad", "W·s/rad", 0.0, 0.0, 20.0, "speed-proportional loss per motor rad/s (iron, friction)"),
        Param("c2_w_per_nm2", "W/(N·m)²", 0.0, 0.0, 5.0, "copper loss per squared motor torque"),
        Param("k_power", "-", 0.05, 0.0, 0.5, "loss per watt of mechanical power, either direction (switching)"),
        Param("idle_power_w", "W", 0.0, 0.0, 3000.0, "drive system and 12 V network while the car is on"),
    )
    has_drive_loss = True

    def aux_power_w(self, p, st, ops):
        return p["idle_power_w"]

    def drive_loss_w(self, p, omega, torque, p_mech, ops):
        return loss_map(p["c0_w"], p["c1_w_s_per_rad"], p["c2_w_per_nm2"], p["k_power"], p["gear_ratio"], omega,
                        torque, p_mech, ops)


CATALOG["drive_map"] = DriveMap


def effect_class(name: str) -> type[Effect]:
    """The catalog entry called `name`, or an error that lists the catalog."""
    try:
        return CATALOG[name]
    except KeyError:
        raise BiroInputError(f"unknown effect '{name}'; the catalog has: {', '.join(CATALOG)}") from None


@dataclass
class EffectSpec:
    """An effect named on the command line, with the parameter values given there (maybe none)."""

    name: str
    values: dict[str, float] = field(default_factory=dict)


def parse_effect_spec(text: str) -> EffectSpec:
    """Parse 'aux_load:power_w=200,x=1' (or just 'aux_load'); values are SI as the parameter's unit."""
    name, _, rest = text.strip().partition(":")
    cls = effect_class(name.strip())
    values: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, val = item.partition("=")
        if not eq:
            raise BiroInputError(f"effect '{cls.name}': expected param=value, got '{item}'")
        prm = cls.param(key.strip())
        try:
            x = float(val)
        except ValueError:
            raise BiroInputError(f"effect '{cls.name}': {prm.name}='{val}' is not a number") from None
        if not (prm.lower <= x <= prm.upper) or not math.isfinite(x):
            raise BiroInputError(
                f"effect '{cls.name}': {prm.name}={x:g} {prm.unit} is outside [{prm.lower:g}, {prm.upper:g}]"
            )
        values[prm.name] = x
    return EffectSpec(cls.name, values)
