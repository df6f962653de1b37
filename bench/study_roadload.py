"""Road load of the BMW i3 from the real TUM trips against Argonne's dynamometer targets, and the winter gap.

    .venv/bin/python bench/study_roadload.py [--work DIR] [--folds 5] [--skip-cv]     # ~5-8 min on 2 loaded cores

1. the motor-torque log at steady speed (`biro_core.roadload`): f0, f1, f2 with bootstrap-by-trip σ, all
   trips, summer (≥ 18 °C: no cold_road_load acts) and winter, and the whole road load at 30-120 km/h;
2. the battery power (`biro fit`, `biro_core.fit.fit_profile`): road_load f0, f2 fitted with the drive map,
   J and cold_road_load over the 27 trips; σ by the jackknife over the folds of step 3;
3. trip energy on held-out trips, k-fold by trip: the bundled structure (f0, f1 Argonne's, f2 fitted) against
   the road load of step 1 fixed (fitted on the training folds' summer trips only) with the rest re-fitted, and
   with cold_road_load's per_kelvin from the torque log too (`roadload.cold_factor`);
4. the winter gap: per winter trip the motor-shaft energy from the torque log against the model's, and
   `biro fit --rank` (`diagnose_rides`) over the winter trips with the profile of step 3's "after".

Reference (README of ../shared/data): Argonne A = 105.0 N, B = 6.600 N/(m/s), C = 0.2604 N/(m/s)² at 1443 kg.
Prints markdown tables; docs/roadload.md quotes them.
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
sys.path.insert(0, str(ROOT / "tests" / "realdata"))

from i3_trips import SUMMER, WINTER  # noqa: E402
from study_real_data import data_dir, stats, table  # noqa: E402

from biro_core import roadload as rl  # noqa: E402
from biro_core.diagnose import diagnose, diagnose_rides  # noqa: E402
from biro_core.fit import fit_profile, parse_free  # noqa: E402
from biro_core.importers import import_ride  # noqa: E402
from biro_core.model import Model  # noqa: E402
from biro_core.numerics import integrate  # noqa: E402
from biro_core.profile import load_profile  # noqa: E402
from biro_core.residuals import energy_error_pct, terminal_power  # noqa: E402
from biro_core.ride import load_ride, prepare_ride  # noqa: E402
from biro_core.telemetry import write_telemetry  # noqa: E402

ARGONNE = {"f0_n": 105.0, "f1_n_s_per_m": 6.6, "f2_n_s2_per_m2": 0.2604}
ARGONNE_KG = 1443.0
SPEEDS_KMH = (30, 60, 90, 120)
SUMMER_MIN_C = 18.0  # warmest-season trips: cold_road_load (below 20 °C) adds < 3 % there
FREE_BEFORE = ["inertia.rotating_mass_factor", "road_load.f2_n_s2_per_m2", "drive_map", "cold_road_load"]
FREE_AFTER = ["inertia.rotating_mass_factor", "drive_map", "cold_road_load"]
FREE_AFTER_COLD = ["inertia.rotating_mass_factor", "drive_map"]  # road load and its cold factor from the torque
FREE_BATTERY = ["inertia.rotating_mass_factor", "road_load.f0_n", "road_load.f2_n_s2_per_m2", "drive_map",
                "cold_road_load"]


# the bundled bmw_i3 values before issue 12 (commit e04c42c; bench/study_real_data.py): the "before" of step 3 and
# the start of every calibration here, so the study gives the same numbers after the profile took its result
PREVIOUS = {
    "inertia": {"rotating_mass_factor": 1.230671},
    "road_load": {"f0_n": 105.0, "f1_n_s_per_m": 6.6, "f2_n_s2_per_m2": 0.179368},
    "drive_map": {"gear_ratio": 9.665, "c0_w": 313.532792, "c1_w_s_per_rad": 0.0, "c2_w_per_nm2": 0.138842,
                  "k_power": 0.062581, "idle_power_w": 588.341787},
    "cold_road_load": {"per_kelvin": 0.014808},
}


def previous_model(profile) -> Model:
    model = Model(profile)
    for name, values in PREVIOUS.items():
        model = model.with_effect(name, values)
    return model


def convert(work: Path) -> None:
    for trip in SUMMER + WINTER:
        out = work / f"{trip}.csv"
        if not out.exists():
            write_telemetry(out, import_ride(data_dir() / f"{trip}.csv.gz", "tum-bmw-i3").telemetry)


def fmt(x: float, s: float, nd: int) -> str:
    return f"{x:.{nd}f} ± {s:.{nd}f}"


def torque_fits(loads: dict[str, rl.SteadyLoad]) -> dict[str, rl.RoadLoadFit]:
    groups = {"all 27": SUMMER + WINTER, "summer (A, 18-31 °C)": SUMMER, "winter (B, 3-9 °C)": WINTER}
    fits = {}
    rows = []
    for tag, trips in groups.items():
        f = rl.fit_steady([loads[t] for t in trips], n_boot=200)
        fits[tag] = f
        c, sb, sl = f.coeffs, f.sigma_boot, f.sigma_ls
        force = f.force_n(np.array(SPEEDS_KMH) / 3.6)
        fs = f.force_sigma_n(np.array(SPEEDS_KMH) / 3.6)
        rows.append([tag, f"{f.seconds / 3600:.1f} h", fmt(c["f0_n"], sb["f0_n"], 0),
                     fmt(c["f1_n_s_per_m"], sb["f1_n_s_per_m"], 1), fmt(c["f2_n_s2_per_m2"], sb["f2_n_s2_per_m2"], 3),
                     f"{f.corr_boot[0, 1]:+.2f} / {f.corr_boot[1, 2]:+.2f}",
                     f"{sl['f0_n']:.0f} / {sl['f1_n_s_per_m']:.1f} / {sl['f2_n_s2_per_m2']:.3f}"]
                    + [f"{F:.0f} ± {s:.0f}" for F, s in zip(force, fs)])
    ref = rl.basis(np.array(SPEEDS_KMH) / 3.6) @ np.array([ARGONNE[c] for c in rl.COEFFS])
    rows.append(["Argonne (dynamometer target, 1443 kg)", "", "105.0", "6.600", "0.2604", "", ""]
                + [f"{F:.0f}" for F in ref])
    table("1. Road load from the motor-torque log at steady speed (σ: bootstrap by trip, 200 draws)",
          ["trips", "steady", "f0 N", "f1 N·s/m", "f2 N·s²/m²", "corr f0-f1 / f1-f2", "σ least squares"]
          + [f"F({v} km/h) N" for v in SPEEDS_KMH], rows)
    gap_rows = []
    for tag, f in fits.items():
        force = f.force_n(np.array(SPEEDS_KMH) / 3.6)
        fs = f.force_sigma_n(np.array(SPEEDS_KMH) / 3.6)
        gap_rows.append([tag] + [f"{100 * (F / r - 1):+.0f} % ({(F - r) / s:+.1f}σ)"
                                 for F, r, s in zip(force, ref, fs)])
    table("1b. Ours against Argonne's whole road load, (ours − Argonne)/Argonne and in units of our σ", ["trips"]
          + [f"{v} km/h" for v in SPEEDS_KMH], gap_rows)
    s, w = fits["summer (A, 18-31 °C)"], fits["winter (B, 3-9 °C)"]
    ratio = w.force_n(np.array(SPEEDS_KMH) / 3.6) / s.force_n(np.array(SPEEDS_KMH) / 3.6)
    t_s = np.mean([loads[t].ambient_c for t in SUMMER])
    t_w = np.mean([loads[t].ambient_c for t in WINTER])
    print(f"\nwinter / summer road load at {SPEEDS_KMH} km/h: " + ", ".join(f"{r:.2f}" for r in ratio)
          + f"; mean ambient {t_w:.1f} vs {t_s:.1f} °C: {100 * (np.mean(ratio) - 1) / (20.0 - t_w):.2f} %/K below 20 °C"
          + " (the profile's cold_road_load: "
          + f"{100 * PREVIOUS['cold_road_load']['per_kelvin']:.2f} %/K before issue 12)")
    f0_1443 = rl.at_mass(s.coeffs["f0_n"], s.mass_kg, ARGONNE_KG)
    print(f"f0 at Argonne's 1443 kg (rolling part ∝ mass): summer {f0_1443:.0f}"
          f" N (ours at {s.mass_kg:.0f} kg: {s.coeffs['f0_n']:.0f} N)")
    return fits


def road_values(fit: rl.RoadLoadFit) -> dict[str, float]:
    return {c: fit.value(c) for c in rl.COEFFS}


def cross_validate(rides, loads, profile, folds: int):
    """k-fold by trip: before (bundled structure) vs after (torque road load fixed), and the battery-fit path."""
    names = [n for n, _ in rides]
    fold_of = {n: i % folds for i, n in enumerate(names)}
    base = previous_model(profile)
    before, after, after_cold, battery, f_battery = {}, {}, {}, {}, []
    for k in range(folds):
        train = [(n, r) for n, r in rides if fold_of[n] != k]
        test = [(n, r) for n, r in rides if fold_of[n] == k]
        m_b = fit_profile(base, train, parse_free(base, FREE_BEFORE)).model
        summer = [loads[n] for n, _ in train if loads[n].ambient_c >= SUMMER_MIN_C]
        road = road_values(rl.fit_steady(summer, n_boot=0))
        m_a0 = base.with_effect("road_load", road)
        m_a = fit_profile(m_a0, train, parse_free(m_a0, FREE_AFTER)).model
        m_c0 = m_a0.with_effect("cold_road_load", {"per_kelvin": torque_cold(train, loads, road)})
        m_c = fit_profile(m_c0, train, parse_free(m_c0, FREE_AFTER_COLD)).model
        fb = fit_profile(base, train, parse_free(base, FREE_BATTERY))
        f_battery.append(fb.values["road_load"])
        for n, r in test:
            before[n] = energy_error_pct(r, terminal_power(m_b, r.inputs))
            after[n] = energy_error_pct(r, terminal_power(m_a, r.inputs))
            after_cold[n] = energy_error_pct(r, terminal_power(m_c, r.inputs))
            battery[n] = energy_error_pct(r, terminal_power(fb.model, r.inputs))
        print(f"  fold {k + 1}/{folds} done", file=sys.stderr)
    return before, after, after_cold, battery, f_battery


def torque_cold(train, loads, road: dict[str, float]) -> float:
    """cold_road_load's per_kelvin from the torque log of the training trips (roadload.cold_factor)."""
    warm = rl.fit_steady([loads[n] for n, _ in train if loads[n].ambient_c >= SUMMER_MIN_C], n_boot=0)
    return rl.cold_factor([loads[n] for n, _ in train], warm, n_boot=0).per_kelvin


def jackknife(values: list[dict[str, float]], key: str) -> float:
    x = np.array([v[key] for v in values])
    n = x.size
    return float(np.sqrt((n - 1) / n * np.sum((x - x.mean()) ** 2)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/biro-roadload", help="folder for the converted trips")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--skip-cv", action="store_true", help="only the torque fits and the winter decomposition")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    convert(work)
    profile = load_profile("bmw_i3")
    rides = [(t, prepare_ride(load_ride(work / f"{t}.csv"), profile)) for t in SUMMER + WINTER]
    loads = {n: rl.steady_load(r, profile, n) for n, r in rides}
    fits = torque_fits(loads)

    base = previous_model(profile)
    if not args.skip_cv:
        full = fit_profile(base, rides, parse_free(base, FREE_BATTERY))
        before, after, after_cold, battery, f_battery = cross_validate(rides, loads, profile, args.folds)
        rb = full.values["road_load"]
        mass = profile.vehicle["mass_kg"] + profile.vehicle["crew_mass_kg"]
        table("2. Road load from the battery power (`biro fit … --free road_load.f0_n --free road_load.f2_n_s2_per_m2 "
              "--free drive_map --free inertia.rotating_mass_factor --free cold_road_load`), σ: jackknife over "
              f"{args.folds} folds by trip",
              ["path", "f0 N", "f2 N·s²/m²", "C_r = f0/(m·g)", "C_a = 2·f2/(ρ·A)", "drive_map c0 W"],
              [["battery power, 27 trips", fmt(rb["f0_n"], jackknife(f_battery, "f0_n"), 0),
                fmt(rb["f2_n_s2_per_m2"], jackknife(f_battery, "f2_n_s2_per_m2"), 3),
                f"{rb['f0_n'] / (mass * 9.81):.4f}",
                f"{2 * rb['f2_n_s2_per_m2'] / (1.2 * profile.effect_values('aero')['frontal_area_m2']):.3f}",
                f"{full.values['drive_map']['c0_w']:.0f}"],
               ["torque log, summer", fmt(fits["summer (A, 18-31 °C)"].coeffs["f0_n"],
                                          fits["summer (A, 18-31 °C)"].sigma_boot["f0_n"], 0),
                fmt(fits["summer (A, 18-31 °C)"].coeffs["f2_n_s2_per_m2"],
                    fits["summer (A, 18-31 °C)"].sigma_boot["f2_n_s2_per_m2"], 3), "", "", ""],
               ["Argonne", "105.0", "0.2604", f"{105.0 / (ARGONNE_KG * 9.81):.4f}",
                f"{2 * 0.2604 / (1.2 * profile.effect_values('aero')['frontal_area_m2']):.3f}", ""]])
        rows = [[n, f"{before[n]:+.1f}", f"{after[n]:+.1f}", f"{after_cold[n]:+.1f}", f"{battery[n]:+.1f}"]
                for n in before]
        table(f"3. Trip energy error on held-out trips ({args.folds}-fold by trip)",
              ["trip", "before: bundled structure %", "after: torque road load fixed %",
               "after: torque road load and cold factor fixed %", "battery-fit f0, f2 %"], rows)
        for tag, errs in (("before", before), ("after", after), ("after, cold factor too", after_cold),
                          ("battery-fit f0, f2", battery)):
            win = [errs[n] for n in WINTER]
            print(f"{tag}: all {stats(errs.values())}; winter {stats(win)}")
    # the final 'after' profile on all trips (the one written into bmw_i3.yaml) and the winter gap
    summer_all = [loads[n] for n, _ in rides if loads[n].ambient_c >= SUMMER_MIN_C]
    road = road_values(rl.fit_steady(summer_all, n_boot=0))
    m_a0 = base.with_effect("road_load", road)
    fin = fit_profile(m_a0, rides, parse_free(m_a0, FREE_AFTER))
    warm = rl.fit_steady(summer_all, n_boot=200)
    cold = rl.cold_factor(list(loads.values()), warm)
    print(f"\ncold_road_load from the torque log: per_kelvin {cold.per_kelvin:.4f} ± {cold.sigma:.4f} 1/K "
          f"(bootstrap by trip; the battery fit before issue 12: {PREVIOUS['cold_road_load']['per_kelvin']:.4f})")
    m_c0 = m_a0.with_effect("cold_road_load", {"per_kelvin": cold.per_kelvin})
    fin_c = fit_profile(m_c0, rides, parse_free(m_c0, FREE_AFTER_COLD))
    print("after, cold factor too, calibrated on all 27: "
          + "; ".join(f"{e}: " + ", ".join(f"{k}={v:.6g}" for k, v in d.items()) for e, d in fin_c.values.items())
          + f"; at bound: {fin_c.at_bound}; in-sample: {stats(r.energy_error_pct_after for r in fin_c.rides)} "
          f"(the profile before: {stats(r.energy_error_pct_before for r in fin_c.rides)})")
    print("\nafter, calibrated on all 27: road_load " + ", ".join(f"{k}={v:.4g}" for k, v in road.items()) + "; "
          + "; ".join(f"{e}: " + ", ".join(f"{k}={v:.6g}" for k, v in d.items()) for e, d in fin.values.items())
          + f"; at bound: {fin.at_bound}")
    winter_gap(rides, loads, base, fin_c.model)
    print(f"\ntotal {time.time() - t0:.0f} s")
    return 0


def winter_gap(rides, loads, before: Model, after: Model) -> None:
    """Per winter trip: where the model's energy falls short, by the logs (motor shaft vs the rest), and the
    pack resistance the voltage shows against the battery temperature (all trips)."""
    rows = []
    gear, radius = rl.drive_geometry(before.profile)
    for n, r in rides:
        if n not in WINTER:
            continue
        inp, tel = r.inputs, r.telemetry
        shaft_w = np.nan_to_num(tel.columns[rl.TORQUE_COLUMN]) * inp.speed * gear / radius
        e_bat = integrate(r.measured_power, inp.t_s)
        aux = integrate(np.nan_to_num(inp.aux_known_w), inp.t_s) if inp.aux_known_w is not None else 0.0
        drive, regen = integrate(np.maximum(shaft_w, 0.0), inp.t_s), integrate(np.minimum(shaft_w, 0.0), inp.t_s)
        cells = [n, f"{loads[n].ambient_c:.1f}", f"{np.nanmean(tel.columns['battery_temp_c']):.1f}",
                 f"{e_bat / 3.6e6:.2f}", f"{drive / 3.6e6:.2f}", f"{regen / 3.6e6:.2f}",
                 f"{(e_bat - aux - drive - regen) / 3.6e6:.2f}"]
        for m in (before, after):
            ev = m.evaluate(inp)
            mw = np.asarray(ev.point.motor_force * inp.speed, dtype=float)
            d_m, r_m = integrate(np.maximum(mw, 0.0), inp.t_s), integrate(np.minimum(mw, 0.0), inp.t_s)
            rest = ev.battery_energy_j - aux - d_m - r_m
            cells += [f"{d_m / 3.6e6:.2f}", f"{r_m / 3.6e6:.2f}", f"{rest / 3.6e6:.2f}",
                      f"{100 * (ev.battery_energy_j / e_bat - 1):+.1f}"]
        rows.append(cells)
    table("4a. Winter trips: the battery energy split by the logs, kWh: motor shaft T·ω driving (+) and recuperating "
          "(−), the rest = battery − logged aux − shaft (drive-train loss + standby); the same split of the profile "
          "before issue 12 ('bundled') and of the 'after' (torque road load and cold factor) profile",
          ["trip", "T amb °C", "T bat °C", "battery", "shaft + (log)", "shaft − (log)", "rest (log)",
           "shaft + (bundled)", "shaft − (bundled)", "rest (bundled)", "error bundled %",
           "shaft + (after)", "shaft − (after)", "rest (after)", "error after %"], rows)
    rows = []
    for n, r in rides:
        tel = r.telemetry
        volt, amp = tel.column("battery_voltage_v"), tel.column("battery_current_a")
        r_ohm = pulse_resistance_ohm(tel.column("t_s"), volt, amp)
        rows.append([n, f"{np.nanmean(tel.columns['battery_temp_c']):.1f}", f"{1000 * r_ohm:.0f}"])
    temps = np.array([float(np.nanmean(r.telemetry.columns["battery_temp_c"])) for _n, r in rides]) + 273.15
    ohms = np.array([float(x[2]) for x in rows]) / 1000.0
    b, a = np.polyfit(1.0 / temps, np.log(ohms), 1)
    res = np.log(ohms) - (a + b / temps)
    sb = float(np.sqrt(np.sum(res**2) / (len(res) - 2) / np.sum((1.0 / temps - np.mean(1.0 / temps)) ** 2)))
    print(f"\nArrhenius fit over the 27 trips, R = R_25·exp(B·(1/T − 1/298.15 K)): R_25 "
          f"{1000 * np.exp(a + b / 298.15):.0f} mΩ, B = {b:.0f} ± {sb:.0f} K (E_a = {b * 8.314 / 1000:.0f} kJ/mol), "
          f"residual {100 * np.std(res):.0f} %; the bundled profile's r_i_ohm: "
          f"{1000 * load_profile('bmw_i3').effect_values('battery_resistance')['r_i_ohm']:.0f} mΩ")
    table("4c. The pack's 1-s pulse resistance −ΔV/ΔI against the battery temperature (voltage only: I²R is inside "
          "the cells, so R_i moves the SOC and the voltage, not the terminal energy that the trip error compares)",
          ["trip", "T bat °C", "R 1 s mΩ"], rows)
    ratios = {}
    for n, r in rides:
        inp = r.inputs
        shaft_w = np.nan_to_num(r.telemetry.columns[rl.TORQUE_COLUMN]) * inp.speed * gear / radius
        mw = np.asarray(before.evaluate(inp).point.motor_force * inp.speed, dtype=float)
        ratios[n] = integrate(np.minimum(shaft_w, 0.0), inp.t_s) / integrate(np.minimum(mw, 0.0), inp.t_s)
    print("\nrecuperated at the motor shaft, log / bundled model: summer median "
          f"{np.median([ratios[n] for n in SUMMER]):.2f} ({min(ratios[n] for n in SUMMER):.2f}-"
          f"{max(ratios[n] for n in SUMMER):.2f}), winter median {np.median([ratios[n] for n in WINTER]):.2f} "
          f"({min(ratios[n] for n in WINTER):.2f}-{max(ratios[n] for n in WINTER):.2f}); " + ", ".join(
              f"{n} {ratios[n]:.2f}" for n in WINTER))
    winter = [(n, r) for n, r in rides if n in WINTER]
    rows = []
    for n, r in winter:  # what `biro diagnose TripBxx.csv` says, per trip, with the new profile
        d = diagnose(r, after)
        sig = [c for c in d.candidates if c.significant]
        rows.append([n, f"{d.energy_error_pct:+.1f}", sig[0].effect if sig else "—",
                     ", ".join(f"{k}={v:.4g}" for k, v in sig[0].params.items()) if sig else "",
                     ", ".join(c.effect for c in sig[1:3])])
    table("4d. `biro diagnose TripBxx.csv` per winter trip with the new bmw_i3 profile",
          ["trip", "energy error %", "top significant", "its fit", "next"], rows)
    for tag, m in (("bundled", before), ("after", after)):
        joint = diagnose_rides(winter, m)  # every catalog candidate the model lacks
        table(f"4b. `biro fit TripB02.csv … TripB20.csv --profile {tag} --rank`",
              ["candidate", "significant", "params", "ΔBIC", "held-out gain", "rides better held out",
               "median error after %", "reason"],
              [[c.effect, c.significant, ", ".join(f"{k}={v:.4g}" for k, v in c.params.items()), f"{c.delta_bic:.0f}",
                f"{100 * c.heldout_gain:.1f} %", f"{c.rides_improved_heldout}/{c.rides_judged}",
                f"{np.median(list(c.energy_error_pct_after.values())):+.1f}", c.reason] for c in joint])


def pulse_resistance_ohm(t: np.ndarray, v: np.ndarray, i: np.ndarray, lag_s: float = 1.0) -> float:
    """−ΔV/ΔI over `lag_s` steps with |ΔI| > 30 A (the open-circuit voltage does not move in a second)."""
    tq = t + lag_s
    dv = np.interp(tq, t, v) - v
    di = np.interp(tq, t, i) - i
    k = (np.abs(di) > 30.0) & (tq <= t[-1]) & np.isfinite(dv) & np.isfinite(di)
    return float(-np.sum(dv[k] * di[k]) / np.sum(di[k] ** 2)) if k.any() else float("nan")


if __name__ == "__main__":
    raise SystemExit(main())
