"""A recorded ride as the model needs it: open any RIDE, derive acceleration, slope, heading, density.

Every offline command (diagnose, fit, elevation, export checks) and the live dynamics node prepare
a ride through these functions, so they agree on the numbers.

Derived signals, and why:
- acceleration: local 4th-order fit of the speed over ±1 s (`numerics.smooth_derivative`); a
  plain difference of quantized CAN speed would turn 0.01 km/h steps into spikes.
- slope (rise/run, positive uphill): a fused `slope` column (`biro elevation`, the elevation node)
  as given; else, when the ride logs a longitudinal accelerometer (`accel_long_mps2`), from the
  elevation fusion of it with every other source (the `biro.slope_fusion` plugin, i.e.
  biro_elevation.fusion.fuse_ride, smoothed; `elevation_m` enters as an outside profile): the
  accelerometer sees the short hills a coarse profile misses; else from `elevation_m` (an outside
  profile, e.g. the simulator's road or a DEM) as the least-squares gradient over a 20 m window
  along travelled distance; else from the fusion of the barometer and GNSS altitude; else 0 and
  grade cannot be judged.
- heading (0 = north, clockwise): `heading_deg`, else the GNSS track's bearing; else unknown.
- air density: from pressure and temperature when both are logged.
- cell temperature: `battery_temp_c` (°C, the pack's; a project extension column, written by the TUM importer)
  -> `battery_temp_k`; readings outside −40 … 80 °C are a sensor's garbage and count as missing. Absent, the
  battery-temperature effects (battery_resistance_temp, cold_regen_limit) are inactive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from biro_core import plugins
from biro_core.atmosphere import ZERO_C_K, air_density, pressure_at_altitude
from biro_core.errors import BiroInputError
from biro_core.geo import EARTH_RADIUS_M
from biro_core.model import RideInputs
from biro_core.numerics import cumulative_trapezoid, sample_weights, smooth_derivative
from biro_core.profile import Profile
from biro_core.readers import load_ride as load_ride  # every command opens a RIDE from here
from biro_core.route import _smoothed_slope
from biro_core.telemetry import Telemetry

SPEED_WINDOW_S = 2.0
SLOPE_WINDOW_M = 20.0
MIN_DURATION_S = 60.0
MIN_DISTANCE_M = 200.0
BATTERY_TEMP_COLUMN = "battery_temp_c"  # °C, the pack's (cell) temperature
BATTERY_TEMP_RANGE_C = (-40.0, 80.0)  # what a Li-ion pack's sensor can read; beyond it, garbage


@dataclass
class PreparedRide:
    """Model inputs, the measured battery power and what the ride lets us judge."""

    telemetry: Telemetry
    inputs: RideInputs
    measured_power: np.ndarray  # V·I at the terminals, W, positive discharging
    weights: np.ndarray  # trapezoid weights (s) per sample
    distance: np.ndarray  # m along travel
    available: set[str] = field(default_factory=set)  # slope, heading, ambient_temp, soc, aux_known, battery_temp
    notes: list[str] = field(default_factory=list)
    slope_source: str = "none"

    @property
    def duration_s(self) -> float:
        return float(self.inputs.t_s[-1] - self.inputs.t_s[0])

    @property
    def measured_energy_j(self) -> float:
        return float(np.sum(self.weights * self.measured_power))


def heading_from_track(lat: np.ndarray, lon: np.ndarray, speed: np.ndarray, min_step_m: float = 2.0) -> np.ndarray:
    """Bearing of the GNSS track (rad, 0 = north, clockwise), held while the car stands or fixes repeat."""
    n = lat.size
    out = np.full(n, np.nan)
    ok = np.isfinite(lat) & np.isfinite(lon)
    idx = np.flatnonzero(ok)
    if idx.size < 2:
        return out
    la, lo = np.radians(lat[idx]), np.radians(lon[idx])
    # keep fixes that moved at least min_step_m from the last kept one
    keep = [0]
    for k in range(1, idx.size):
        j = keep[-1]
        dn = (la[k] - la[j]) * EARTH_RADIUS_M
        de = (lo[k] - lo[j]) * EARTH_RADIUS_M * math.cos(la[j])
        if dn * dn + de * de >= min_step_m * min_step_m:
            keep.append(k)
    if len(keep) < 2:
        return out
    kk = np.array(keep)
    dn = np.diff(la[kk]) * EARTH_RADIUS_M
    de = np.diff(lo[kk]) * EARTH_RADIUS_M * np.cos(la[kk][:-1])
    bearing = np.mod(np.arctan2(de, dn), 2 * math.pi)
    mid = idx[kk[:-1]] + 0.5 * (idx[kk[1:]] - idx[kk[:-1]])
    unwrapped = np.unwrap(bearing)
    out = np.mod(np.interp(np.arange(n), mid, unwrapped), 2 * math.pi)
    return out


def prepare_ride(tel: Telemetry, profile: Profile, strict_length: bool = False) -> PreparedRide:
    """Build model inputs from a telemetry ride; say what is missing and what therefore cannot be judged."""
    cols = tel.columns
    t = np.asarray(cols["t_s"], dtype=float)
    if t.size < 10:
        raise BiroInputError(f"{tel.source or 'ride'}: only {t.size} usable samples; a ride needs at least 10")
    raw_v = np.asarray(cols["speed_mps"], dtype=float)
    volt = np.asarray(cols["battery_voltage_v"], dtype=float)
    amp = np.asarray(cols["battery_current_a"], dtype=float)
    good = np.isfinite(t) & np.isfinite(raw_v) & np.isfinite(volt) & np.isfinite(amp)
    notes: list[str] = []
    if not good.all():
        notes.append(f"{int((~good).sum())} samples without speed, voltage or current left out")
        tel = tel.select(good)
        cols = tel.columns
        t, raw_v = cols["t_s"], cols["speed_mps"]
        volt, amp = cols["battery_voltage_v"], cols["battery_current_a"]
    if t.size < 10:
        raise BiroInputError(f"{tel.source or 'ride'}: fewer than 10 samples with speed, voltage and current")
    speed, accel = smooth_derivative(t, raw_v, SPEED_WINDOW_S)
    speed = np.maximum(speed, 0.0)
    distance = cumulative_trapezoid(speed, t)
    available: set[str] = set()

    def col(name: str) -> np.ndarray | None:
        if tel.has(name):
            arr = np.asarray(cols[name], dtype=float)
            if np.isfinite(arr).any():
                idx = np.flatnonzero(np.isfinite(arr))
                return np.interp(np.arange(arr.size), idx, arr[idx])  # hold/interpolate gaps
        return None

    temp_c = col("ambient_temp_c")
    pressure = col("pressure_pa")
    slope = np.zeros_like(t)
    slope_source = "none"
    elevation = col("elevation_m")
    fused = col("slope")  # `biro elevation` / the elevation node: the fused slope, used as given
    span = float(distance[-1] - distance[0])
    sensors = [c for c in ("pressure_pa", "gnss_alt_m", "accel_long_mps2") if col(c) is not None]
    if span > 5.0 and fused is not None:
        slope = np.clip(fused, -0.4, 0.4)
        slope_source = "slope"
    elif span > 5.0 and elevation is not None and "accel_long_mps2" not in sensors:
        slope = _slope_along(distance, elevation, SLOPE_WINDOW_M)
        slope_source = "elevation_m"
    elif span > 5.0 and sensors:
        # the elevation fusion (barometer, GNSS altitude gated by pDOP, the accelerometer's slope,
        # elevation_m as an outside profile; biro_elevation's, found as a plugin), smoothed
        fuse = plugins.first(plugins.SLOPE_FUSION_GROUP)
        fused_ride = None if fuse is None else fuse({k: np.asarray(v) for k, v in cols.items()}, dem=None, smooth=True)
        if fused_ride is None:
            notes.append(f"no slope fusion installed (entry points {plugins.SLOPE_FUSION_GROUP}): "
                         f"{', '.join(sensors)} not used for the slope")
        elif fused_ride.sources and np.isfinite(fused_ride.slope).any():
            slope = np.nan_to_num(np.clip(fused_ride.slope, -0.4, 0.4))
            slope_source = "fused " + "+".join(fused_ride.sources)
            notes += [f"elevation: {w}" for w in fused_ride.warnings[:3]]
    if slope_source == "none":
        notes.append("no slope, elevation_m, pressure_pa or GNSS altitude: road taken as flat, grade cannot be judged")
    else:
        available.add("slope")
        climb = float(np.sum(np.abs(np.diff(_profile_of(distance, slope)))))
        if climb < 2.0:
            notes.append(f"the ride is nearly flat ({climb:.1f} m of climb and descent): grade is hard to judge")
            available.discard("slope")
    heading = _circular_fill(cols["heading_deg"]) if tel.has("heading_deg") else None
    if heading is not None:
        available.add("heading")
    else:
        lat, lon = col("lat_deg"), col("lon_deg")
        if lat is not None and lon is not None:
            heading = heading_from_track(lat, lon, speed)
            if np.isfinite(heading).any():
                idx = np.flatnonzero(np.isfinite(heading))
                heading = np.interp(np.arange(heading.size), idx, heading[idx])
                available.add("heading")
            else:
                heading = None
        if heading is None:
            notes.append("no heading_deg or GNSS track: wind is judged as a pure headwind")
    temp_k = None
    if temp_c is not None:
        temp_k = temp_c + ZERO_C_K
        available.add("ambient_temp")
    else:
        notes.append("no ambient_temp_c: cold_road_load cannot be judged, air density from the profile")
    rho = None
    if pressure is not None and temp_k is not None:
        rho = air_density(pressure, temp_k)
    elif temp_k is not None:
        # no barometer: the standard atmosphere's pressure at the logged elevation (sea level when none);
        # a car at 500 m and 30 °C meets 9 % less air than the coast-down's 1.2 kg/m³
        h = elevation if elevation is not None else np.zeros_like(t)
        rho = air_density(pressure_at_altitude(np.clip(h, -500.0, 9000.0), temp_k), temp_k)
        notes.append("no pressure_pa: air density from the ambient temperature and the standard pressure at "
                     + ("elevation_m" if elevation is not None else "sea level"))
    soc = col("soc_pct")
    if soc is not None:
        available.add("soc")
        soc = soc / 100.0
    aux = col("aux_power_w")
    if aux is not None:
        available.add("aux_known")
    battery_temp_k = None
    if tel.has(BATTERY_TEMP_COLUMN):
        raw = np.asarray(cols[BATTERY_TEMP_COLUMN], dtype=float)
        raw = np.where((raw >= BATTERY_TEMP_RANGE_C[0]) & (raw <= BATTERY_TEMP_RANGE_C[1]), raw, np.nan)
        if np.isfinite(raw).any():
            idx = np.flatnonzero(np.isfinite(raw))
            battery_temp_k = np.interp(np.arange(raw.size), idx, raw[idx]) + ZERO_C_K
            available.add("battery_temp")
    duration = float(t[-1] - t[0])
    if duration < MIN_DURATION_S or span < MIN_DISTANCE_M:
        msg = (
            f"the ride is too short to tell effects apart ({duration:.0f} s, {span:.0f} m; "
            f"at least {MIN_DURATION_S:.0f} s and {MIN_DISTANCE_M:.0f} m needed)"
        )
        if strict_length:
            raise BiroInputError(msg)
        notes.append(msg)
    inputs = RideInputs(
        t_s=t,
        speed=speed,
        accel=accel,
        slope=slope,
        crew_mass_kg=tel.crew_mass_kg,
        heading=heading,
        ambient_temp_k=temp_k,
        air_density=rho,
        soc_measured=soc,
        aux_known_w=aux,
        battery_temp_k=battery_temp_k,
    )
    return PreparedRide(
        telemetry=tel,
        inputs=inputs,
        measured_power=volt * amp,
        weights=sample_weights(t),
        distance=distance,
        available=available,
        notes=notes,
        slope_source=slope_source,
    )


def _circular_fill(heading_deg: np.ndarray) -> np.ndarray | None:
    """Heading in rad with gaps filled through the unit circle (355° → 5° passes north, not south)."""
    h = np.asarray(heading_deg, dtype=float)
    idx = np.flatnonzero(np.isfinite(h))
    if idx.size == 0:
        return None
    rad = np.radians(h[idx])
    x = np.interp(np.arange(h.size), idx, np.cos(rad))
    y = np.interp(np.arange(h.size), idx, np.sin(rad))
    return np.mod(np.arctan2(y, x), 2 * math.pi)


def _slope_along(distance: np.ndarray, height: np.ndarray, window_m: float) -> np.ndarray:
    """Slope at each sample from a height profile over distance (standstill samples share a slope)."""
    d_unique, first = np.unique(distance, return_index=True)
    if d_unique.size < 3:
        return np.zeros_like(distance)
    # average the heights recorded at the same distance (a standing car logs many)
    sums = np.zeros(d_unique.size)
    counts = np.zeros(d_unique.size)
    pos = np.searchsorted(d_unique, distance)
    np.add.at(sums, pos, height)
    np.add.at(counts, pos, 1.0)
    slope_u = _smoothed_slope(d_unique, sums / counts, window_m)
    return np.clip(np.interp(distance, d_unique, slope_u), -0.4, 0.4)


def _profile_of(distance: np.ndarray, slope: np.ndarray) -> np.ndarray:
    return cumulative_trapezoid(slope, distance) if distance.size > 1 else np.zeros_like(distance)
