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

    nice -n 10 .venv/bin/python bench/study_i3_limits.py --battery [--work DIR] [--folds 5] [--skip-cv] [--only X]

`--battery` (issue 12.5, the winter gap, battery side; docs/roadload.md §3): the pack temperature
(`battery_temp_c`) against recuperation and R_i, ~10 min with the held-out folds:
1. `cold_regen_limit` (recuperated power at the motor shaft ≤ k·max(0, T_cell − T_0)), judged on the battery
   power as every candidate is: `biro fit TripB… --rank` over the winter trips and over all 27
   (`diagnose_rides`), `biro diagnose` per winter trip; then trip energy on held-out trips, k-fold by trip with the
   same folds and calibration path as bench/study_roadload.py's "after" (road load and cold factor from the
   training trips' torque log, J and the drive map re-fitted), with and without the effect;
2. `battery_resistance_temp` (R_i(T) = R_i·exp(B·(1/T − 1/T_ref))), which does not change the terminal power and
   is judged on the voltage (`fit.fit_resistance_temp`: 1-s current steps, ΔV = −ΔI·R_i(T)): constant R_i
   against R_i(T), ΔBIC, and leave-one-trip-out on the voltage steps, the terminal voltage and the SOC drop.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))

from study_real_data import data_dir, stats, table  # noqa: E402
from study_roadload import FREE_AFTER_COLD, SUMMER_MIN_C, convert, previous_model, road_values, torque_cold  # noqa: E402

from biro_core import roadload as rl  # noqa: E402
from biro_core.atmosphere import G0  # noqa: E402
from biro_core.diagnose import diagnose, diagnose_rides  # noqa: E402
from biro_core.fit import fit_profile, fit_resistance_temp, parse_free, voltage_steps  # noqa: E402
from biro_core.importers import import_ride, read_table  # noqa: E402
from biro_core.model import Model  # noqa: E402
from biro_core.numerics import cumulative_trapezoid, integrate, smooth_derivative  # noqa: E402
from biro_core.profile import load_profile  # noqa: E402
from biro_core.residuals import energy_error_pct, terminal_power  # noqa: E402
from biro_core.ride import load_ride, prepare_ride  # noqa: E402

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


REGEN = "cold_regen_limit"
RTEMP = "battery_resistance_temp"


def rank(rides, model: Model) -> None:
    winter = [(n, r) for n, r in rides if n in WINTER]
    for tag, group in (("winter trips", winter), ("all 27 trips", rides)):
        joint = diagnose_rides(group, model, names=[REGEN, "aux_load", "extra_mass"])
        table(f"1a. `biro fit … --rank` over the {tag} (profile bmw_i3)",
              ["candidate", "significant", "params", "ΔBIC", "held-out gain", "rides better held out",
               "median error, at the default start → fitted %", "reason"],
              [[c.effect, c.significant, ", ".join(f"{k}={v:.5g}" for k, v in c.params.items()), f"{c.delta_bic:.0f}",
                f"{100 * c.heldout_gain:.1f} %", f"{c.rides_improved_heldout}/{c.rides_judged}",
                f"{np.median(list(c.energy_error_pct_before.values())):+.1f} → "
                f"{np.median(list(c.energy_error_pct_after.values())):+.1f}", c.reason] for c in joint])
    rows = []
    for n, r in winter:
        d = diagnose(r, model)
        c = next(x for x in d.candidates if x.effect == REGEN)
        sig = [x.effect for x in d.candidates if x.significant]
        rows.append([n, f"{np.mean(r.inputs.battery_temp_k) - 273.15:.1f}", f"{d.energy_error_pct:+.1f}",
                     ", ".join(sig) or "—", f"{c.delta_bic:.0f}" if c.judged else "", f"{100 * c.cv_gain:.1f} %",
                     ", ".join(f"{k}={v:.4g}" for k, v in c.params.items()), c.reason])
    table("1b. `biro diagnose TripBxx.csv` per winter trip (profile bmw_i3): significant effects, and "
          "cold_regen_limit's own verdict", ["trip", "T bat °C", "energy error %", "significant", "ΔBIC (regen)",
                                             "held-out gain", "its fit", "reason"], rows)


def recuperation(rides, model: Model, with_limit: Model | None) -> None:
    """Recuperated energy at the motor shaft: log against the model with and without the limit."""
    gear, radius = rl.drive_geometry(model.profile)
    rows = []
    for n, r in rides:
        inp = r.inputs
        shaft = np.nan_to_num(r.telemetry.columns[rl.TORQUE_COLUMN]) * inp.speed * gear / radius
        log = integrate(np.minimum(shaft, 0.0), inp.t_s)
        cells = [n, f"{np.mean(inp.battery_temp_k) - 273.15:.1f}", f"{log / 3.6e6:.2f}"]
        for m in (model, with_limit):
            if m is None:
                continue
            mw = np.asarray(m.evaluate(inp).point.motor_force * inp.speed, dtype=float)
            cells.append(f"{integrate(np.minimum(mw, 0.0), inp.t_s) / log:.2f}" if log else "")
        rows.append(cells)
    table("1c. Recuperated at the motor shaft: log (kWh) and model / log", ["trip", "T bat °C", "log kWh",
          "bmw_i3 / log", "with cold_regen_limit / log"], rows)


def cross_validate(rides, loads, profile, folds: int, extra_free: list[str]):
    """k-fold by trip as study_roadload's 'after, cold factor too', with and without cold_regen_limit free."""
    names = [n for n, _ in rides]
    fold_of = {n: i % folds for i, n in enumerate(names)}
    base = previous_model(profile)
    after, limited, fitted = {}, {}, []
    for k in range(folds):
        train = [(n, r) for n, r in rides if fold_of[n] != k]
        test = [(n, r) for n, r in rides if fold_of[n] == k]
        summer = [loads[n] for n, _ in train if loads[n].ambient_c >= SUMMER_MIN_C]
        road = road_values(rl.fit_steady(summer, n_boot=0))
        m_c0 = base.with_effect("road_load", road).with_effect(
            "cold_road_load", {"per_kelvin": torque_cold(train, loads, road)})
        m_c = fit_profile(m_c0, train, parse_free(m_c0, FREE_AFTER_COLD)).model
        m_l0 = m_c0.with_effect(REGEN)
        f_l = fit_profile(m_l0, train, parse_free(m_l0, FREE_AFTER_COLD + extra_free))
        fitted.append(f_l.values[REGEN])
        for n, r in test:
            after[n] = energy_error_pct(r, terminal_power(m_c, r.inputs))
            limited[n] = energy_error_pct(r, terminal_power(f_l.model, r.inputs))
        print(f"  fold {k + 1}/{folds} done ({REGEN}: {f_l.values[REGEN]})", file=sys.stderr, flush=True)
    return after, limited, fitted


def resistance(rides, model: Model) -> None:
    """R_i against the cell temperature, on the voltage: pooled fit, ΔBIC, leave-one-trip-out."""
    steps = {n: voltage_steps(r) for n, r in rides}
    full = fit_resistance_temp(model, [steps[n] for n, _ in rides])
    print(f"\n2. R_i(T) on {full.n_steps} 1-s current steps of 27 trips (n_eff {full.n_eff:.0f}): constant R_i "
          f"{1000 * full.r_const_ohm:.1f} mΩ, RMS ΔV residual {full.rms_const_v:.3f} V; R_i(T): R_ref "
          f"{1000 * full.r_ref_ohm:.1f} ± {1000 * full.sigma_r_ref_ohm:.1f} mΩ at {full.ref_temp_k - 273.15:.0f} °C, "
          f"B {full.activation_k:.0f} ± {full.sigma_activation_k:.0f} K "
          f"(E_a {full.activation_k * 8.314e-3:.0f} kJ/mol), "
          f"RMS {full.rms_temp_v:.3f} V; ΔBIC {full.delta_bic:+.0f}")
    rows, d_const, d_temp, v_const, v_temp, s_const, s_temp = [], [], [], [], [], [], []
    for n, r in rides:
        train = [steps[m] for m, _ in rides if m != n]
        fit = fit_resistance_temp(model, train)
        test = steps[n]
        rc = fit.rms_on(test, temperature=False)
        rt = fit.rms_on(test, temperature=True)
        plain = model.without(RTEMP) if model.has(RTEMP) else model
        m_c = plain.with_effect("battery_resistance", {"r_i_ohm": fit.r_const_ohm})
        m_t = model.with_effect("battery_resistance", {"r_i_ohm": fit.r_ref_ohm}).with_effect(
            RTEMP, {"activation_k": fit.activation_k, "ref_temp_k": fit.ref_temp_k})
        inp = r.inputs
        meas_v = r.telemetry.column("battery_voltage_v")
        soc_meas = inp.soc_measured
        cells = [n, f"{np.mean(inp.battery_temp_k) - 273.15:.1f}", f"{1000 * rc:.0f}", f"{1000 * rt:.0f}"]
        vr, dsoc = [], []
        for m in (m_c, m_t):
            ev = m.evaluate(inp)
            vr.append(float(np.sqrt(np.sum(r.weights * (meas_v - ev.voltage) ** 2) / np.sum(r.weights))))
            dsoc.append(100 * ((ev.soc[-1] - ev.soc[0]) - (soc_meas[-1] - soc_meas[0])))
        cells += [f"{vr[0]:.2f}", f"{vr[1]:.2f}", f"{dsoc[0]:+.2f}", f"{dsoc[1]:+.2f}"]
        d_const.append(rc)
        d_temp.append(rt)
        v_const.append(vr[0])
        v_temp.append(vr[1])
        s_const.append(abs(dsoc[0]))
        s_temp.append(abs(dsoc[1]))
        rows.append(cells)
    table("2b. Leave-one-trip-out: each trip's voltage predicted by R_i fitted on the other 26 (constant against "
          "R_i(T)); RMS of the 1-s voltage steps (mV), RMS terminal voltage of `Model.evaluate` (V, SOC by eq. 7 "
          "from the car's first SOC), and the SOC drop's error, model − car (points)",
          ["trip", "T bat °C", "ΔV steps const mV", "ΔV steps R(T) mV", "V const V", "V R(T) V", "ΔSOC const",
           "ΔSOC R(T)"], rows)
    for tag, a, b in (("1-s voltage steps RMS V", d_const, d_temp), ("terminal voltage RMS V", v_const, v_temp),
                      ("|ΔSOC error| points", s_const, s_temp)):
        a, b = np.array(a), np.array(b)
        w = np.array([n in WINTER for n, _ in rides])
        print(f"held out, {tag}: constant median {np.median(a):.3g} (winter {np.median(a[w]):.3g}), R(T) median "
              f"{np.median(b):.3g} (winter {np.median(b[w]):.3g}); R(T) better on {int(np.sum(b < a))}/{a.size} trips")


def battery_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description="the cell temperature against R_i and recuperation")
    ap.add_argument("--battery", action="store_true")
    ap.add_argument("--work", default="/tmp/biro-roadload", help="folder for the converted trips")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--skip-cv", action="store_true", help="no held-out trip energy (the slow part)")
    ap.add_argument("--only", choices=["regen", "resistance"], default=None)
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    convert(work)
    profile = load_profile("bmw_i3")
    rides = [(t, prepare_ride(load_ride(work / f"{t}.csv"), profile)) for t in SUMMER + WINTER]
    model = Model(profile)
    if args.only != "resistance":
        rank(rides, model)
        f = fit_profile(model.with_effect(REGEN), rides, parse_free(model.with_effect(REGEN), [REGEN]))
        print(f"\n{REGEN} fitted alone on all 27 (rest of bmw_i3 fixed): {f.values[REGEN]}, at bound {f.at_bound}; "
              f"in-sample {stats(x.energy_error_pct_before for x in f.rides)} → "
              f"{stats(x.energy_error_pct_after for x in f.rides)}")
        recuperation(rides, model, f.model)
        if not args.skip_cv:
            loads = {n: rl.steady_load(r, profile, n) for n, r in rides}
            after, limited, fitted = cross_validate(rides, loads, profile, args.folds, [REGEN])
            table(f"1d. Trip energy error on held-out trips ({args.folds}-fold by trip, the folds of "
                  "study_roadload.py)", ["trip", "T bat °C", "bmw_i3 structure %", f"+ {REGEN} %"],
                  [[n, f"{np.mean(r.inputs.battery_temp_k) - 273.15:.1f}", f"{after[n]:+.1f}", f"{limited[n]:+.1f}"]
                   for n, r in rides])
            for tag, errs in (("bmw_i3 structure", after), (f"+ {REGEN}", limited)):
                print(f"{tag}: all {stats(errs.values())}; winter {stats(errs[n] for n in WINTER)}; "
                      f"summer {stats(errs[n] for n in SUMMER)}")
            print("fold values: " + "; ".join(", ".join(f"{k}={v:.4g}" for k, v in d.items()) for d in fitted))
    if args.only != "regen":
        resistance(rides, model)
    print(f"\ntotal {time.time() - t0:.0f} s", file=sys.stderr)
    return 0


def main() -> int:
    if "--battery" in sys.argv[1:]:
        return battery_main(sys.argv[1:])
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
