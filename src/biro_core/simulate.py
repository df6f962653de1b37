"""The virtual car: a PID driver follows a cycle through the model's own physics (forward simulation).

Mechanics step by step (semi-explicit Euler at `dt`): the resistances come from `Model.point` on
floats, the driver's pedals give the wheel force within the car's limits, a = (F − F_res)/(J·m).
The electrical side is then `Model.evaluate` on the simulated trajectory, so simulation, live
estimation and diagnosis share one physics: the recorded acceleration is exactly
(v[k+1] − v[k])/dt, and the wheel force of the evaluation equals the force the driver applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from biro_core.atmosphere import ZERO_C_K, air_density, pressure_at_altitude
from biro_core.driver import DriveLimits, PidDriver, PidGains
from biro_core.effects import RideState
from biro_core.model import Evaluation, Model, RideInputs
from biro_core.ops import SCALAR

START_LAT, START_LON = 49.8388478, 18.1391908  # paper: the faculty garage, VŠB-TU Ostrava


@dataclass
class SimResult:
    """A simulated ride: truth arrays (SI) on the simulation time base, and the model's evaluation."""

    t_s: np.ndarray
    target_speed: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    distance: np.ndarray
    slope: np.ndarray
    elevation: np.ndarray
    heading: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    accel_pedal: np.ndarray
    brake_pedal: np.ndarray
    saturated: np.ndarray  # the car could not do what the cycle asked (force, power, top speed)
    inputs: RideInputs
    evaluation: Evaluation
    ambient_temp_c: float
    crew_mass_kg: float
    notes: list[str] = field(default_factory=list)
    battery_temp_c: float | None = None  # the pack's (cell) temperature, °C; None: not simulated, not logged

    def tracking(self, recovery_s: float = 5.0) -> dict[str, float]:
        """Speed-tracking quality: RMSE (m/s) where the car can keep up, and the share where it cannot.

        'Cannot keep up' = the cycle asks for more than the car's limits (saturated pedal or a
        target above top speed), plus `recovery_s` after each such stretch while it catches up."""
        bad = self.saturated.copy()
        if bad.any():
            dt = float(np.median(np.diff(self.t_s)))
            k = max(1, int(round(recovery_s / dt)))
            idx = np.flatnonzero(bad)
            for i in idx:
                bad[i : i + k] = True
        ok = ~bad
        err = self.speed - self.target_speed
        return {
            "rmse_mps": float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else math.nan,
            "rmse_all_mps": float(np.sqrt(np.mean(err**2))),
            "share_cannot_keep_up": float(bad.mean()),
        }

    def cannot_keep_up_spans(self) -> list[tuple[float, float]]:
        """Time spans (start, end) in s where the car was at its limits."""
        spans: list[tuple[float, float]] = []
        s = self.saturated.astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], s, [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            spans.append((float(self.t_s[a]), float(self.t_s[min(b, len(self.t_s) - 1)])))
        return spans


def _moving_average(x: np.ndarray, width: int) -> np.ndarray:
    """Centered moving average (edges: shrinking window), width in samples."""
    if width <= 1:
        return x.copy()
    kernel = np.ones(width) / width
    num = np.convolve(x, kernel, mode="same")
    den = np.convolve(np.ones_like(x), kernel, mode="same")
    return num / den


def _interp_cursor(xs: np.ndarray, ys: np.ndarray):
    """Linear interpolation for a monotonically increasing query (O(1) per call, plain floats)."""
    xs_l, ys_l = xs.tolist(), ys.tolist()
    n = len(xs_l)
    state = [0]

    def f(x: float) -> float:
        i = state[0]
        while i < n - 2 and x > xs_l[i + 1]:
            i += 1
        state[0] = i
        if x <= xs_l[0]:
            return ys_l[0]
        if x >= xs_l[-1]:
            return ys_l[-1]
        x0, x1 = xs_l[i], xs_l[i + 1]
        w = (x - x0) / (x1 - x0) if x1 > x0 else 0.0
        return ys_l[i] + w * (ys_l[i + 1] - ys_l[i])

    return f


def simulate(
    model: Model,
    cycle,
    crew_mass_kg: float | None = None,
    soc0: float = 0.8,
    dt: float = 0.1,
    ambient_temp_c: float = 15.0,
    pressure_sea_level_pa: float = 101325.0,
    gains: PidGains | None = None,
    driver: PidDriver | None = None,
    battery_temp_c: float | None = None,
) -> SimResult:
    """Drive `cycle` (biro_core.cycles.Cycle) with the PID driver through `model` (the virtual car).

    `battery_temp_c`: a constant pack temperature (°C), which the effects that read it (battery_resistance_temp,
    cold_regen_limit) act on and the ride logs as `battery_temp_c`; None leaves them inactive."""
    crew = model.profile.vehicle["crew_mass_kg"] if crew_mass_kg is None else float(crew_mass_kg)
    limits = DriveLimits.from_profile(model.profile)
    driver = driver or PidDriver(limits, gains)  # any object with PidDriver's `command` (e.g. the MPC)
    t_end = float(cycle.t_s[-1])
    t = np.arange(0.0, t_end + 0.5 * dt, dt)
    n = t.size
    target = np.interp(t, cycle.t_s, cycle.speed_mps)
    # the driver rounds the cycle's corners (jerk-limited, like a person): a 1 s moving average
    smooth = _moving_average(target, max(1, int(round(driver.gains.smoothing_s / dt))))
    preview = driver.gains.preview_s
    ahead = np.interp(t + preview, t, smooth)
    target_accel = (ahead - smooth) / preview

    route = cycle.route
    if route is not None:
        grid_d = np.asarray(route.distance_m, dtype=float)
        slope_of = _interp_cursor(grid_d, np.asarray(route.slope_at(grid_d), dtype=float))
        heading_of = _interp_cursor(grid_d, np.unwrap(np.asarray(route.heading_rad, dtype=float)))
    else:
        slope_of = heading_of = None  # flat, constant heading north
    temp_k = ambient_temp_c + ZERO_C_K
    pack_k = None if battery_temp_c is None else float(battery_temp_c) + ZERO_C_K
    has_temp = model.has("cold_road_load")
    rho0 = float(air_density(pressure_sea_level_pa, temp_k))
    j_factor = model.values["inertia"]["rotating_mass_factor"] if model.has("inertia") else 1.0

    speed = np.zeros(n)
    accel = np.zeros(n)
    dist = np.zeros(n)
    slope = np.zeros(n)
    heading = np.zeros(n)
    pedal_a = np.zeros(n)
    pedal_b = np.zeros(n)
    saturated = np.zeros(n, dtype=bool)
    v, d = 0.0, 0.0
    h_now = float(route.at(0.0)[0]) if route is not None else 0.0
    height = np.zeros(n)
    st = RideState(speed=0.0, accel=0.0, slope=0.0, heading=0.0 if route is not None else None,
                   ambient_temp_k=temp_k if has_temp else None, air_density=rho0, soc=soc0, battery_temp_k=pack_k)
    for k in range(n):
        s = slope_of(d) if slope_of else 0.0
        h = heading_of(d) if heading_of else 0.0
        st.speed, st.slope, st.accel = v, s, 0.0
        if route is not None:
            st.heading = h
        mass, _air, _moving, _forces, wheel = model.mechanics(st, crew, SCALAR)
        resist = wheel if v > model.standstill else 0.0
        eff_mass = j_factor * mass
        a_p, b_p, force = driver.command(smooth[k], target_accel[k], v, resist, eff_mass, dt)
        if v <= model.standstill and force <= resist:
            a = 0.0  # the brakes hold a standing car; it does not roll backwards
            v_next = v
        else:
            a = (force - resist) / eff_mass
            v_next = v + a * dt
            if v_next < 0.0:
                v_next, a = 0.0, -v / dt
        speed[k], accel[k], dist[k], slope[k], heading[k], height[k] = v, a, d, s, h, h_now
        pedal_a[k], pedal_b[k] = a_p, b_p
        saturated[k] = (a_p >= 1.0 and target[k] > v + 0.1) or (b_p >= 1.0 and target[k] < v - 0.1)
        step = v * dt + 0.5 * a * dt * dt
        d += step
        h_now += step * s / math.sqrt(1.0 + s * s)  # dh = sin α · ds: the road the car drove
        v = v_next
    saturated |= target > limits.top_speed_mps

    if route is not None:
        _elev, _hdg, lat, lon = route.at(dist)
        elevation = height  # consistent with the slope the car felt (the route's smoothed profile)
        lat, lon = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
    else:
        elevation = np.zeros(n)
        lat = START_LAT + dist / 111_320.0
        lon = np.full(n, START_LON)
    pressure = pressure_at_altitude(elevation, temp_k, pressure_sea_level_pa)
    rho = air_density(pressure, temp_k)
    # the force at a sample instant: the mean of the steps before and after it (the trajectory is
    # piecewise linear in speed), so a centered derivative of the recorded speed recovers it
    accel_at_sample = accel.copy()
    accel_at_sample[1:] = 0.5 * (accel[1:] + accel[:-1])
    inputs = RideInputs(
        t_s=t, speed=speed, accel=accel_at_sample, slope=slope, crew_mass_kg=crew,
        heading=np.mod(heading, 2 * math.pi) if route is not None else None,
        ambient_temp_k=np.full(n, temp_k), air_density=rho, soc0=soc0,
        battery_temp_k=None if pack_k is None else np.full(n, pack_k),
    )
    evaluation = model.evaluate(inputs)
    notes = list(getattr(cycle, "notes", []) or [])
    return SimResult(
        t_s=t, target_speed=target, speed=speed, accel=accel, distance=dist, slope=slope, elevation=elevation,
        heading=np.mod(heading, 2 * math.pi), lat=lat, lon=lon, accel_pedal=pedal_a, brake_pedal=pedal_b,
        saturated=saturated, inputs=inputs, evaluation=evaluation, ambient_temp_c=ambient_temp_c,
        crew_mass_kg=crew, notes=notes, battery_temp_c=battery_temp_c,
    )


def telemetry_columns(sim: SimResult, pressure_sea_level_pa: float = 101325.0) -> dict[str, np.ndarray]:
    """The true signals of a simulated ride in telemetry CSV columns (contract §1)."""
    ev = sim.evaluation
    temp_k = sim.ambient_temp_c + ZERO_C_K
    n = sim.t_s.size
    columns = {
        "t_s": sim.t_s,
        "speed_mps": sim.speed,
        "battery_voltage_v": ev.voltage,
        "battery_current_a": ev.current,
        "soc_pct": 100.0 * ev.soc,
        "pressure_pa": pressure_at_altitude(sim.elevation, temp_k, pressure_sea_level_pa),
        "ambient_temp_c": np.full(n, sim.ambient_temp_c),
        "lat_deg": sim.lat,
        "lon_deg": sim.lon,
        "gnss_alt_m": sim.elevation.copy(),
        "pdop": np.full(n, 1.8),
        "heading_deg": np.degrees(sim.heading) % 360.0,
        "elevation_m": sim.elevation,
        "accel_pedal": sim.accel_pedal,
        "brake_pedal": sim.brake_pedal,
    }
    if sim.battery_temp_c is not None:
        columns["battery_temp_c"] = np.full(n, float(sim.battery_temp_c))  # the ride.py extension column
    return columns


def coast_down(model: Model, v0: float, duration_s: float, dt: float = 0.01, crew_mass_kg: float | None = None,
               slope: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Speed over time with no traction and no brake (paper eq. 8-10), RK4 on the model's resistances.

    The coast-down test of paper 3.2: J·m·dv/dt = −(F_aero + F_grade + F_roll)."""
    crew = model.profile.vehicle["crew_mass_kg"] if crew_mass_kg is None else crew_mass_kg
    j = model.values["inertia"]["rotating_mass_factor"] if model.has("inertia") else 1.0
    rho = model.profile.vehicle["air_density_kg_m3"]
    st = RideState(speed=0.0, accel=0.0, slope=slope, air_density=rho)

    def dvdt(v: float) -> float:
        st.speed = v
        pt = model.point(st, crew, SCALAR)
        return -pt.wheel_force / (j * pt.mass_kg) if v > model.standstill else 0.0

    n = int(round(duration_s / dt)) + 1
    t = np.arange(n) * dt
    v = np.zeros(n)
    v[0] = v0
    for k in range(n - 1):
        x = v[k]
        k1 = dvdt(x)
        k2 = dvdt(max(0.0, x + 0.5 * dt * k1))
        k3 = dvdt(max(0.0, x + 0.5 * dt * k2))
        k4 = dvdt(max(0.0, x + dt * k3))
        v[k + 1] = max(0.0, x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
    return t, v
