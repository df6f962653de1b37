"""Coast-down identification (issue 12): fit time beside GEKKO and the paper, Monte-Carlo coverage, what runs resolve.

    .venv/bin/python bench/bench_coastdown.py [--seeds 200] [--gekko /tmp/gekko-venv/bin/python]

Truth runs come from `tests/coastdown/synth.py` (an RK4 of the force balance at 1 ms, independent of
the fit) with white speed noise of NOISE m/s. GEKKO (the paper's APMonitor estimator, IMODE=5,
remote=False) runs in its own interpreter when one is given or found (it is no project dependency):
    python3 -m venv /tmp/gekko-venv && /tmp/gekko-venv/bin/pip install gekko numpy
A few seconds of CPU without GEKKO; the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from biro_core import coastdown as cd
from biro_core.profile import load_profile

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "coastdown"))
import synth  # noqa: E402

NOISE = 0.05  # m/s, white: a wheel-speed signal of the Datalogger kind (assumption, stated in every line)
C_A, C_R = 0.46, 0.032
VEH = cd.vehicle_of(load_profile("biro"))
PAPER_SLOPE = -2.0 / 127.0  # paper 3.2: 2 m of elevation over the 127 m test route, driven downhill
# paper Table 1 by tyre pressure (kPa): C_a at 20 ms, C_a at 200 ms, C_r
PAPER_TABLE1 = {300: (0.482, 0.460, 0.032), 260: (0.442, 0.471, 0.033), 200: (0.437, 0.423, 0.035)}


def runs_of(truth, rng, headings=None, slope=None, noise=NOISE):
    out = []
    for k, (t, v, _x) in enumerate(truth):
        h = None if headings is None else np.full(t.size, math.radians(headings[k]))
        s = None if slope is None else np.full(t.size, slope)
        out.append(cd.CoastRun(name=f"run{k}", t_s=t, speed_mps=v + rng.normal(0, noise, t.size), mass_kg=synth.MASS,
                               air_density=synth.RHO, slope=s, heading_rad=h))
    return out


def time_fit(runs, repeat=50) -> tuple[float, float, float, cd.CoastFit]:
    """Median and best wall time, and median CPU time of this process (the machine is shared), ms."""
    times, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fit = cd.fit_runs(VEH, runs)
        times.append(1000 * (time.perf_counter() - t0))
        cpu.append(1000 * (time.process_time() - c0))
    return float(np.median(times)), float(np.min(times)), float(np.median(cpu)), fit


GEKKO_SCRIPT = r"""
import json, sys, time
import numpy as np
from gekko import GEKKO
d = json.load(open(sys.argv[1]))
t0 = time.perf_counter()
m = GEKKO(remote=False)
m.time = np.array(d["t"])
ca = m.FV(value=0.46, lb=0.0, ub=1.0); ca.STATUS = 1
cr = m.FV(value=0.032, lb=0.0, ub=1.0); cr.STATUS = 1
for k, v in enumerate(d["v"]):
    x = m.CV(value=v); x.FSTATUS = 1; x.STATUS = 1
    m.Equation(d["J"] * x.dt() == -(d["g"] * cr + 0.5 * d["rho"] * ca * d["A"] * x ** 2 / d["m"]))
m.options.IMODE = 5
m.options.EV_TYPE = 2
m.options.NODES = 2
m.options.SOLVER = 3
m.solve(disp=False)
print(json.dumps({"c_a": ca.NEWVAL, "c_r": cr.NEWVAL, "s": time.perf_counter() - t0}))
"""


def gekko_fit(python: str, truth_noisy: list[tuple[np.ndarray, np.ndarray]]) -> dict | None:
    """GEKKO IMODE=5 on the same runs (cut to the shortest: its runs share one time grid)."""
    n = min(t.size for t, _v in truth_noisy)
    data = {"t": truth_noisy[0][0][:n].tolist(), "v": [v[:n].tolist() for _t, v in truth_noisy],
            "J": VEH.rotating_mass_factor, "g": VEH.g, "rho": synth.RHO, "A": VEH.frontal_area_m2, "m": synth.MASS}
    with tempfile.TemporaryDirectory(prefix="biro-gekko-") as tmp:
        (Path(tmp) / "d.json").write_text(json.dumps(data))
        (Path(tmp) / "g.py").write_text(GEKKO_SCRIPT)
        t0 = time.perf_counter()
        proc = subprocess.run([python, str(Path(tmp) / "g.py"), str(Path(tmp) / "d.json")], capture_output=True,
                              text=True, timeout=600, cwd=tmp)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        print(f"  GEKKO failed: {proc.stderr.strip().splitlines()[-1:] if proc.stderr else proc.returncode}")
        return None
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["wall_s"] = wall
    out["n"] = n
    return out


def fit_v0_held(runs: list[cd.CoastRun]) -> np.ndarray:
    """C_a, C_r with every run's start speed fixed at its first measured sample (the paper's eq. 11 as
    GEKKO IMODE=5 solves it: the first measurement is the initial state), by scipy on the same model."""
    from scipy.optimize import least_squares

    def res(p):
        return np.concatenate([r.speed_mps - cd._run_model(VEH, r, p[0], p[1], float(r.speed_mps[0]), 0.0)[0]
                               for r in runs])

    return least_squares(res, [VEH.c_a0, VEH.c_r0], x_scale=[0.1, 0.001]).x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--gekko", default="/tmp/gekko-venv/bin/python", help="an interpreter with gekko installed")
    ap.add_argument("--i3", metavar="DIR", help="the TUM BMW i3 trips (../shared/data/bmw_i3_tum): road load only")
    args = ap.parse_args()
    if args.i3:
        i3_road_load(Path(args.i3))
        return
    rng = np.random.default_rng(12)

    print(f"# noise: white, σ_v = {NOISE} m/s; truth C_a {C_A}, C_r {C_R}; Biro 449 kg, J 1.07, A 1.3 m², ρ 1.2")
    print("\n## 1. fit time, 4-run sets at 20 ms sampling and one at 200 ms (wall median / best, CPU median, of 50)")
    sets = {
        "4 × paper-like, flat, 28 → 14 km/h": ([synth.truth_run(28 / 3.6, 14 / 3.6, 0.02) for _ in range(4)], None),
        "4 × paper-like at 200 ms": ([synth.truth_run(28 / 3.6, 14 / 3.6, 0.2) for _ in range(4)], None),
        "4 × flat 45 → 15 km/h, 2 each way, 1 m/s wind": (
            [synth.truth_run(12.5, 15 / 3.6, 0.02, heading_deg=hd, wind_mps=1.0) for hd in (0, 180, 0, 180)],
            [0, 180, 0, 180]),
    }
    gekko_ok = Path(args.gekko).exists()
    for label, (truth, headings) in sets.items():
        runs = runs_of(truth, rng, headings)
        med, best, cpu, fit = time_fit(runs)
        n = sum(r.t_s.size for r in runs)
        print(f"{label}: {n} samples, fit {med:.2f} ms (best {best:.2f}, CPU {cpu:.2f}); "
              f"C_a {fit.c_a:.4f} ± {fit.sigma_c_a:.4f}, C_r {fit.c_r:.5f} ± {fit.sigma_c_r:.5f}, "
              f"corr {fit.corr:+.3f}, {fit.iterations} iterations")
        if gekko_ok and headings is None:
            g = gekko_fit(args.gekko, [(r.t_s, r.speed_mps) for r in runs])
            if g:
                print(f"  GEKKO IMODE=5 remote=False, same runs ({g['n']} samples each): C_a {g['c_a']:.4f}, "
                      f"C_r {g['c_r']:.5f}; {g['s']:.2f} s build+solve, {g['wall_s']:.2f} s with start-up "
                      f"→ {1000 * g['s'] / med:.0f}× ours; the paper: 45.7 s (20 ms), 0.41 s (200 ms)")
            held = fit_v0_held(runs)
            print(f"  ours with each start speed held at its first (noisy) sample, as that GEKKO set-up does: "
                  f"C_a {held[0]:.4f}, C_r {held[1]:.5f}")
    if not gekko_ok:
        print(f"  (GEKKO not compared: no interpreter at {args.gekko})")

    print(f"\n## 2. Monte-Carlo coverage, {args.seeds} seeds (|error| ≤ kσ; expected 68.3 % and 99.7 %)")
    cases = {
        "2 flat runs each way 45 → 15 km/h, 0.8 m/s wind, 100 ms": (
            [synth.truth_run(12.5, 15 / 3.6, 0.1, heading_deg=hd, wind_mps=0.8, wind_from_deg=20.0)
             for hd in (0, 180)], [0, 180], None),
        "1 paper-like run, 2 m down over 127 m, 200 ms": (
            [synth.truth_run(28 / 3.6, 14 / 3.6, 0.2, slope_of_x=lambda x: PAPER_SLOPE)], None, PAPER_SLOPE),
    }
    for label, (truth, headings, slope) in cases.items():
        z = np.array([_z(cd.fit_runs(VEH, runs_of(truth, rng, headings, slope))) for _ in range(args.seeds)])
        w1, w3 = (z <= 1).mean(axis=0), (z <= 3).mean(axis=0)
        print(f"{label}: within 1σ C_a {100 * w1[0]:.1f} %, C_r {100 * w1[1]:.1f} %; "
              f"within 3σ C_a {100 * w3[0]:.1f} %, C_r {100 * w3[1]:.1f} %")

    seeds = min(args.seeds, 100)
    truth = synth.truth_run(28 / 3.6, 14 / 3.6, 0.02, slope_of_x=lambda x: PAPER_SLOPE)
    ours, held = [], []
    for _ in range(seeds):
        runs = runs_of([truth], rng, slope=PAPER_SLOPE)
        ours.append(cd.fit_runs(VEH, runs).c_a)
        held.append(fit_v0_held(runs)[0])
    print(f"spread of C_a over {seeds} seeds, one paper-like run at 20 ms: start speed fitted sd "
          f"{np.std(ours, ddof=1):.4f}, start speed held at the first sample sd {np.std(held, ddof=1):.4f}")

    print("\n## 3. what one run can tell (σ from the fit's covariance, one noisy realisation)")
    for label, truth, slope in (
        ("paper-like 127 m, 28 → 14 km/h, 200 ms", synth.truth_run(28 / 3.6, 14 / 3.6, 0.2,
                                                                   slope_of_x=lambda x: PAPER_SLOPE), PAPER_SLOPE),
        ("paper-like 127 m, 28 → 14 km/h, 20 ms", synth.truth_run(28 / 3.6, 14 / 3.6, 0.02,
                                                                  slope_of_x=lambda x: PAPER_SLOPE), PAPER_SLOPE),
        ("flat 45 → 5 km/h, 20 ms", synth.truth_run(12.5, 5 / 3.6, 0.02), None),
    ):
        fit = cd.fit_runs(VEH, runs_of([truth], rng, slope=slope))
        print(f"{label} ({truth[2][-1]:.0f} m, {truth[0][-1]:.1f} s): σ(C_a) {fit.sigma_c_a:.4f}, "
              f"σ(C_r) {fit.sigma_c_r:.5f}, corr {fit.corr:+.3f}; advice: {cd.advise(VEH, fit).text}")

    for dt in (0.2, 0.02):
        down = synth.truth_run(28 / 3.6, 14 / 3.6, dt, heading_deg=0.0, slope_of_x=lambda x: PAPER_SLOPE)
        up = synth.truth_run(28 / 3.6, 14 / 3.6, dt, heading_deg=180.0, slope_of_x=lambda x: -PAPER_SLOPE)
        runs = runs_of([down], rng, [0.0], PAPER_SLOPE) + runs_of([up], rng, [180.0], -PAPER_SLOPE)
        fit = cd.fit_runs(VEH, runs)
        print(f"down-and-up pair on the paper's road (1.6 %, 28 → 14 km/h each, {up[2][-1]:.0f} m up), "
              f"{1000 * dt:.0f} ms, wind fitted: σ(C_a) {fit.sigma_c_a:.4f}, σ(C_r) {fit.sigma_c_r:.5f}")

    print("\n## 4. Table 1 in spirit: one paper-like run per tyre pressure and sampling (C_a 0.46 throughout)")
    print("pressure  C_r true | 20 ms: C_a ± σ        C_r ± σ           | 200 ms: C_a ± σ       C_r ± σ")
    sig_cr, sig_ca = {}, {}
    for kpa, c_r in ((300, 0.032), (260, 0.033), (200, 0.035)):
        row = [f"{kpa:>4} kPa  {c_r:.3f}   "]
        for dt in (0.02, 0.2):
            truth = synth.truth_run(28 / 3.6, 14 / 3.6, dt, c_r=c_r, slope_of_x=lambda x: PAPER_SLOPE)
            fit = cd.fit_runs(VEH, runs_of([truth], rng, slope=PAPER_SLOPE))
            sig_cr[dt], sig_ca[dt] = fit.sigma_c_r, fit.sigma_c_a
            row.append(f"| {fit.c_a:.3f} ± {fit.sigma_c_a:.3f}   {fit.c_r:.4f} ± {fit.sigma_c_r:.4f}   ")
        print("".join(row))
    print("paper Table 1: C_a 0.482/0.460 (300 kPa, 20/200 ms), 0.442/0.471 (260), 0.437/0.423 (200); "
          "C_r 0.032, 0.033, 0.035")
    for dt in (0.02, 0.2):
        d = math.sqrt(2) * sig_cr[dt]
        print(f"{1000 * dt:.0f} ms: σ of a C_r difference between two runs {d:.4f} → 300 vs 260 kPa (0.001) is "
              f"{0.001 / d:.1f}σ, 300 vs 200 kPa (0.003) is {0.003 / d:.1f}σ")
    spread = {dt: np.std([t[i] for t in PAPER_TABLE1.values()], ddof=1) for i, dt in enumerate((0.02, 0.2))}
    print("the paper's C_a over the three pressures: sd " + ", ".join(
        f"{spread[dt]:.3f} at {1000 * dt:.0f} ms (one run's σ(C_a) here {sig_ca[dt]:.3f}, σ_v {NOISE} m/s)"
        for dt in (0.02, 0.2)) + "; σ scales with σ_v")


I3_TORQUE_NM = 1.5  # |motor torque| below this counts as no traction (the i3 recuperates on lift-off otherwise)
ARGONNE = (105.0, 6.600, 0.2604, 1443.0)  # A N, B N/(m/s), C N/(m/s)², test weight kg (../shared/data/README.md)


def i3_road_load(data: Path) -> None:
    """Zero-torque stretches of the 27 shared TUM i3 trips, fitted jointly; road load against Argonne's targets."""
    import dataclasses

    from biro_core.importers import import_tum
    from biro_core.ride import prepare_ride

    prof = load_profile("bmw_i3")
    i3_area_m2 = prof.effect_values("aero")["frontal_area_m2"]  # the profile's (BMW's 2.38 m²)
    model_j = prof.effect_values("inertia")["rotating_mass_factor"]
    veh = dataclasses.replace(VEH, rotating_mass_factor=model_j, frontal_area_m2=i3_area_m2, c_a0=0.3, c_r0=0.008,
                              vehicle_mass_kg=prof.vehicle["mass_kg"], top_speed_mps=prof.vehicle["top_speed_mps"])
    runs = []
    per_sample: list[np.ndarray] = []  # (v, F from the accelerometer, F from dv/dt + g·slope) at zero torque
    for path in sorted(data.glob("Trip*.csv.gz")):
        tel = import_tum(path).telemetry
        prep = prepare_ride(tel, prof)
        t = np.asarray(prep.telemetry.columns["t_s"])
        v = np.asarray(prep.telemetry.columns["speed_mps"])
        tq = np.asarray(prep.telemetry.columns[cd.TORQUE_COLUMN], dtype=float)  # the importer's motor_torque_nm
        ok = (np.abs(tq) < I3_TORQUE_NM) & (v > 5.0)
        m_eff = model_j * (veh.vehicle_mass_kg + tel.crew_mass_kg)
        if tel.has("accel_long_mps2"):
            acc = np.asarray(prep.telemetry.columns["accel_long_mps2"])
            good = ok & np.isfinite(acc)
            per_sample.append(np.stack([prep.inputs.speed[good], -m_eff * acc[good],
                                        -m_eff * (prep.inputs.accel[good] + veh.g * prep.inputs.slope[good])]))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
        rho = prep.inputs.air_density
        for i0, i1 in zip(edges[::2], edges[1::2]):
            idx = np.arange(i0 + 3, i1 - 3)
            if idx.size < 10 or t[idx[-1]] - t[idx[0]] < 5.0:
                continue
            runs.append(cd.CoastRun(
                name=f"{path.name[:7]}@{t[idx[0]]:.0f}s", t_s=t[idx], speed_mps=v[idx],
                mass_kg=veh.vehicle_mass_kg + tel.crew_mass_kg,
                air_density=veh.default_air_density if rho is None else float(np.mean(np.asarray(rho)[idx])),
                slope=prep.inputs.slope[idx] if prep.slope_source != "none" else None))
    if not runs:
        print("no zero-torque stretches found")
        return
    fit = cd.fit_runs(veh, runs)
    print(f"{len(runs)} stretches of |motor torque| < {I3_TORQUE_NM} Nm, ≥ 5 s, above 18 km/h "
          f"({sum(r.t_s[-1] for r in runs):.0f} s); slope from the rides' fusion (accelerometer + elevation)")
    print(f"C_a {fit.c_a:.3f} ± {fit.sigma_c_a:.3f} (A = {i3_area_m2} m², the profile's), C_r {fit.c_r:.4f} ± "
          f"{fit.sigma_c_r:.4f}, corr {fit.corr:+.2f}; speed RMSE {fit.rmse_speed_mps:.3f} m/s, "
          f"fit {fit.fit_ms:.0f} ms")
    for note in fit.notes:
        print(f"  note: {note}")
    a_n, b_n, c_n, m_test = ARGONNE
    m_ours = veh.vehicle_mass_kg + 80.0
    print(f"road load at 1.2 kg/m³ (ours at {m_ours:.0f} kg, Argonne at its {m_test:.0f} kg test weight):")
    cov = fit.cov[:2, :2]
    for kmh in (30, 60, 90, 120):
        vv = kmh / 3.6
        grad = np.array([0.5 * 1.2 * i3_area_m2 * vv * vv, m_ours * veh.g])
        ours = grad @ [fit.c_a, fit.c_r]
        sig = math.sqrt(grad @ cov @ grad)
        arg = a_n + b_n * vv + c_n * vv * vv
        print(f"  {kmh:>3} km/h: ours {ours:6.0f} ± {sig:3.0f} N, Argonne {arg:6.0f} N "
              f"({100 * (ours / arg - 1):+.0f} %)")
    if per_sample:
        vs, f_acc, f_kin = np.concatenate(per_sample, axis=1)
        print("every zero-torque sample, medians by speed (J·m times the deceleration; no fit):")
        for lo, hi in ((5, 10), (10, 15), (15, 20), (20, 30), (30, 40)):
            sel = (vs >= lo) & (vs < hi)
            if sel.sum() >= 50:
                vm = float(np.median(vs[sel]))
                print(f"  {3.6 * lo:.0f}–{3.6 * hi:.0f} km/h ({sel.sum()} samples): accelerometer "
                      f"{np.median(f_acc[sel]):.0f} N, dv/dt + g·slope {np.median(f_kin[sel]):.0f} N, "
                      f"Argonne {a_n + b_n * vm + c_n * vm * vm:.0f} N")


def _z(fit: cd.CoastFit) -> np.ndarray:
    return np.abs([(fit.c_a - C_A) / fit.sigma_c_a, (fit.c_r - C_R) / fit.sigma_c_r])


if __name__ == "__main__":
    main()
