"""The hybrid predictor on the real BMW i3 trips (TUM), leave-one-trip-out, beside the issue's baselines.

    .venv/bin/python bench/study_predict.py [--work DIR] [--families knn,gbt,linear] [--plots DIR]

For each of the 27 trips: the route is the trip's own (`route_from_ride`: distance, elevation, start
temperature, SOC, crew, start time; no stop lines, no speed limits — the TUM logs have none), the history
is the other 26 trips; nothing of the held-out trip is learned. Printed:

1. trip-energy error before the ride and at 10/25/50/75/90 % of the route (median and p90 of |error|),
   beside the issue's baselines computed here by the same code on the same trips: fleet-average Wh/km ×
   distance; Wh/km linear in the ambient temperature × distance; the guess-o-meter (energy so far per km ×
   total distance) after 25/50/75 %;
2. calibration: the share of trips whose measured energy lies in [p05, p95], per checkpoint;
3. the speed-model families (the paper's Tables 3–4): per family, the held-out segment speeds' linear
   correlation (LC) and mean relative error (RE), and the before-the-ride trip-energy error;
4. the error of the remaining range against the share driven (with --plots, also as figures);
5. the speed model on the 17 Renault Twizy trips, which log speed limits (`--twizy-speed` prints only this,
   ~1 min): leave-one-trip-out, each held-out trip's segment speeds predicted from its route file (distance,
   GNSS altitude, lat/lon, speed limits, start time; no traffic: a route file has no column for it), with and
   without the speed-limit column, per family, LC and RE as the paper defines them, beside its Table 3; and the
   trip time of the planned drive (`plan_drive`) against the driven one.

The paper's metrics are SPSS Modeler's (its Auto Numeric node, section 3.7): LC the Pearson correlation of
observed and predicted, RE "the ratio of the variance of the observed values from those predicted by the model
to the variance of the observed values from the mean", Σ(y − ŷ)² / Σ(y − ȳ)² (≈ 1 − LC² for a fitted model:
Table 3's KNN 0.935 / 0.134, its linear regression 0.354 / 0.871). The study's earlier "RE" (mean |ŷ − y| / y)
is printed beside it as MARE.

Caveat: the physics is the bundled bmw_i3 profile, calibrated by bench/study_real_data.py on all 27 trips
(8 parameters): the physics part has seen the held-out trip; the learned parts (speed, loads, calibration)
have not. ~6 min on the shared 2-core machine (27 × 6 preparations of a 10 Hz trip).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests" / "realdata"))

from i3_trips import SUMMER, WINTER  # noqa: E402  (one list of trips, tests and studies)

sys.path.insert(0, str(ROOT / "bench"))
from study_real_data import data_dir  # noqa: E402  (where the shared data are: one lookup for both studies)

from biro_core.importers import import_ride  # noqa: E402
from biro_core.model import Model  # noqa: E402
from biro_core.numerics import cumulative_trapezoid  # noqa: E402
from biro_core.predict import Predictor, history_ride, refine  # noqa: E402
from biro_core.predict.hybrid import plan_drive  # noqa: E402
from biro_core.predict.online import CHECKPOINTS  # noqa: E402
from biro_core.predict.speed import FAMILIES, SpeedModel, segment_speeds, segments  # noqa: E402
from biro_core.profile import load_profile  # noqa: E402
from biro_core.ride import load_ride, prepare_ride  # noqa: E402
from biro_core.routefile import RouteFile, read_route, route_from_ride, write_route  # noqa: E402
from biro_core.telemetry import Telemetry, write_telemetry  # noqa: E402

GUESS = (0.25, 0.50, 0.75)
ISSUE = {  # the issue's table: 33 other i3 trips, the 27 shared ones as history
    "fleet-average Wh/km × distance": (19.7, 33.2),
    "Wh/km linear in ambient temperature": (8.5, 26.0),
    "guess-o-meter after 25 %": (36.7, 82.6),
    "guess-o-meter after 50 %": (20.1, 37.5),
    "guess-o-meter after 75 %": (10.5, 21.1),
}


def convert(work: Path) -> list[Path]:
    out = []
    for trip in SUMMER + WINTER:
        path = work / f"{trip}.csv"
        if not path.exists():
            write_telemetry(path, import_ride(data_dir() / f"{trip}.csv.gz", "tum-bmw-i3").telemetry)
        out.append(path)
    return out


def stats(errors: list[float]) -> tuple[float, float]:
    a = np.abs(np.asarray(errors, dtype=float))
    return float(np.median(a)), float(np.percentile(a, 90))


class Trip:
    """One trip, prepared once: telemetry, route, distance, measured energy, cut points."""

    def __init__(self, path: Path, model: Model) -> None:
        self.name = path.stem
        self.tel = load_ride(path)
        self.ride = prepare_ride(self.tel, model.profile)
        self.hist = history_ride(self.tel, model, self.ride)
        self.route = route_from_ride(self.tel)
        t = self.tel.column("t_s")
        self.t = t
        self.dist = cumulative_trapezoid(np.nan_to_num(self.tel.column("speed_mps")), t)
        power = self.tel.column("battery_voltage_v") * self.tel.column("battery_current_a")
        self.cum_e = cumulative_trapezoid(power, t)
        self.energy = self.ride.measured_energy_j
        self.km = self.route.length_m / 1000.0
        self.temp = self.route.ambient_temp_c
        self.parts: dict[float, object] = {}

    def cut(self, fraction: float, model: Model):
        """The ride prepared from its samples up to `fraction` of the route only (cached)."""
        if fraction not in self.parts:
            k = int(np.searchsorted(self.dist, fraction * self.route.length_m))
            self.parts[fraction] = prepare_ride(self.tel.select(self.t <= self.t[k]), model.profile)
        return self.parts[fraction]

    def used_at(self, fraction: float) -> tuple[float, float]:
        """(energy used, distance driven) when the ride reaches `fraction` of the route."""
        k = int(np.searchsorted(self.dist, fraction * self.route.length_m))
        return float(self.cum_e[k]), float(self.dist[k])


def baselines(test: Trip, others: list[Trip]) -> dict[str, float]:
    """The issue's baselines for one held-out trip (signed error, % of measured)."""
    e = np.array([o.energy for o in others])
    km = np.array([o.km for o in others])
    temp = np.array([o.temp if o.temp is not None else np.nan for o in others])
    out = {"fleet-average Wh/km × distance": e.sum() / km.sum() * test.km}
    ok = np.isfinite(temp)
    slope, icpt = np.polyfit(temp[ok], (e / km)[ok], 1)
    out["Wh/km linear in ambient temperature"] = (slope * (test.temp or float(np.nanmean(temp))) + icpt) * test.km
    for f in GUESS:
        used, dist = test.used_at(f)
        out[f"guess-o-meter after {f * 100:.0f} %"] = used / max(dist, 1.0) * test.route.length_m
    return {k: (v - test.energy) / test.energy * 100.0 for k, v in out.items()}


def segment_metrics(family: str, test: Trip, others: list[Trip]) -> tuple[np.ndarray, np.ndarray]:
    x = np.vstack([o.hist.seg_x for o in others])
    y = np.concatenate([o.hist.seg_speed for o in others])
    return SpeedModel(family).fit(x, y).predict(test.hist.seg_x), test.hist.seg_speed


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/biro-predict", help="folder for the converted trips")
    ap.add_argument("--families", default="knn,gbt,linear")
    ap.add_argument("--plots", default=None, help="folder for the reliability and range-error figures")
    ap.add_argument("--only-soc", action="store_true", help="only the SoC-energy and Twizy sections (fast)")
    ap.add_argument("--twizy-speed", action="store_true", help="only the speed model on the Twizy trips (~1 min)")
    ap.add_argument("--i3-speed", action="store_true",
                    help="only the i3 speed-model families with the paper's metrics (no energy, ~3 min)")
    args = ap.parse_args()
    if args.twizy_speed:
        twizy_speed(data_dir().parent / "renault_twizy", args.families.split(","))
        return 0
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    model = Model(load_profile("bmw_i3"))
    trips = [Trip(p, model) for p in convert(work)]
    print(f"{len(trips)} trips prepared in {time.time() - t0:.0f} s")
    if args.only_soc:
        soc_cost(trips, model.profile.energy_j)
        twizy(data_dir())
        return 0
    if args.i3_speed:
        print("\n## i3 speed-model families, held out by trip (no speed limits in these logs)\n")
        print(SPEED_HEAD)
        for fam in args.families.split(","):
            v, a = [], []
            for i, test in enumerate(trips):
                vi, ai = segment_metrics(fam, test, [o for j, o in enumerate(trips) if j != i])
                v.append(vi)
                a.append(ai)
            print(speed_row(fam, np.concatenate(v), np.concatenate(a)))
        print(PAPER_NOTE)
        return 0
    families = args.families.split(",")
    main_family = families[0]
    rows: dict[str, dict[str, float]] = {}
    inside: dict[str, list[bool]] = {}
    range_err: list[tuple[float, float]] = []
    alphas: list[float] = []
    persist: list[tuple] = []  # (fraction, measured, used, distance, route length, planned so far, planned rest, stack)
    fam_err: dict[str, list[float]] = {f: [] for f in families}
    fam_seg: dict[str, tuple[list, list]] = {f: ([], []) for f in families}
    for i, test in enumerate(trips):
        others = [o for j, o in enumerate(trips) if j != i]
        row = baselines(test, others)
        for fam in families:
            pred = Predictor(model, family=fam).fit([o.hist for o in others])
            plan = pred.plan(test.route)
            fam_err[fam].append((plan.before.energy_j - test.energy) / test.energy * 100.0)
            v, actual = segment_metrics(fam, test, others)
            fam_seg[fam][0].append(v)
            fam_seg[fam][1].append(actual)
            if fam != main_family:
                continue
            row["hybrid before the ride"] = fam_err[fam][-1]
            physics = pred.nominal_rest(plan, 0.0, 0.0, np.zeros(3))  # the physics part alone, before the stack
            row["hybrid before the ride, physics part alone"] = (physics - test.energy) / test.energy * 100.0
            alphas.append(pred.alpha)
            inside.setdefault("before", []).append(plan.before.p05_j <= test.energy <= plan.before.p95_j)
            for f in CHECKPOINTS:
                part = test.cut(f, model)
                est = refine(pred, plan, part)
                used, dist = test.used_at(f)
                rest0 = pred.nominal_rest(plan, dist, part.duration_s, np.zeros(3))
                persist.append((f, test.energy, used, dist, test.route.length_m, plan.hybrid_j - rest0, rest0,
                                plan.stack))
                key = f"hybrid at {f * 100:.0f} %"
                row[key] = (est.energy_j - test.energy) / test.energy * 100.0
                inside.setdefault(key, []).append(est.p05_j <= test.energy <= est.p95_j)
                # remaining range: predicted against the energy left at the ride's measured mean consumption
                used, _dist = test.used_at(f)
                if est.range_km is not None:
                    true_range = max(0.0, plan.usable_j - used) / (test.energy / test.km)
                    range_err.append((f, (est.range_km - true_range) / true_range * 100.0))
        rows[test.name] = row
        print(f"{test.name}: {test.km:5.1f} km, {test.energy / 3600:6.0f} Wh, "
              f"before {row['hybrid before the ride']:+6.1f} %, 50 % {row.get('hybrid at 50 %', math.nan):+6.1f} %"
              f"  ({time.time() - t0:.0f} s)", flush=True)

    names = list(next(iter(rows.values())))
    print("\n## Trip-energy error, leave-one-trip-out over the 27 shared i3 trips (|error| %)\n")
    print("| predictor | median | p90 | issue's table (33 other trips): median / p90 |")
    print("|---|---|---|---|")
    order = [n for n in names if not n.startswith("hybrid")] + [n for n in names if n.startswith("hybrid")]
    for n in order:
        med, p90 = stats([rows[t][n] for t in rows])
        ref = ISSUE.get(n)
        print(f"| {n} | {med:.1f} | {p90:.1f} | {'' if ref is None else f'{ref[0]} / {ref[1]}'} |")
    print(f"\n(weight of the physics hybrid against the per-km baseline, held out: median {np.median(alphas):.2f},"
          f" range {min(alphas):.2f}-{max(alphas):.2f})")
    print("\n## Calibration: share of trips with the measured energy in [p05, p95] (goal 85-95 %)\n")
    print("| checkpoint | share |")
    print("|---|---|")
    for k, v in inside.items():
        print(f"| {k} | {np.mean(v) * 100:.0f} % ({sum(v)}/{len(v)}) |")
    print("\n## Speed-model families (paper Tables 3-4), held out by trip\n")
    print(SPEED_HEAD[:-1] + " trip energy before the ride: median / p90 % |")
    print("|---|---|---|---|---|")
    for fam in families:
        med, p90 = stats(fam_err[fam])
        row = speed_row(fam, np.concatenate(fam_seg[fam][0]), np.concatenate(fam_seg[fam][1]))
        print(row.split("\n")[-1] + f" {med:.1f} / {p90:.1f} |")
    print(PAPER_NOTE)
    print("\n## Remaining range error against the share driven (predicted vs at the ride's measured consumption)\n")
    print("| share driven | median |error| % | p90 % |")
    print("|---|---|---|")
    for f in CHECKPOINTS:
        errs = [e for ff, e in range_err if ff == f]
        if errs:
            med, p90 = stats(errs)
            print(f"| {f * 100:.0f} % | {med:.1f} | {p90:.1f} |")
    persistence(persist)
    before_features(trips)
    soc_cost(trips, model.profile.energy_j)
    twizy(data_dir())
    twizy_speed(data_dir().parent / "renault_twizy", families)
    if args.plots:
        plots(Path(args.plots), inside, range_err)
    print(f"\ntotal {time.time() - t0:.0f} s")
    return 0


def persistence(rows: list[tuple]) -> None:
    """What the ride so far tells of the rest, per checkpoint: the correlation of log(measured / planned) of the
    rest with that of the part driven (the plan: the physics hybrid at x = 0, held out), and the leave-one-trip-
    out weight w of the guess-o-meter's rest (energy so far per metre × the metres left) against the plan's rest
    scaled by the stack (w in [0, 1], least squares on the other trips), with the |error| of both."""
    print("\n## While driving: does the ride so far predict the rest? (plan at x = 0, leave-one-trip-out)\n")
    print("| checkpoint | corr. of log(measured/planned): rest vs so far | w guess-o-meter (median) | "
          "used + stack × plan's rest: median / p90 % | used + blend with w: median / p90 % |")
    print("|---|---|---|---|---|")
    for f in CHECKPOINTS:
        a = np.array([r[1:] for r in rows if r[0] == f], dtype=float)
        e, used, dist, length, so_far, rest, k = a.T
        ok = (e - used > 0) & (so_far > 0) & (rest > 0) & (used > 0)
        corr = float(np.corrcoef(np.log((e - used)[ok] / rest[ok]), np.log(used[ok] / so_far[ok]))[0, 1])
        plan_rest = k * rest
        guess_rest = used / np.maximum(dist, 1.0) * (length - dist)
        dv, u = (guess_rest - plan_rest) / e, (e - used - plan_rest) / e
        ws, blend = [], []
        for i in range(e.size):
            m = np.arange(e.size) != i
            w = float(np.clip(np.sum(dv[m] * u[m]) / max(float(np.sum(dv[m] ** 2)), 1e-12), 0.0, 1.0))
            ws.append(w)
            blend.append(used[i] + plan_rest[i] + w * (guess_rest[i] - plan_rest[i]))
        plain = stats(list((used + plan_rest - e) / e * 100.0))
        mixed = stats(list((np.array(blend) - e) / e * 100.0))
        print(f"| {f * 100:.0f} % | {corr:+.2f} | {np.median(ws):.2f} | {plain[0]:.1f} / {plain[1]:.1f} | "
              f"{mixed[0]:.1f} / {mixed[1]:.1f} |")


def before_features(trips: list[Trip]) -> None:
    """What a route file can tell before the ride, beyond the ambient temperature: leave-one-trip-out, log(energy
    per metre) by least squares on feature sets a route carries (trip length: longer trips hold more motorway;
    elevation climb and net rise per metre; the start hour), |error| of the trip energy. Nothing of the held-out
    trip but its route enters (no speed, no measured energy)."""
    e = np.array([t.energy for t in trips])
    length = np.array([t.route.length_m for t in trips])
    temp = np.array([t.temp if t.temp is not None else np.nan for t in trips])
    temp = np.where(np.isfinite(temp), temp, np.nanmean(temp))
    climb, rise, hour = [], [], []
    for t in trips:
        z = t.route.elevation()
        climb.append(0.0 if z is None else float(np.sum(np.maximum(np.diff(z), 0.0))) / t.route.length_m)
        rise.append(0.0 if z is None else float(z[-1] - z[0]) / t.route.length_m)
        start = t.route.start_utc
        hour.append(12.0 if start is None else start.hour + start.minute / 60.0)
    h = 2.0 * np.pi * np.array(hour) / 24.0
    feats = {"temperature": temp, "below 16 °C": np.maximum(0.0, 16.0 - temp), "log length": np.log(length),
             "climb per m": np.array(climb), "net rise per m": np.array(rise), "hour (sin)": np.sin(h),
             "hour (cos)": np.cos(h)}
    sets = [["temperature"], ["below 16 °C"], ["temperature", "log length"], ["temperature", "climb per m"],
            ["temperature", "net rise per m"], ["temperature", "hour (sin)", "hour (cos)"], list(feats)]
    y = np.log(e / length)
    print("\n## Before the ride: what the route file tells, log(Wh/km) by least squares, leave-one-trip-out\n")
    print("| features | median |error| % | p90 % |")
    print("|---|---|---|")
    for names in sets:
        x = np.column_stack([np.ones(y.size)] + [feats[n] for n in names])
        pred = []
        for i in range(y.size):
            m = np.arange(y.size) != i
            coef = np.linalg.lstsq(x[m], y[m], rcond=None)[0]
            pred.append(float(np.exp(x[i] @ coef) * length[i]))
        med, p90 = stats(list((np.array(pred) - e) / e * 100.0))
        print(f"| {' + '.join(names)} | {med:.1f} | {p90:.1f} |")


def soc_cost(trips: list[Trip], usable_j: float) -> None:
    """What an energy from the SoC drop (no V·I logged, as in the Twizy trips) costs, measured on the i3 trips,
    which log both: ΔSoC × capacity against ∫V·I dt, with the nominal pack energy and with the capacity that
    fits the other trips best (leave-one-out)."""
    def drop(t: Trip) -> float:
        soc = t.tel.column("soc_pct")
        soc = soc[np.isfinite(soc)]
        return float(soc[0] - soc[-1]) / 100.0

    d_soc = np.array([drop(t) for t in trips])
    e = np.array([t.energy for t in trips])
    nominal = (d_soc * usable_j - e) / e * 100.0
    loo = []
    for i in range(len(trips)):
        m = np.arange(len(trips)) != i
        cap = float(np.sum(e[m] * d_soc[m]) / np.sum(d_soc[m] ** 2))
        loo.append((d_soc[i] * cap - e[i]) / e[i] * 100.0)
    print("\n## SoC-based trip energy against V·I on the i3 trips (what the Twizy's missing V·I costs)\n")
    print("| SoC-based energy | median |error| % | p90 % |")
    print("|---|---|---|")
    print(f"| ΔSoC × the profile's pack energy | {stats(nominal)[0]:.1f} | {stats(nominal)[1]:.1f} |")
    print(f"| ΔSoC × capacity fitted on the other trips | {stats(loo)[0]:.1f} | {stats(loo)[1]:.1f} |")


def twizy(base: Path) -> None:
    """The Twizy trips (SoC only, no V·I, no profile of the car): the issue's baselines on SoC-based energy
    (in % of SoC: the capacity cancels), leave-one-trip-out. The hybrid needs V·I in its history and a
    vehicle profile, so it is not run here."""
    import csv
    import gzip

    files = sorted((base.parent / "renault_twizy").glob("*.csv.gz"))
    if not files:
        return
    trips = []
    for f in files:
        with gzip.open(f, "rt", encoding="utf-8", errors="replace") as fh:
            rows = list(csv.DictReader(fh))
        soc = np.array([float(r["Soc"]) for r in rows])
        v = np.array([float(r["Speed"]) for r in rows]) / 3.6
        dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]))])  # 1 Hz
        trips.append((f.name, soc, dist, float(rows[0]["Temperature"])))
    errs: dict[str, list[float]] = {}
    for i, (_n, soc, dist, temp) in enumerate(trips):
        others = [t for j, t in enumerate(trips) if j != i]
        used = soc[0] - soc[-1]
        per_km = np.array([(o[1][0] - o[1][-1]) / (o[2][-1] / 1000) for o in others])
        km = np.array([o[2][-1] / 1000 for o in others])
        temps = np.array([o[3] for o in others])
        preds = {"fleet-average %/km × distance": float(np.sum(per_km * km) / km.sum()) * dist[-1] / 1000}
        a, b = np.polyfit(temps, per_km, 1)
        preds["%/km linear in ambient temperature"] = (a * temp + b) * dist[-1] / 1000
        for f in GUESS:
            k = int(np.searchsorted(dist, f * dist[-1]))
            preds[f"guess-o-meter after {f * 100:.0f} %"] = (soc[0] - soc[k]) / max(dist[k], 1.0) * dist[-1]
        for key, val in preds.items():
            errs.setdefault(key, []).append((val - used) / used * 100.0)
    print(f"\n## Renault Twizy, {len(trips)} trips: baselines on SoC-based energy, leave-one-trip-out\n")
    print("| predictor | median |error| % | p90 % |")
    print("|---|---|---|")
    for key, val in errs.items():
        print(f"| {key} | {stats(val)[0]:.1f} | {stats(val)[1]:.1f} |")


SPEED_HEAD = "| family | segment speed LC | RE (paper: SSE/SST) | MARE (mean \\|error\\|/speed) |\n|---|---|---|---|"
PAPER_NOTE = ("(paper Table 3, speed, SPSS Auto Numeric on one route's records split 80/20 at random: KNN LC 0.935 "
              "RE 0.134, XGBoost Tree 0.948 / 0.148, CHAID 0.906 / 0.179; its linear regression 0.354 / 0.871)")
PAPER_TABLE3 = {"knn": (0.935, 0.134), "gbt": (0.948, 0.148), "linear": (0.354, 0.871)}  # 80/20; XGBoost = gbt
TWIZY_TOP_MPS = 80.0 / 3.6  # the Twizy 80's top speed (its CAN speed reaches 81.6 km/h in these logs)


def paper_metrics(v: np.ndarray, a: np.ndarray) -> tuple[float, float, float]:
    """(LC, RE, MARE) of predicted segment speeds v against driven a: the paper's LC (Pearson) and RE (SPSS
    Modeler's relative error, Σ(a − v)² / Σ(a − ā)²), and the mean |v − a| / a the i3 study printed as "RE".
    Segments slower than 0.5 m/s (a standing start inside one segment) are left out, as in the i3 study."""
    ok = np.isfinite(a) & np.isfinite(v) & (a > 0.5)
    v, a = v[ok], a[ok]
    lc = float(np.corrcoef(v, a)[0, 1])
    re = float(np.sum((a - v) ** 2) / np.sum((a - a.mean()) ** 2))
    return lc, re, float(np.mean(np.abs(v - a) / a))


def speed_row(fam: str, v: np.ndarray, a: np.ndarray) -> str:
    lc, re, mare = paper_metrics(v, a)
    return f"| {fam} | {lc:.3f} | {re:.3f} | {mare:.3f} |"


def twizy_telemetry(path: Path) -> Telemetry:
    """One Twizy trip as a ride (no V·I: only what a route needs). 1 Hz by the row (the README; the Date column
    has glitches such as 03/00/2000); CAN speed; GNSS altitude without its glitches (-111, -1, 0 m: the roads
    here lie at 5-160 m); the logged speed limit (km/h) as an extra column; start time from the first clean
    timestamp (the logged local clock)."""
    import csv
    import gzip
    from datetime import datetime

    with gzip.open(path, "rt", encoding="utf-8", errors="replace") as fh:
        rows = list(csv.DictReader(fh))

    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r[name] not in ("", None) else np.nan for r in rows])

    alt = col("ALT")
    alt[alt <= 0.0] = np.nan
    lat, lon = col("LAT"), col("LON")
    bad = (np.abs(lat) < 1.0) | (np.abs(lon) < 1.0)
    lat[bad] = lon[bad] = np.nan
    meta = {"vehicle": "renault_twizy", "crew_mass_kg": "80"}
    for r in rows[:60]:
        try:
            start = datetime.strptime(f"{r['Date']} {r['Time']}", "%m/%d/%Y %H:%M:%S")
        except ValueError:
            continue
        if start.year >= 2020:
            meta["start_utc"] = start.strftime("%Y-%m-%dT%H:%M:%SZ")
            break
    cols = {"t_s": np.arange(len(rows), dtype=float), "speed_mps": col("Speed") / 3.6, "gnss_alt_m": alt,
            "lat_deg": lat, "lon_deg": lon, "ambient_temp_c": col("Temperature"), "soc_pct": col("Soc"),
            "speed_limit_mps": col("SpeedLimit") / 3.6}
    return Telemetry(columns=cols, meta=meta, source=path.name.removesuffix(".csv.gz"),
                     extra_columns=["speed_limit_mps"])


class TwizyTrip:
    """One Twizy trip: its route file with and without speed limits (written and read back with the project's
    route reader), the segments' features and the driven segment speeds (the target, as `history_ride` forms
    it), the driven duration. `route_from_ride` does not carry a speed limit, so the study adds the column:
    the ride's logged limit held along the distance, every 10 m, as a route file can carry it."""

    def __init__(self, path: Path, folder: Path) -> None:
        tel = twizy_telemetry(path)
        self.name = tel.source
        t = tel.column("t_s")
        dist = cumulative_trapezoid(np.nan_to_num(tel.column("speed_mps")), t)
        base = route_from_ride(tel)
        self.routes: dict[bool, RouteFile] = {}
        for limits in (True, False):
            cols = dict(base.columns)  # route_from_ride carries the logged limit (held along the distance)
            if not limits:
                cols.pop("speed_limit_mps", None)
            file = folder / f"{self.name}{'' if limits else '-nolimit'}.csv"
            write_route(file, RouteFile(columns=cols, meta=base.meta, source=base.source))
            self.routes[limits] = read_route(file)
        self.seg = {k: segments(r) for k, r in self.routes.items()}
        self.speed = segment_speeds(self.seg[True].edges, t, dist)
        self.duration_s = float(t[-1] - t[0])
        self.km = float(dist[-1]) / 1000.0


def twizy_trips(folder: Path) -> list[TwizyTrip]:
    import tempfile

    with tempfile.TemporaryDirectory(prefix="biro-twizy-") as tmp:
        return [TwizyTrip(f, Path(tmp)) for f in sorted(folder.glob("*.csv.gz"))]


def twizy_held_out(trips: list[TwizyTrip], family: str, limits: bool, held: list[int] | None = None) -> dict:
    """Leave-one-trip-out over `held` (all by default): per held-out trip, the segment speeds the model trained on
    the other trips predicts from the route, and the planned drive's time (`plan_drive`, as `biro predict`)."""
    out: dict[str, list] = {"v": [], "a": [], "t_plan": [], "t_drive": []}
    for i in range(len(trips)) if held is None else held:
        test = trips[i]
        others = [o for j, o in enumerate(trips) if j != i]
        model = SpeedModel(family).fit(np.vstack([o.seg[limits].features for o in others]),
                                       np.concatenate([o.speed for o in others]))
        v = model.predict(test.seg[limits].features)
        drive = plan_drive(test.routes[limits], v, top_speed_mps=TWIZY_TOP_MPS, seg=test.seg[limits])
        out["v"].append(v)
        out["a"].append(test.speed)
        out["t_plan"].append(float(drive.t_s[-1]))
        out["t_drive"].append(test.duration_s)
    return out


def twizy_speed(folder: Path, families: list[str] | None = None) -> None:
    """The speed model on the Twizy trips, leave-one-trip-out, with and without the speed-limit column (see the
    module docstring, item 5), and the paper's own protocol beside it (segments split 80/20 at random over all
    trips, so a test segment's neighbours are in the training set)."""
    if not folder.is_dir():
        print(f"\n(no Twizy trips in {folder}: speed-model section skipped)")
        return
    t0 = time.time()
    families = families or list(FAMILIES)
    trips = twizy_trips(folder)
    n_seg = sum(t.speed.size for t in trips)
    print(f"\n## Renault Twizy, {len(trips)} trips ({sum(t.km for t in trips):.0f} km, {n_seg} segments of 100 m): "
          "the speed model held out by trip\n")
    print("Route file: distance, GNSS altitude (slope), lat/lon, start time, and with limits the logged speed limit; "
          "not the traffic column (contract §8 has none), not the measured speed.\n")
    print("| family | speed limits in the route | segment speed LC | RE (paper) | MARE | trip time: median / p90 "
          "\\|error\\| %, mean signed % | paper Table 3 (80/20): LC / RE |")
    print("|---|---|---|---|---|---|---|")
    for fam in families:
        for limits in (True, False):
            r = twizy_held_out(trips, fam, limits)
            lc, re, mare = paper_metrics(np.concatenate(r["v"]), np.concatenate(r["a"]))
            te = (np.array(r["t_plan"]) - np.array(r["t_drive"])) / np.array(r["t_drive"]) * 100.0
            med, p90 = stats(list(te))
            ref = PAPER_TABLE3.get(fam)
            print(f"| {fam} | {'yes' if limits else 'no'} | {lc:.3f} | {re:.3f} | {mare:.3f} | {med:.1f} / {p90:.1f}, "
                  f"{np.mean(te):+.1f} | {'' if ref is None or not limits else f'{ref[0]} / {ref[1]}'} |")
    # the paper's protocol: a random 80/20 split of the segments, the model predicting whole trips in route order
    # (its smoothing runs along the route), scored on the test segments only
    rng = np.random.default_rng(0)
    test_mask = [rng.random(t.speed.size) < 0.2 for t in trips]
    print("\nThe paper's protocol instead (segments of all trips split 80/20 at random, with limits):\n")
    print(SPEED_HEAD)
    for fam in families:
        x = np.vstack([t.seg[True].features[~m] for t, m in zip(trips, test_mask, strict=True)])
        y = np.concatenate([t.speed[~m] for t, m in zip(trips, test_mask, strict=True)])
        model = SpeedModel(fam).fit(x, y)
        v = np.concatenate([model.predict(t.seg[True].features)[m] for t, m in zip(trips, test_mask, strict=True)])
        a = np.concatenate([t.speed[m] for t, m in zip(trips, test_mask, strict=True)])
        print(speed_row(fam, v, a))
    print(PAPER_NOTE)
    print(f"({time.time() - t0:.0f} s)")


def plots(folder: Path, inside: dict[str, list[bool]], range_err: list[tuple[float, float]]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(9, 3.5))
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2)
    keys = list(inside)
    ax.bar(range(len(keys)), [np.mean(inside[k]) * 100 for k in keys], color="#d9731a")
    ax.axhspan(85, 95, color="#2a9d4a", alpha=0.2, label="goal 85-95 %")
    ax.axhline(90, color="#2a9d4a", lw=0.8)
    ax.set_xticks(range(len(keys)), [k.replace("hybrid at ", "") for k in keys], fontsize=8)
    ax.set_ylabel("trips in [p05, p95] (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    f = np.array([a for a, _ in range_err])
    e = np.array([b for _, b in range_err])
    bx.plot(f * 100 + np.random.default_rng(0).uniform(-1, 1, f.size), e, ".", alpha=0.6, color="#1f3b73")
    bx.axhline(0, color="k", lw=0.6)
    bx.set_xlabel("share of the route driven (%)")
    bx.set_ylabel("remaining range error (%)")
    fig.tight_layout()
    fig.savefig(str(folder / "predict-calibration.png"), dpi=80)
    print(f"figure: {folder / 'predict-calibration.png'}")


if __name__ == "__main__":
    raise SystemExit(main())
