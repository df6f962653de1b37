"""Make the docs' figures and quoted numbers from the commands they describe (`make docs`).

    .venv/bin/python scripts/make_docs.py [--steps walkthrough,catalog,breakdown,elevation,matrix,...] [--work DIR]

Every figure under docs/img, and every number the README, docs/walkthrough.md, docs/diagnose.md,
docs/elevation.md, docs/DESIGN.md (the input matrix) and docs/model.md (the catalog table) quote,
is written here, so they cannot drift from what the commands print. In the Markdown files,
generated text sits between markers and is replaced on every run:

    <!-- docs:begin NAME -->            a block (commands and their output, tables)
    ...
    <!-- docs:end NAME -->
    <!--v:NAME-->177.4<!--/v-->         one number inside a sentence

A marker whose NAME this script does not make is an error (a quoted number without a source). The
steps:

- walkthrough: the paper route with a hidden 150 W load (`biro simulate`, seed 0), diagnosed without
  and with `--add aux_load`; the reports' own figures (docs/img/power-before.png, residual-vs-inputs,
  energy-by-effect, before-after), a headless Chromium screenshot of the report's top
  (report-headline.png; kept as it is, with a warning, when no chromium is installed); also the
  README's quick-start numbers;
- catalog: the parameter table of docs/model.md from `biro effects --json`, and the drive cycles'
  durations and distances for docs/telemetry.md;
- breakdown: `biro breakdown --cycle paper-route [--lossless]` pictures for docs/model.md;
- elevation: the virtual drive over the Bayreuth tile (scripts/virtual_drive.py) through
  `biro elevation`, altitude and slope against the truth (needs the DEM tiles: ../shared/data/dem
  or $BIRO_REAL_DATA/dem, else skipped, saying so);
- matrix: tests/cli/test_input_matrix.py, every `biro` sub-command that reads files against every
  kind of input, and the exit-code table it prints (docs/DESIGN.md);
- detection: bench/study_detection.py (the false-positive rate and detection limits of
  docs/diagnose.md; the longest step, ~2-4 min on two shared cores);
- real: bench/study_real_data.py --skip-loo (docs/img/real-winter.png; needs the TUM trips, else
  skipped, saying so).
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"
DOC_FILES = (
    "README.md",
    "docs/walkthrough.md",
    "docs/diagnose.md",
    "docs/elevation.md",
    "docs/DESIGN.md",
    "docs/model.md",
    "docs/telemetry.md",
)
STEPS = ("walkthrough", "catalog", "breakdown", "elevation", "matrix", "detection", "real")
BIRO = ".venv/bin/biro"  # how the docs show the command; run as this interpreter's `-m biro_core.cli`
HIDDEN_AUX_W = 150
CYCLES = ("ece15", "nedc", "eudc", "wltc1", "wmtc", "wmtc1", "udds", "paper-route")


class Docs:
    """The generated values and blocks, and the Markdown files they go into."""

    def __init__(self) -> None:
        self.values: dict[str, str] = {}
        self.blocks: dict[str, str] = {}
        self.made: set[str] = set()  # names of every step that ran (their markers must be filled)
        self.skipped: dict[str, str] = {}  # step -> why

    def write(self) -> None:
        block_re = re.compile(r"(<!-- docs:begin (\S+) -->\n)(.*?)(<!-- docs:end \2 -->)", re.S)
        value_re = re.compile(r"(<!--v:([\w.-]+)-->)(.*?)(<!--/v-->)")
        unknown: list[str] = []
        for rel in DOC_FILES:
            path = ROOT / rel
            text = path.read_text(encoding="utf-8")

            def block(m: re.Match, rel: str = rel) -> str:
                name = m.group(2)
                if name in self.blocks:
                    return m.group(1) + self.blocks[name].rstrip("\n") + "\n" + m.group(4)
                if not self._skipped(name):
                    unknown.append(f"{rel}: block {name}")
                return m.group(0)

            def value(m: re.Match, rel: str = rel) -> str:
                name = m.group(2)
                if name in self.values:
                    return m.group(1) + self.values[name] + m.group(4)
                if not self._skipped(name):
                    unknown.append(f"{rel}: value {name}")
                return m.group(0)

            new = value_re.sub(value, block_re.sub(block, text))
            if new != text:
                path.write_text(new, encoding="utf-8")
                print(f"  wrote {rel}")
        if unknown:
            raise SystemExit("make_docs: markers nothing here makes (a number without a source): " + "; ".join(unknown))

    def _skipped(self, name: str) -> bool:
        """A marker of a step that did not run (or was skipped) is left as it is."""
        step = name.split("-", 1)[0]
        return step not in self.made or step in self.skipped


def progress(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def biro(args: list[str], cwd: Path) -> tuple[str, str]:
    """Run `biro ARGS` in `cwd`; (stdout, stderr); stops the docs run on a non-zero exit."""
    res = subprocess.run([sys.executable, "-m", "biro_core.cli", *args], cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"make_docs: `biro {' '.join(args)}` exited {res.returncode}: {res.stderr.strip()}")
    return res.stdout, res.stderr


def shown(args: list[str], out: str) -> str:
    """The command as a reader types it, and what it printed, as two Markdown code blocks."""
    return f"```\n{BIRO} {' '.join(shlex.quote(a) for a in args)}\n```\n```\n{out.rstrip()}\n```\n"


# --- figures -----------------------------------------------------------------------------------


def figures(path: Path) -> list[bytes]:
    """The PNGs embedded in a report, in page order."""
    text = path.read_text(encoding="utf-8")
    return [base64.b64decode(b) for b in re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", text)]


def save_small(src: bytes | Path, out: Path, width: int = 800) -> None:
    """Re-encode as a 64-colour PNG at most `width` px wide: a few tens of kB instead of ~100 kB."""
    from PIL import Image

    im = (Image.open(io.BytesIO(src)) if isinstance(src, bytes) else Image.open(src)).convert("RGB")
    if im.width > width:
        im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
    im.quantize(colors=64, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)
    print(f"  wrote {out.relative_to(ROOT)} ({out.stat().st_size // 1024} kB)")


def chromium() -> str | None:
    for name in (os.environ.get("BIRO_CHROMIUM", ""), "chromium", "chromium-browser", "google-chrome"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def screenshot(html: Path, out: Path) -> bool:
    exe = chromium()
    if exe is None:
        return False
    with tempfile.TemporaryDirectory(prefix="biro-docs-chromium-") as prof:
        shot = Path(prof) / "top.png"
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--hide-scrollbars",
               f"--user-data-dir={prof}/p", f"--screenshot={shot}", "--window-size=1000,700", html.resolve().as_uri()]
        subprocess.run(cmd, capture_output=True, timeout=120, check=False)
        if not shot.is_file():
            return False
        save_small(shot, out)
    return True


# --- steps -------------------------------------------------------------------------------------


def html_table(page: str, table_id: str) -> list[list[str]]:
    m = re.search(rf"<table[^>]*\bid='{table_id}'[^>]*>(.*?)</table>", page, re.S)
    rows = re.findall(r"<tr>(.*?)</tr>", m.group(1), re.S) if m else []
    return [[re.sub(r"<.*?>", "", c) for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", r, re.S)] for r in rows]


def fmt_pct(x: float) -> str:
    return f"{x:+.1f} %".replace("-", "−")


def step_walkthrough(work: Path, docs: Docs) -> None:
    sim = ["simulate", "--cycle", "paper-route", "--effect", f"aux_load:power_w={HIDDEN_AUX_W}", "--csv", "ride.csv"]
    plain = ["diagnose", "ride.csv", "--json", "plain.json", "--report", "plain.html"]
    added = ["diagnose", "ride.csv", "--add", "aux_load", "--json", "added.json", "--report", "added.html"]
    quick = ["diagnose", "ride.csv", "--add", "aux_load"]
    out = {}
    for key, args in (("simulate", sim), ("plain", plain), ("added", added)):
        progress(f"walkthrough: biro {' '.join(args)}")
        out[key], _err = biro(args, work)
    docs.blocks["walkthrough-simulate"] = shown(sim, out["simulate"])
    m = re.match(r"paper-route: (\d+) s", out["simulate"])
    if m is None:
        raise SystemExit(f"make_docs: `biro simulate` printed no duration: {out['simulate']}")
    docs.values["walkthrough-sim_s"] = m.group(1)  # also the bundled sample ride's (same route, same cycle)
    docs.blocks["walkthrough-plain"] = shown(plain, out["plain"])
    docs.blocks["walkthrough-added"] = shown(added, out["added"])
    p = json.loads((work / "plain.json").read_text())
    a = json.loads((work / "added.json").read_text())
    page = (work / "plain.html").read_text(encoding="utf-8")
    v = docs.values
    head = dict((r[0], r[1]) for r in html_table(page, "headline-table") if len(r) == 2)
    e_meas = float(head["measured battery energy"].split()[0])
    e_mod = float(head["modeled battery energy"].split()[0])
    v["walkthrough-meas_wh"] = f"{e_meas:.1f}"
    v["walkthrough-model_wh"] = f"{e_mod:.1f}"
    v["walkthrough-err_pct"] = f"{abs(p['fit']['energy_error_pct']):.1f}"
    v["walkthrough-rmse_w"] = f"{p['fit']['rmse_power_w']:.0f}"
    v["walkthrough-rmse_w1"] = f"{p['fit']['rmse_power_w']:.1f}"
    v["walkthrough-duration"] = head["duration"]
    v["walkthrough-distance"] = head["distance"]
    v["walkthrough-kwh100"] = head["consumption, measured"]
    rows = sum(1 for line in (work / "ride.csv").read_text().splitlines() if line and not line.startswith("#")) - 1
    v["walkthrough-rows"] = str(rows)
    speed_bins = p["failures"]["residual_by"]["speed_mps"]
    v["walkthrough-bin0_w"] = f"{speed_bins[0]['mean_residual_w']:.1f}"
    bins = [b["mean_residual_w"] for b in speed_bins]
    v["walkthrough-bin_range"] = f"{min(bins):+.0f} to {max(bins):+.0f} W"
    v["walkthrough-worst"] = ", ".join(f"{w['mean_residual_w']:+.1f}" for w in p["failures"]["worst_stretches"][:3])
    # the energy the report's chart shows, by effect (its own table)
    energy = {r[0]: float(r[1].split()[0]) for r in html_table(page, "energy-table")[1:]}
    for name, wh in energy.items():
        v[f"walkthrough-e_{name}"] = f"{wh:.1f}" if abs(wh) >= 0.05 else f"{wh:.2f}"
    # the candidate table
    lines = ["| effect | significant | fitted | RMSE after | energy error after | ΔBIC | held-out gain |",
             "|---|---|---|---|---|---|---|"]
    from biro_core.effects import effect_class

    for c in p["candidates"]:
        if not c["judged"]:
            lines.append(f"| {c['effect']} | not judged | — | — | — | — | {c['reason']} |")
            continue
        cls = effect_class(c["effect"])
        units = {k: cls.param(k).unit for k in c["params"] or {}}
        fitted = ", ".join(
            f"{k} = {val:.4g}" + ("" if units[k] in ("", "-") else f" {units[k]}") for k, val in c["params"].items()
        )
        bic = f"{c['delta_bic']:+.0f}".replace("-", "−")
        gain = f"{100 * c['heldout_gain']:.1f} %".replace("-", "−")
        lines.append(
            f"| {c['effect']} | {'yes' if c['significant'] else 'no'} | {fitted} | {c['rmse_power_w_after']:.1f} W | "
            f"{fmt_pct(c['energy_error_pct_after'])} | {bic} | {gain} |"
        )
    docs.blocks["walkthrough-candidates"] = "\n".join(lines) + "\n"
    top = p["candidates"][0]
    v["walkthrough-top_w"] = f"{top['params']['power_w']:.1f}"
    v["walkthrough-top_gain"] = f"{100 * top['heldout_gain']:.0f}"
    sig = [c for c in p["candidates"] if c["significant"]]
    v["walkthrough-n_sig"] = {1: "One candidate is", 2: "Two candidates are", 3: "Three candidates are"}.get(
        len(sig), f"{len(sig)} candidates are"
    )
    others = sig[1:]
    v["walkthrough-others_rmse"] = " and ".join(f"{c['rmse_power_w_after']:.0f} W" for c in others) or "—"
    add = a["added"][0]
    v["walkthrough-added_w"] = f"{add['params']['power_w']:.1f}"
    v["walkthrough-added_err"] = fmt_pct(add["energy_error_pct_after"])
    v["walkthrough-added_rmse_before"] = f"{add['rmse_power_w_before']:.1f}"
    v["walkthrough-added_rmse_after"] = f"{add['rmse_power_w_after']:.1f}"
    # README's quick start: the same ride, the command a user types to watch the error fall
    progress("walkthrough: the README's quick-start line")
    q_out, _ = biro(quick, work)
    fell = re.search(r"^added .*?(RMSE .*)$", q_out, re.M)
    if fell is None:
        raise SystemExit(f"make_docs: `biro {' '.join(quick)}` printed no 'added ...: RMSE' line:\n{q_out}")
    v["walkthrough-quick"] = fell.group(1)
    # the reports' figures and the screenshot
    progress("walkthrough: figures")
    fp, fa = figures(work / "plain.html"), figures(work / "added.html")
    save_small(fp[0], IMG / "power-before.png")  # measured vs modeled, default model
    save_small(fp[2], IMG / "residual-vs-inputs.png")
    save_small(fp[3], IMG / "energy-by-effect.png")
    save_small(fa[-1], IMG / "before-after.png")  # the --add report's last figure
    if not screenshot(work / "plain.html", IMG / "report-headline.png"):
        print("  WARNING: no chromium (apt-get install chromium, or BIRO_CHROMIUM=PATH): "
              "docs/img/report-headline.png not regenerated")
    docs.made.add("walkthrough")


def step_catalog(work: Path, docs: Docs) -> None:
    progress("catalog: biro effects --json")
    out, _ = biro(["effects", "--json"], work)
    lines = [
        "| effect | parameter | unit | default | bounds | fitted by diagnosis | meaning |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in json.loads(out)["effects"]:
        if not e["params"]:
            lines.append(f"| `{e['name']}` | — | | | | | {e['summary']} |")
        for p in e["params"]:
            lines.append(
                f"| `{e['name']}` | `{p['name']}` | {p['unit']} | {p['default']:g} | {p['lower']:g} … {p['upper']:g} | "
                f"{'yes' if p['fit'] else 'no'} | {p['meaning']} |"
            )
    docs.blocks["catalog-params"] = "\n".join(lines) + "\n"
    from biro_core.cycles import load_cycle

    rows = ["| cycle | duration | distance | top speed | mean speed while moving |", "|---|---|---|---|---|"]
    for name in CYCLES:
        c = load_cycle(name)
        v = np.asarray(c.speed_mps) * 3.6
        rows.append(
            f"| `{name}` | {c.duration_s:.0f} s | {c.distance_m / 1000:.2f} km | {v.max():.1f} km/h | "
            f"{v[v > 0.5].mean():.1f} km/h |"
        )
    docs.blocks["catalog-cycles"] = "\n".join(rows) + "\n"
    docs.made.add("catalog")


def step_breakdown(work: Path, docs: Docs) -> None:
    for extra, name in ((["--lossless"], "breakdown-lossless.png"), ([], "breakdown-loss-model.png")):
        args = ["breakdown", "--cycle", "paper-route", *extra, "--plot", name]
        progress(f"breakdown: biro {' '.join(args)}")
        biro(args, work)
        save_small(work / name, IMG / name, 900)
    docs.made.add("breakdown")


def data_dir() -> Path | None:
    env = os.environ.get("BIRO_REAL_DATA")
    for d in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "data"]:
        if d.is_dir():
            return d
    return None


def step_elevation(work: Path, docs: Docs) -> None:
    docs.made.add("elevation")
    data = data_dir()
    dem = data / "dem" if data else None
    if dem is None or not (dem / "N49E011.hgt.zip").is_file():
        docs.skipped["elevation"] = "no DEM tile N49E011: set BIRO_REAL_DATA to the shared data folder"
        print(f"  skipped: {docs.skipped['elevation']}")
        return
    progress("elevation: scripts/virtual_drive.py + biro elevation")
    gen = [sys.executable, str(ROOT / "scripts" / "virtual_drive.py"), "--dem", str(dem), "--csv", "bayreuth.csv"]
    res = subprocess.run(gen, cwd=work, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"make_docs: scripts/virtual_drive.py exited {res.returncode}: {res.stderr.strip()}")
    args = ["elevation", "bayreuth.csv", "--dem", str(dem), "--csv", "bayreuth_slope.csv", "--plot", "bayreuth.png"]
    _out, err = biro(args, work)
    from biro_core.telemetry import read_telemetry

    got = read_telemetry(work / "bayreuth_slope.csv")
    c = got.columns
    moving = c["speed_mps"] > 0.05
    slope_rmse = float(np.sqrt(np.mean((c["slope"] - c["true_slope"])[moving] ** 2)))
    alt_rmse = float(np.sqrt(np.mean((c["altitude_m"] - c["true_altitude_m"]) ** 2)))
    v = docs.values
    v["elevation-alt_range"] = f"{np.min(c['altitude_m']):.0f}–{np.max(c['altitude_m']):.0f} m"
    v["elevation-alt_rmse"] = f"{alt_rmse:.2f} m"
    v["elevation-slope_rmse"] = f"{slope_rmse:.4f}"
    v["elevation-slope_rms"] = f"{float(np.sqrt(np.mean(c['true_slope'][moving] ** 2))):.3f}"
    v["elevation-max_slope"] = f"{100 * float(np.max(np.abs(c['true_slope']))):.1f} %"
    v["elevation-drive"] = res.stdout.strip().split(": ", 1)[1]
    docs.blocks["elevation-check"] = (
        "```\n"
        f"altitude {v['elevation-alt_range']} (RMSE {v['elevation-alt_rmse']} against the tile), slope RMSE "
        f"{v['elevation-slope_rmse']} against a true slope RMS of {v['elevation-slope_rms']} "
        f"(steepest {v['elevation-max_slope']})\n```\n"
    )
    if err.strip():
        print("  biro elevation said: " + err.strip().replace("\n", "\n  "))
    save_small(work / "bayreuth.png", IMG / "elevation-bayreuth.png", 900)


def step_matrix(work: Path, docs: Docs) -> None:
    progress("matrix: pytest tests/cli/test_input_matrix.py -s")
    test = str(ROOT / "tests" / "cli" / "test_input_matrix.py")
    cmd = [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", test]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    (work / "input_matrix.txt").write_text(res.stdout + res.stderr)
    m = re.search(r"^command × input.*?\n(?=\n)", res.stdout, re.M | re.S)
    summary = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else "no output"
    summary = re.sub(r" in [\d.]+s( \(.*?\))?", "", summary.strip("= "))  # the counts, not the run time
    if res.returncode != 0 or m is None:
        raise SystemExit(f"make_docs: the input matrix failed ({summary}); see {work / 'input_matrix.txt'}")
    docs.blocks["matrix-table"] = "```\n" + m.group(0).rstrip() + f"\n```\n({summary})\n"
    docs.made.add("matrix")


def step_detection(work: Path, docs: Docs) -> None:
    progress("detection: bench/study_detection.py (the longest step)")
    res = subprocess.run([sys.executable, str(ROOT / "bench" / "study_detection.py")], capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"make_docs: bench/study_detection.py exited {res.returncode}: {res.stderr.strip()[-500:]}")
    (work / "study_detection.txt").write_text(res.stdout)
    text = res.stdout
    m = re.search(r"false positives: (\d+) of (\d+) clean rides \(([\d.]+) %\)", text)
    v = docs.values
    if m:
        v["detection-fp"] = f"{m.group(1)} significant candidates in {m.group(2)} rides"
        v["detection-fp_pct"] = f"{float(m.group(3)):.0f} %"
    found = re.findall(r"^\s+(\w+)\s+(\w+)=(\S+)\s+found in (\d+)/(\d+)", text, re.M)
    line = re.search(r"smallest magnitude found in every seed: (.*)", text)
    limits = dict(re.findall(r"(\w+) \w+=([\d.]+)", line.group(1))) if line else {}
    units = {"aux_load": "W", "wind": "m/s", "extra_mass": "kg"}
    for effect in ("aux_load", "wind", "extra_mass"):
        rows = [(float(val), int(k), int(n)) for e, _p, val, k, n in found if e == effect]
        if effect in limits:
            v[f"detection-{effect}"] = f"{limits[effect]} {units[effect]}"
        below = [r for r in rows if effect in limits and r[0] < float(limits[effect])]
        if below:
            b = max(below)
            v[f"detection-{effect}_below"] = f"{b[0]:g} {units[effect]}: {b[1]}/{b[2]}"
    kept = "\n".join(line for line in text.rstrip().splitlines() if not line.startswith("study time"))
    docs.blocks["detection-output"] = "```\n" + kept + "\n```\n"  # without its run time: no churn
    docs.made.add("detection")


def step_real(work: Path, docs: Docs) -> None:
    docs.made.add("real")
    data = data_dir()
    if data is None or not (data / "bmw_i3_tum").is_dir():
        docs.skipped["real"] = "no TUM trips: set BIRO_REAL_DATA to the shared data folder"
        print(f"  skipped: {docs.skipped['real']}")
        return
    progress("real: bench/study_real_data.py --skip-loo (docs/img/real-winter.png)")
    cmd = [sys.executable, str(ROOT / "bench" / "study_real_data.py"), "--skip-loo", "--work", str(work / "real")]
    res = subprocess.run(cmd, capture_output=True, text=True)
    (work / "study_real_data.txt").write_text(res.stdout + res.stderr)
    if res.returncode != 0:
        raise SystemExit(f"make_docs: bench/study_real_data.py exited {res.returncode}: {res.stderr.strip()[-500:]}")
    print(f"  tables in {work / 'study_real_data.txt'} (docs/real-data.md quotes them)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", default=",".join(STEPS), help=f"comma-separated subset of {','.join(STEPS)}")
    ap.add_argument("--work", default=str(ROOT / "out" / "docs"), help="scratch folder (default out/docs)")
    args = ap.parse_args(argv)
    steps = [s.strip() for s in args.steps.split(",") if s.strip()]
    bad = [s for s in steps if s not in STEPS]
    if bad:
        ap.error(f"unknown step(s) {', '.join(bad)}; choose from {', '.join(STEPS)}")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    docs = Docs()
    t0 = time.perf_counter()
    fns = {
        "walkthrough": step_walkthrough,
        "catalog": step_catalog,
        "breakdown": step_breakdown,
        "elevation": step_elevation,
        "matrix": step_matrix,
        "detection": step_detection,
        "real": step_real,
    }
    for i, step in enumerate(steps, 1):
        t = time.perf_counter()
        progress(f"step {i}/{len(steps)}: {step}")
        fns[step](work, docs)
        print(f"  {step}: {time.perf_counter() - t:.0f} s", flush=True)
    progress("writing the generated blocks and numbers into the docs")
    docs.write()
    for step, why in docs.skipped.items():
        print(f"skipped {step}: {why} (its figures and numbers are left as they were)")
    progress(f"make docs: done in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
