"""The diagnosis workflow on the real BMW i3 trips (TUM dataset), step by step, with the `biro` commands.

    .venv/bin/python bench/study_real_data.py [--work DIR] [--write-profile] [--skip-loo]

1. convert the 27 trips (`biro import --preset tum-bmw-i3`, with and without `--no-aux`);
2. calibrate the start profile (Argonne coast-down + drive-train guesses) on the summer trips A01–A16
   (`biro fit`), logged heating + A/C given as a known load;
3. diagnose the winter trips B02–B20 with that summer profile (`biro diagnose`, per trip) and jointly
   (`biro_core.diagnose.diagnose_rides`): energy error, the missing effect named;
4. add it (`biro fit B… --add cold_road_load --free cold_road_load`) and show the winter error after;
5. heating hidden: the winter trips converted with `--no-aux`, diagnosed with the final profile: is
   aux_load the top significant candidate, and how close is its power to the logged heating + A/C?
6. accuracy on trips not used for calibration: leave-one-out over all 27 (each trip predicted by the
   profile calibrated on the other 26), energy_error_pct with aux_power_w given;
7. the final profile, calibrated on all 27 (`--write-profile` writes it to WORK/bmw_i3.yaml; the bundled profile
   has since taken its road load from the motor-torque log, bench/study_roadload.py, docs/roadload.md).

Reads the data from ../shared/data or $BIRO_REAL_DATA. Prints every table; docs/real-data.md quotes them.
Reference figures (issue 4): NREL FASTSim 3.1 median |error| 6.9–7.9 %, p90 15 %; a simple calibrated model
with a cold road-load term 3.5 % / 9.4 %.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from biro_core.cli import main as biro  # noqa: E402
from biro_core.diagnose import diagnose_rides  # noqa: E402
from biro_core.fit import fit_profile  # noqa: E402
from biro_core.importers import MIN_PARKED_S, MIN_STANDBY_W, parked_standby_draw  # noqa: E402
from biro_core.model import Model  # noqa: E402
from biro_core.profile import load_profile  # noqa: E402
from biro_core.residuals import energy_error_pct, terminal_power  # noqa: E402
from biro_core.ride import load_ride, prepare_ride  # noqa: E402

sys.path.insert(0, str(ROOT / "tests" / "realdata"))
from i3_trips import FREE_SUMMER, START_EFFECTS, START_MODEL, SUMMER, WINTER  # noqa: E402  (one list, tests and study)

# what the summer calibration may change: the aerodynamic term C of the real-world road load, the effective
# inertia and the drive train's loss map. A and B stay Argonne's: on city trips f0·v and the loss map's
# constant c0 cannot be told apart (a free f0 runs to 0 N while c0 takes its power), and the coast-down
# measured them where nothing else could (FREE_SUMMER in tests/realdata/i3_trips.py)
FREE_FINAL = FREE_SUMMER + ["cold_road_load"]


def data_dir() -> Path:
    env = os.environ.get("BIRO_REAL_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data"
    if not (base / "bmw_i3_tum").is_dir():
        raise SystemExit(f"real data absent: set BIRO_REAL_DATA (looked in {base})")
    return base / "bmw_i3_tum"


def quiet(argv: list[str]) -> tuple[int, str]:
    """Run a biro command, keep its stdout for the log, drop its progress lines."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = biro(argv)
    if rc != 0:
        raise SystemExit(f"biro {' '.join(argv)} failed ({rc}): {err.getvalue().strip()}")
    return rc, out.getvalue()


def convert(work: Path) -> None:
    src = data_dir()
    for trip in SUMMER + WINTER:
        for suffix, extra in (("", []), ("_noaux", ["--no-aux"])):
            out = work / f"{trip}{suffix}.csv"
            if not out.exists():
                quiet(["import", str(src / f"{trip}.csv.gz"), "--preset", "tum-bmw-i3", *extra, "--csv", str(out)])


def start_profile(work: Path) -> Path:
    data = load_profile("bmw_i3").to_dict()
    data["model"], data["effects"] = list(START_MODEL), json.loads(json.dumps(START_EFFECTS))
    data["description"] = "BMW i3: Argonne coast-down + drive-train guesses (start of the calibration)"
    path = work / "start.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")
    return path


def free_args(free: list[str]) -> list[str]:
    return [a for f in free for a in ("--free", f)]


def rides(work: Path, trips: list[str], profile, suffix: str = "") -> list[tuple[str, object]]:
    return [(t, prepare_ride(load_ride(work / f"{t}{suffix}.csv"), profile)) for t in trips]


def stats(errs) -> str:
    e = np.asarray(list(errs), dtype=float)
    a = np.abs(e)
    return f"median {np.median(e):+.1f} %, median |e| {np.median(a):.1f} %, p90 |e| {np.percentile(a, 90):.1f} %"


def table(title: str, head: list[str], rows: list[list]) -> None:
    print(f"\n### {title}\n")
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---" for _ in head) + "|")
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")


# the simple calibrated model of the reference, on our data and pipeline: constant drive-train
# efficiencies + idle power, coast-down road load with free A and C, a cold road-load term
SIMPLE_MODEL = ["inertia", "road_load", "grade", "drive_efficiency", "battery_resistance", "regen", "cold_road_load"]
FREE_SIMPLE = ["drive_efficiency", "road_load.f0_n", "road_load.f2_n_s2_per_m2", "cold_road_load"]


def leave_one_out(work: Path, base_profile: Path, trips: list[str], simple: bool = False) -> dict[str, float]:
    """Each trip predicted by the final structure (or the simple one) calibrated on the other trips."""
    from biro_core.fit import parse_free

    prof = load_profile(str(base_profile))
    all_rides = rides(work, trips, prof)
    if simple:
        model = Model(prof, SIMPLE_MODEL, {"inertia": {"rotating_mass_factor": 1.05}, **START_EFFECTS})
        free = parse_free(model, FREE_SIMPLE)
    else:
        model = Model(prof).with_effect("cold_road_load")
        free = parse_free(model, FREE_FINAL)
    out = {}
    for i, (name, ride) in enumerate(all_rides):
        train = all_rides[:i] + all_rides[i + 1 :]
        fitted = fit_profile(model, train, free).model
        out[name] = energy_error_pct(ride, terminal_power(fitted, ride.inputs))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/biro-real", help="folder for the converted trips and profiles")
    ap.add_argument("--write-profile", action="store_true",
                    help="write the final profile to WORK/bmw_i3.yaml (the bundled one is study_roadload.py's)")
    ap.add_argument("--skip-loo", action="store_true", help="skip the 27 leave-one-out calibrations (~2 min)")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    convert(work)
    start = start_profile(work)
    print(f"converted 27 trips into {work} ({time.time() - t0:.0f} s)")

    # 2. summer calibration
    summer = work / "summer.yaml"
    csv = lambda trips, s="": [str(work / f"{t}{s}.csv") for t in trips]  # noqa: E731
    _rc, log = quiet(["fit", *csv(SUMMER), "--profile", str(start), *free_args(FREE_SUMMER),
                      "--out", str(summer), "--name", "bmw_i3_summer"])
    print(f"\n## 2. Summer calibration\n\n    biro fit TripA01.csv … TripA16.csv --profile start.yaml "
          f"{' '.join(free_args(FREE_SUMMER))} --out summer.yaml\n")
    print("\n".join("    " + line for line in log.strip().splitlines()))
    p_summer = load_profile(str(summer))
    m_summer = Model(p_summer)

    # 3. winter diagnosis with the summer profile, per trip
    rows, base_err = [], {}
    for trip in WINTER:
        out = work / f"{trip}.summer.json"
        quiet(["diagnose", str(work / f"{trip}.csv"), "--profile", str(summer), "--json", str(out)])
        d = json.loads(out.read_text())
        sig = [c for c in d["candidates"] if c["significant"]]
        base_err[trip] = d["fit"]["energy_error_pct"]
        top = sig[0] if sig else None
        tel_t = load_ride(work / f"{trip}.csv").column("ambient_temp_c")
        rows.append([trip, f"{np.nanmean(tel_t):.1f}", f"{d['fit']['energy_error_pct']:+.1f}",
                     f"{d['fit']['rmse_power_w']:.0f}", top["effect"] if top else "—",
                     ", ".join(f"{k}={v:.4g}" for k, v in top["params"].items()) if top else "",
                     f"{top['energy_error_pct_after']:+.1f}" if top else "",
                     ", ".join(c["effect"] for c in sig[1:3])])
    table("3a. Winter trips, summer profile: `biro diagnose TripBxx.csv --profile summer.yaml --json …`",
          ["trip", "T °C", "energy error %", "RMSE W", "top significant", "its fit", "error after %", "next"], rows)
    print(f"\nwinter energy error of the summer profile: {stats(base_err.values())}")
    named = [r[4] for r in rows]
    print("top candidate per trip: " + ", ".join(f"{n}: {named.count(n)}" for n in sorted(set(named))))

    # 3b. joint
    winter_rides = rides(work, WINTER, p_summer)
    joint = diagnose_rides(winter_rides, m_summer)  # what `biro fit B… --profile summer.yaml --rank` prints
    table("3b. Winter trips jointly: `biro fit TripB02.csv … TripB20.csv --profile summer.yaml --rank`",
          ["candidate", "significant", "params", "ΔBIC", "held-out gain", "rides better held out",
           "median error after %"],
          [[c.effect, c.significant, ", ".join(f"{k}={v:.4g}" for k, v in c.params.items()), f"{c.delta_bic:.0f}",
            f"{100 * c.heldout_gain:.1f} %", f"{c.rides_improved_heldout}/{c.rides_judged}",
            f"{np.median(list(c.energy_error_pct_after.values())):+.1f}"] for c in joint])

    # 4. add the named effect
    named_joint = joint[0].effect if joint and joint[0].significant else "cold_road_load"
    winter = work / "winter.yaml"
    _rc, log = quiet(["fit", *csv(WINTER), "--profile", str(summer), "--add", named_joint, "--free", named_joint,
                      "--out", str(winter)])
    print(f"\n## 4. Adding {named_joint}\n\n    biro fit TripB02.csv … TripB20.csv --profile summer.yaml "
          f"--add {named_joint} --free {named_joint} --out winter.yaml\n")
    print("\n".join("    " + line for line in log.strip().splitlines()))
    m_w = Model(load_profile(str(winter)))
    after = {n: energy_error_pct(r, terminal_power(m_w, r.inputs)) for n, r in winter_rides}
    print(f"\nwinter energy error after adding {named_joint}: {stats(after.values())} "
          f"(before: {stats(base_err.values())})")

    # 7. final profile on all 27 (needed by 5)
    final = work / "final.yaml"
    _rc, log = quiet(["fit", *csv(SUMMER + WINTER), "--profile", str(summer), "--add", "cold_road_load",
                      *free_args(FREE_FINAL), "--out", str(final), "--name", "bmw_i3"])
    print(f"\n## 7. Final profile, all 27 trips\n\n    biro fit TripA01.csv … TripB20.csv --profile summer.yaml "
          f"--add cold_road_load {' '.join(free_args(FREE_FINAL))} --out final.yaml --name bmw_i3\n")
    print("\n".join("    " + line for line in log.strip().splitlines()))

    # 5. heating hidden
    rows, ok, aux_pairs = [], 0, {}
    for trip in WINTER:
        out = work / f"{trip}.noaux.json"
        quiet(["diagnose", str(work / f"{trip}_noaux.csv"), "--profile", str(final), "--json", str(out)])
        d = json.loads(out.read_text())
        logged_tel = load_ride(work / f"{trip}.csv")
        aux = logged_tel.column("aux_power_w")
        t = logged_tel.column("t_s")
        logged = float(np.trapezoid(np.nan_to_num(aux), t) / (t[-1] - t[0]))
        sig = [c for c in d["candidates"] if c["significant"]]
        al = next((c for c in d["candidates"] if c["effect"] == "aux_load"), None)
        fitted = al["params"].get("power_w", float("nan")) if al else float("nan")
        err = fitted - logged
        aux_pairs[trip] = (logged, fitted)
        good = abs(err) <= max(0.3 * logged, 350.0)
        ok += good and bool(sig) and sig[0]["effect"] == "aux_load"
        rows.append([trip, sig[0]["effect"] if sig else "—", f"{logged:.0f}", f"{fitted:.0f}", f"{err:+.0f}",
                     f"{100 * err / logged:+.0f} %", "yes" if good else "NO", f"{d['fit']['energy_error_pct']:+.1f}",
                     f"{al['energy_error_pct_after']:+.1f}" if al else ""])
    table("5. Heating hidden: `biro diagnose TripBxx_noaux.csv --profile final.yaml`",
          ["trip", "top significant", "logged heating + A/C W", "aux_load fitted W", "error W", "error %",
           "within max(30 %, 350 W)", "energy error %", "after aux_load %"], rows)
    print(f"\naux_load top and within max(30 %, 350 W) on {ok} of {len(WINTER)} trips")

    # 6. leave-one-out
    if not args.skip_loo:
        t1 = time.time()
        loo = leave_one_out(work, start, SUMMER + WINTER)
        simple = leave_one_out(work, start, SUMMER + WINTER, simple=True)
        trust = {t: aux_trust(work, t) for t in SUMMER + WINTER}
        table("6. Leave-one-out over all 27 trips (calibrated on the other 26 from the start profile, aux given)",
              ["trip", "energy error % (bmw_i3 structure)", "simple model %", "logged aux"],
              [[n, f"{e:+.1f}", f"{simple[n]:+.1f}", trust[n] or "plausible"] for n, e in loo.items()])
        for tag, errs in (("bmw_i3 structure", loo), ("simple model", simple)):
            a = np.abs(np.array(list(errs.values())))
            ok = np.abs(np.array([e for n, e in errs.items() if not trust[n]]))
            print(f"\nleave-one-out, {tag}: median |error| {np.median(a):.1f} %, p90 {np.percentile(a, 90):.1f} %, "
                  f"mean {np.mean(a):.1f} %; on the {ok.size} trips with plausible logged aux: median "
                  f"{np.median(ok):.1f} %, p90 {np.percentile(ok, 90):.1f} %. Reference: FASTSim 3.1 6.9–7.9 % / 15 %, "
                  f"simple calibrated cold road-load model 3.5 % / 9.4 %; ratio median {np.median(a) / 3.5:.2f}, "
                  f"p90 {np.percentile(a, 90) / 9.4:.2f}")
        print(f"({time.time() - t1:.0f} s)")

    plot(ROOT / "docs" / "img" / "real-winter.png", base_err, after, aux_pairs)
    if args.write_profile:
        # not over the bundled profile: its road load now comes from the torque log (docs/roadload.md)
        write_profile(final, work / "bmw_i3.yaml")
    print(f"\ntotal {time.time() - t0:.0f} s")
    return 0


def plot(path: Path, before: dict, after: dict, aux: dict) -> None:
    """Winter energy error before/after the named effect; hidden heating: fitted aux_load against the log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    x = np.arange(len(before))
    a1.bar(x - 0.2, list(before.values()), 0.4, label="summer profile")
    a1.bar(x + 0.2, [after[k] for k in before], 0.4, label="+ cold_road_load (fitted jointly)")
    a1.axhspan(-5, 5, color="0.9", zorder=0)
    a1.set_xticks(x, [k[4:] for k in before])
    a1.set_ylabel("energy error, % of measured")
    a1.set_title("Winter trips (heating given)")
    a1.legend(fontsize=8)
    lg = np.array([v[0] for v in aux.values()])
    ft = np.array([v[1] for v in aux.values()])
    a2.plot(lg, ft, "o")
    for k, (u, v) in aux.items():
        a2.annotate(k[4:], (u, v), fontsize=7)
    g = np.linspace(0, lg.max() * 1.1, 10)
    a2.plot(g, g, "k-", lw=0.8)
    a2.fill_between(g, g - np.maximum(0.3 * g, 350), g + np.maximum(0.3 * g, 350), color="0.9")
    a2.set_xlabel("logged heating + A/C, mean W")
    a2.set_ylabel("aux_load fitted by biro diagnose, W")
    a2.set_title("Winter trips, heating hidden (--no-aux)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"wrote {path}")


MAX_STANDBY_W = 1200.0  # parked, more than this above the logged aux: an unlogged load (A13's heater)


def aux_trust(work: Path, trip: str) -> str:
    """'' when the logged aux fits the battery power while parked, else why not (a data check, no model fit):
    parked, battery − logged aux is the car's own standby draw (468–591 W wherever the heating log is
    verified), measured by the importer's own `parked_standby_draw`."""
    tel = load_ride(work / f"{trip}.csv")
    if "left out" in tel.meta.get("aux_source", ""):
        return "heating channel dropped by the importer"
    parked_s, bat_w, aux_w = parked_standby_draw(tel)
    if parked_s < MIN_PARKED_S:
        return ""
    standby_w = bat_w - aux_w
    if standby_w < MIN_STANDBY_W:
        return f"standby draw under the logged aux {standby_w:.0f} W while parked (< {MIN_STANDBY_W:.0f} W)"
    if standby_w > MAX_STANDBY_W:
        return f"battery {standby_w:.0f} W above the logged aux while parked"
    return ""


def write_profile(final: Path, dest: Path) -> None:
    """The bundled profile: the calibrated values with the header that says where they come from."""
    text = final.read_text(encoding="utf-8")
    desc = "description: BMW i3 60 Ah (BEV, 125 kW), real-world road load, drive-train loss map, cold road load"
    body = "\n".join(
        desc if line.startswith("description:") else line for line in text.splitlines() if not line.startswith("#")
    )
    calib = "\n".join(line for line in text.splitlines() if line.startswith("#"))
    head = (
        "# BMW i3 (2014-2016, 60 Ah, 125 kW), for the real trips of the TUM dataset (Steinstraeter et al.,\n"
        "# IEEE DataPort 2020, CC BY 4.0). Start: Argonne National Laboratory's coast-down targets\n"
        "# (Downloadable Dynamometer Database: A = 105.0 N, B = 6.600 N/(m/s), C = 0.2604 N/(m/s)^2 at a\n"
        "# test weight of 1443 kg) and guesses for the drive train; calibrated with bench/study_real_data.py\n"
        "# (docs/real-data.md: the steps, the commands, the errors on held-out trips).\n"
    )
    dest.write_text(head + calib + "\n" + body + "\n", encoding="utf-8")
    print(f"wrote {dest}")


if __name__ == "__main__":
    raise SystemExit(main())
