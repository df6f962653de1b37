"""Contract §2 written a second time, for the tests: an independent reference, not `biro_core.model`.

Why it exists: a diagnosis test whose ride is made by the same `Model` that diagnoses it cannot see
a wrong sign or a wrong factor in that Model (both sides move together). This module re-derives the
battery power of a ride from the contract's equations and the `biro` profile's table (contract §2,
numbers typed in here, never read from `biro_core.profile`), on plain numpy, sample by sample:

- forces (N, positive opposing motion): inertia J·m·dv/dt, rolling m·g·C_r·cos α, aero
  ½·ρ·C_a·A·v_air·|v_air| (v_air = v + headwind), grade m·g·sin α with α = atan(slope), slope =
  rise/run positive uphill; cold_road_load multiplies rolling and aero by 1 + k·max(0, 20 °C − T);
  extra_mass adds to m in inertia, rolling and grade;
- standstill (v ≤ 0.05 m/s): no traction force, no motor loss, only the auxiliary load draws;
- the motors take a propelling force whole, a braking force up to 400 N while SOC < 85 % (regen),
  the friction brakes the rest; loss c1·ω + c2·T² with ω = v/r, T = motor force · r, driving and
  recuperating; a recuperating motor whose loss exceeds its mechanical power returns nothing (it
  does not draw: the inverter stops recuperating);
- battery: P_terminal = V_oc(SOC)·I − I²·R_i (paper eq. 6), I positive discharging; SOC from the
  ideal power V_oc·I (paper eq. 7, E_b = 44.4 V · 111 Ah), stepped forward sample by sample
  with the trapezoid rule and solved consistently with the current at each sample.

The rides of the tests (`drive`, `write_ride`) are built here too: an analytic speed profile and an
analytic hill profile, so the acceleration and the slope are known exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# --- contract §2, the `biro` profile's reference parameters (typed in, on purpose) -----------------
VEHICLE_MASS_KG = 369.0
CREW_MASS_KG = 80.0
J_ROT = 1.07
C_R = 0.032
C_A = 0.46
AREA_M2 = 1.3
RHO = 1.2
G = 9.81
WHEEL_R_M = 0.2526
C1 = 10.0  # W·s/rad
C2 = 0.0311  # W/(N·m)²
R_I = 0.019  # Ω
REGEN_MAX_N = 400.0
REGEN_SOC = 0.85
STANDSTILL_MPS = 0.05
CELLS = 12
E_B_J = 44.4 * 111.0 * 3600.0
OCV_SOC_PCT = np.array([0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100], dtype=float)
OCV_CELL_V = np.array([3.00, 3.45, 3.60, 3.68, 3.74, 3.79, 3.85, 3.92, 4.00, 4.09, 4.20])


def ocv_v(soc: float | np.ndarray) -> float | np.ndarray:
    """Pack open-circuit voltage for SOC (fraction), linear between the table's points."""
    return CELLS * np.interp(np.asarray(soc) * 100.0, OCV_SOC_PCT, OCV_CELL_V)


@dataclass
class Hidden:
    """What the reference car has beyond the paper's loss model (0 = absent). Arrays allowed for aux_w."""

    aux_w: float | np.ndarray = 0.0  # aux_load power_w
    extra_kg: float = 0.0  # extra_mass mass_kg
    wind_mps: float = 0.0  # wind speed w
    wind_from_deg: float | None = None  # β, 0 = north, clockwise; None: a pure headwind (no heading known)
    cold_per_k: float = 0.0  # cold_road_load per_kelvin
    ambient_c: float = 20.0
    c_r: float = C_R
    regen: bool = True
    motor_losses: bool = True
    grade: bool = True
    disturbance_w: float | np.ndarray = 0.0  # unmodeled power (driver, traffic, gusts), W


@dataclass
class RefRide:
    """A ride of the reference car: inputs and the battery's signals, SI, positive discharging."""

    t: np.ndarray
    v: np.ndarray
    a: np.ndarray
    slope: np.ndarray
    elevation: np.ndarray
    wheel_force: np.ndarray
    terminal_w: np.ndarray
    current_a: np.ndarray
    voltage_v: np.ndarray
    soc: np.ndarray
    crew_kg: float = CREW_MASS_KG
    hidden: Hidden = field(default_factory=Hidden)
    heading: np.ndarray | None = None  # rad, 0 = north, clockwise

    @property
    def energy_j(self) -> float:
        return float(np.trapezoid(self.terminal_w, self.t))


def wheel_force(v, a, slope, crew_kg: float = CREW_MASS_KG, h: Hidden | None = None, heading=None) -> np.ndarray:
    """Σ road-load forces (N, positive opposing motion), zero at standstill. heading ψ in rad (0 = north)."""
    h = h or Hidden()
    v, a, slope = (np.asarray(x, dtype=float) for x in (v, a, slope))
    if h.wind_from_deg is None or heading is None:
        v_air = v + h.wind_mps
    else:
        v_air = v + h.wind_mps * np.cos(math.radians(h.wind_from_deg) - np.asarray(heading, dtype=float))
    m = VEHICLE_MASS_KG + crew_kg + h.extra_kg
    alpha = np.arctan(slope)
    cold = 1.0 + h.cold_per_k * max(0.0, 20.0 - h.ambient_c)
    f = J_ROT * m * a + cold * m * G * h.c_r * np.cos(alpha) + cold * 0.5 * RHO * C_A * AREA_M2 * v_air * np.abs(v_air)
    if h.grade:
        f = f + m * G * np.sin(alpha)
    return np.where(v > STANDSTILL_MPS, f, 0.0)


def drive_power(v, f, soc, h: Hidden | None = None) -> np.ndarray:
    """Electrical power into motors + inverters (W, negative when recuperating) for wheel force f."""
    h = h or Hidden()
    v, f, soc = (np.asarray(x, dtype=float) for x in (v, f, soc))
    limit = np.where((soc < REGEN_SOC) & h.regen, REGEN_MAX_N, 0.0)
    f_motor = np.where(f > 0.0, f, np.maximum(f, -limit))
    p_mech = f_motor * v
    loss = (C1 * v / WHEEL_R_M + C2 * (f_motor * WHEEL_R_M) ** 2) if h.motor_losses else 0.0 * v
    p = np.where(f_motor > 0.0, p_mech + loss, np.where(f_motor < 0.0, np.minimum(0.0, p_mech + loss), 0.0))
    return np.where(v > STANDSTILL_MPS, p, 0.0)


def battery_current(p_w: float, soc: float) -> tuple[float, float]:
    """(current A, terminal voltage V) delivering terminal power p_w at soc: eq. 6 solved for I."""
    e = float(ocv_v(soc))
    i = (e - math.sqrt(e * e - 4.0 * R_I * p_w)) / (2.0 * R_I)
    return i, e - i * R_I


def run(t, v, a, slope, crew_kg: float = CREW_MASS_KG, soc0: float = 0.8, h: Hidden | None = None,
        elevation=None, heading=None) -> RefRide:
    """The reference car over a trajectory: forces, drive power, battery, SOC, sample by sample."""
    h = h or Hidden()
    t, v, a, slope = (np.asarray(x, dtype=float) for x in (t, v, a, slope))
    n = t.size
    f = wheel_force(v, a, slope, crew_kg, h, heading)
    aux = np.broadcast_to(np.asarray(h.aux_w, dtype=float), (n,))
    dist = np.broadcast_to(np.asarray(h.disturbance_w, dtype=float), (n,))
    soc = np.empty(n)
    cur = np.empty(n)
    volt = np.empty(n)
    term = np.empty(n)
    s = soc0
    p_id_prev = 0.0
    for k in range(n):
        if k:
            guess = s  # SOC[k] from the trapezoid of V_oc·I; fixed point in SOC[k] (converges in a few steps)
            for _ in range(6):
                p = float(drive_power(v[k], f[k], guess, h)) + aux[k] + dist[k]
                i, _u = battery_current(p, guess)
                guess_new = s - 0.5 * (t[k] - t[k - 1]) * (p_id_prev + float(ocv_v(guess)) * i) / E_B_J
                if abs(guess_new - guess) < 1e-15:
                    break
                guess = guess_new
            s = guess_new
        p = float(drive_power(v[k], f[k], s, h)) + aux[k] + dist[k]
        i, u = battery_current(p, s)
        soc[k], cur[k], volt[k], term[k] = s, i, u, p
        p_id_prev = float(ocv_v(s)) * i
    z = np.zeros(n) if elevation is None else np.asarray(elevation, dtype=float)
    return RefRide(t, v, a, slope, z, f, term, cur, volt, soc, crew_kg, h,
                   None if heading is None else np.asarray(heading, dtype=float))


# --- the rides the tests drive --------------------------------------------------------------------


def speed_profile(t: np.ndarray, trip_s: float = 100.0, v_cruise: float = 9.0) -> tuple[np.ndarray, np.ndarray]:
    """(v, dv/dt), analytic: trips of `trip_s` each, a cosine ramp up over 14 s, a cruise that
    sways up by 1.2 m/s twice, a cosine ramp down over 12 s to a stop held for 8 s (speed and
    acceleration continuous). Decelerations reach −1.2 m/s², beyond what the 400 N of regen take,
    so the friction brakes work too."""
    tau = np.mod(t, trip_s)
    up, down, stop = 14.0, 12.0, 8.0
    t_down = trip_s - stop - down
    period = (t_down - up) / 2.0  # two sways per cruise: speed and acceleration continuous at both ends
    w = math.pi / period
    cruise = v_cruise + 1.2 * np.sin(w * (tau - up)) ** 2
    dcruise = 1.2 * w * np.sin(2.0 * w * (tau - up))
    ramp_up = 0.5 * (1 - np.cos(math.pi * tau / up))
    d_ramp_up = 0.5 * math.pi / up * np.sin(math.pi * tau / up)
    ramp_dn = 0.5 * (1 + np.cos(math.pi * (tau - t_down) / down))
    d_ramp_dn = -0.5 * math.pi / down * np.sin(math.pi * (tau - t_down) / down)
    v = np.where(tau < up, v_cruise * ramp_up, np.where(tau < t_down, cruise,
                 np.where(tau < t_down + down, v_cruise * ramp_dn, 0.0)))
    a = np.where(tau < up, v_cruise * d_ramp_up, np.where(tau < t_down, dcruise,
                 np.where(tau < t_down + down, v_cruise * d_ramp_dn, 0.0)))
    return v, a


def hills(distance: np.ndarray, climb_m: float = 20.0, wavelength_m: float = 900.0,
          rise_per_m: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """(elevation m, slope rise/run) along the road: a steady one-way rise plus rolling hills.

    z(s) = 250 + rise·s + climb/2·(1 − cos 2πs/λ); slope = dz/ds (< 8 %: sin ≈ tan to 0.3 %, the
    elevation is taken along the road, as a logger's barometer or a route planner gives it)."""
    k = 2.0 * math.pi / wavelength_m
    z = 250.0 + rise_per_m * distance + 0.5 * climb_m * (1.0 - np.cos(k * distance))
    slope = rise_per_m + 0.5 * climb_m * k * np.sin(k * distance)
    return z, slope


def drive(duration_s: float = 300.0, dt: float = 0.1, flat: bool = False, climb_m: float = 20.0,
          rise_per_m: float = 0.01, **kw) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, v, a, elevation, slope) of a test ride: `speed_profile` over `hills` (or a flat road)."""
    t = np.arange(0.0, duration_s + 0.5 * dt, dt)
    v, a = speed_profile(t, **kw)
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    if flat:
        return t, v, a, np.full(t.size, 250.0), np.zeros(t.size)
    z, slope = hills(d, climb_m=climb_m, rise_per_m=rise_per_m)
    return t, v, a, z, slope


def loop_heading(t: np.ndarray, v: np.ndarray, loop_m: float = 1500.0) -> np.ndarray:
    """Heading (rad, 0 = north, clockwise) of a car driving round a circle of `loop_m`: every direction."""
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return np.mod(2.0 * math.pi * d / loop_m, 2.0 * math.pi)


def ar1_noise(n: int, sigma_w: float, corr_s: float, dt: float, seed: int) -> np.ndarray:
    """Unmodeled power (W): Gaussian, std sigma_w, correlated over corr_s (AR(1); corr_s = 0: white)."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(n)
    if corr_s <= 0:
        return sigma_w * e
    phi = math.exp(-dt / corr_s)
    x = np.empty(n)
    x[0] = e[0]
    for k in range(1, n):
        x[k] = phi * x[k - 1] + math.sqrt(1 - phi * phi) * e[k]
    return sigma_w * x


def write_ride(path: Path, ride: RefRide, exact: bool = False) -> Path:
    """The ride as the car logs it (contract §1): speed, V, I, SOC, elevation_m (heading_deg when the
    ride has one); no temperature, no pressure (so ρ is the profile's 1.2 kg/m³).
    `exact`: 9 significant digits instead of the logger's 10 mV / 10 mA steps."""
    from biro_core.telemetry import telemetry_from_columns, write_telemetry

    cols = {
        "t_s": ride.t, "speed_mps": ride.v, "battery_voltage_v": ride.voltage_v,
        "battery_current_a": ride.current_a, "soc_pct": 100.0 * ride.soc, "elevation_m": ride.elevation,
    }
    if ride.heading is not None:
        cols["heading_deg"] = np.degrees(ride.heading) % 360.0
    meta = {"vehicle": "biro", "crew_mass_kg": f"{ride.crew_kg:g}", "source": "tests/reference_physics.py"}
    fmt = {k: "%.9g" for k in cols} if exact else None
    write_telemetry(path, telemetry_from_columns(cols, meta), float_format=fmt)
    return path
