"""What limits the trip-energy accuracy on the TUM BMW i3 trips: measurements the model does not use.

    .venv/bin/python bench/study_i3_limits.py            # ~1 min; tables on stdout, quoted in docs/real-data.md §6

Per trip, from the logs alone (no fit) and beside the bundled `bmw_i3` profile's energy error:
- road load measured by the motor: F = T_m·i/r − m·a_accelerometer − (J − 1)·m·dv/dt at steady speed
  (|dv/dt| < 0.3 m/s², motors driving), median per speed band. The accelerometer term takes out grade and
  inertia together (it reads dv/dt + g·sin α). A trip whose road load is lower than every other trip's at
  the same speeds is cheaper than any one model of all of them can say (wind, tyres, road surface).
- the drive-train loss the logs imply: battery − logged aux − T_m·ω_m over the trip, as a mean power.
- the accelerometer's altitude against the logged elevation: ∫(a − dv/dt)/g ds minus the elevation,
  fitted as a line over distance (its slope is the accelerometer's bias in m/km; the rest is what the
  coarse elevation profile misses).
The gear ratio and wheel radius are the profile's; the torque log is `Motor Torque [Nm]`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))

from study_real_data import data_dir  # noqa: E402

from biro_core.atmosphere import G0  # noqa: E402
from biro_core.importers import import_ride, read_table  # noqa: E402
from biro_core.model import Model  # noqa: E402
from biro_core.numerics import cumulative_trapezoid, integrate, smooth_derivative  # noqa: E402
from biro_core.profile import load_profile  # noqa: E402
from biro_core.residuals import energy_error_pct, terminal_power  # noqa: E402
from biro_core.ride import prepare_ride  # noqa: E402

sys.path.insert(0, str(ROOT / "tests" / "realdata"))
from i3_trips import SUMMER, WINTER  # noqa: E402

BANDS_KMH = ((30, 50), (50, 70), (70, 90), (90, 110), (110, 130))
MIN_BAND_S = 30.0  # a band's median is shown only with this much steady driving in it


def raw_column(path: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(time s, values) of one raw TUM column; unparsable cells dropped."""
    table = read_table(path, delimiter=";", encoding="latin-1")
    jt, jc = table.index("Time [s]"), table.index(name)
    t, v = [], []
    for row in table.rows:
        try:
            t.append(float(row[jt]))
            v.append(float(row[jc]))
        except (ValueError, IndexError):
            continue
    return np.array(t), np.array(v)


def trip_limits(trip: str, model: Model) -> dict[str, object]:
    path = data_dir() / f"{trip}.csv.gz"
    tel = import_ride(path, "tum-bmw-i3").telemetry
    ride = prepare_ride(tel, model.profile)
    t, v = ride.inputs.t_s, ride.inputs.speed
    t_raw, torque = raw_column(path, "Motor Torque [Nm]")
    torque = np.interp(t, t_raw - t_raw[0], torque)
    dm = model.values["drive_map"]
    ratio, radius = dm["gear_ratio"], model.profile.vehicle["wheel_radius_m"]
    mass = model.vehicle_mass + ride.inputs.crew_mass_kg
    j = model.values["inertia"]["rotating_mass_factor"]
    _, dvdt = smooth_derivative(t, v, 2.0)
    accel, _ = smooth_derivative(t, tel.column("accel_long_mps2"), 2.0)
    torque_s, _ = smooth_derivative(t, torque, 2.0)
    road_load = torque_s * ratio / radius - mass * accel - (j - 1.0) * mass * dvdt
    steady = (np.abs(dvdt) < 0.3) & (torque_s > 0)
    dt = ride.weights
    bands = []
    for lo, hi in BANDS_KMH:
        k = steady & (v * 3.6 >= lo) & (v * 3.6 < hi)
        bands.append(float(np.median(road_load[k])) if dt[k].sum() >= MIN_BAND_S else np.nan)
    aux = ride.inputs.aux_known_w if ride.inputs.aux_known_w is not None else np.zeros_like(t)
    mech = torque * v * ratio / radius
    loss_w = (integrate(ride.measured_power, t) - integrate(aux, t) - integrate(mech, t)) / (t[-1] - t[0])
    # the accelerometer's altitude against the logged elevation, over distance while moving
    d = ride.distance
    sin_a = np.where(v > 1.0, (accel - dvdt) / G0, 0.0)
    h_acc = cumulative_trapezoid(sin_a * v, t)
    elev = tel.column("elevation_m")
    rel = h_acc - (elev - elev[0])
    bias_m_per_km = float(np.polyfit(d / 1000.0, rel, 1)[0]) if d[-1] > 1000.0 else np.nan
    resid = rel - np.polyval(np.polyfit(d, rel, 1), d)
    err = energy_error_pct(ride, terminal_power(model, ride.inputs))
    return {"trip": trip, "error": err, "bands": bands, "loss_w": loss_w, "bias": bias_m_per_km,
            "missed_m": float(np.percentile(np.abs(resid), 95)), "T": float(np.nanmean(tel.column("ambient_temp_c")))}


def main() -> int:
    model = Model(load_profile("bmw_i3"))
    rows = [trip_limits(t, model) for t in SUMMER + WINTER]
    head = ["trip", "T °C", "energy error % (bmw_i3)"] + [f"road load N {lo}–{hi} km/h" for lo, hi in BANDS_KMH]
    head += ["drive-train loss kW (logs)", "accelerometer bias m/km", "hills the elevation misses m (p95)"]
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---" for _ in head) + "|")
    for r in rows:
        bands = ["—" if not np.isfinite(b) else f"{b:.0f}" for b in r["bands"]]
        print(f"| {r['trip']} | {r['T']:.1f} | {r['error']:+.1f} | " + " | ".join(bands)
              + f" | {r['loss_w'] / 1000:.2f} | {r['bias']:+.1f} | {r['missed_m']:.1f} |")
    summer = [r for r in rows if r["trip"] in SUMMER]
    for i, (lo, hi) in enumerate(BANDS_KMH):
        vals = {r["trip"]: r["bands"][i] for r in summer if np.isfinite(r["bands"][i])}
        if vals:
            low = min(vals, key=vals.get)
            print(f"summer road load {lo}–{hi} km/h: lowest {low} {vals[low]:.0f} N, others "
                  f"{min(v for k, v in vals.items() if k != low):.0f}–{max(vals.values()):.0f} N")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
