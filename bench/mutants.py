"""Named-mutant run: small deliberate bugs in src/, and which test catches each (issue 9, item 9).

Each mutant is one textual edit of one source file (a regular expression that must match exactly
once, and its replacement). For each, src/ is copied to a temporary folder, the edit is applied
there (the working tree is never touched: other people test it meanwhile), and the chosen tests run
with PYTHONPATH=<copy>/src, which shadows the editable install (a .pth to the working tree's src/),
in this process's pytest and in every `python -m biro_core.cli` the tests start. A mutant is
*killed* when a test fails (the first failing test is named), *survived* when all pass. The baseline
(the copy, no edit) must pass first, or nothing else means anything.

    .venv/bin/python bench/mutants.py                    # all mutants, each on its own tests
    .venv/bin/python bench/mutants.py --only grade_sign,any_fold --timeout 300
    .venv/bin/python bench/mutants.py --tests tests/diagnose   # every mutant against tests/diagnose only
    .venv/bin/python bench/mutants.py --matrix --no-baseline   # each test file alone: which ones catch what
    .venv/bin/python bench/mutants.py --list

Exit status 0 when the baseline passes and no mutant of kind physics, sign or gate survives.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PHYSICS_TESTS = [
    "tests/core/test_physics.py",
    "tests/core/test_simulate.py",
    "tests/diagnose/test_reference_rides.py",
    "tests/diagnose/test_hidden_effects.py",
]
GATE_TESTS = ["tests/diagnose/test_reference_rides.py", "tests/diagnose/test_hidden_effects.py"]
MUST_DIE = {"physics", "sign", "gate"}


@dataclass
class Mutant:
    """One small bug: `pattern` (a regex, must match exactly once in `path`) becomes `replacement`."""

    name: str
    kind: str  # physics | sign | gate | extra
    path: str  # relative to the project root
    pattern: str
    replacement: str
    what: str
    tests: list[str] = field(default_factory=lambda: list(PHYSICS_TESTS))


MUTANTS = [
    # --- the effects scaled or flipped -----------------------------------------------------------
    Mutant("rolling_x1.05", "physics", "src/biro_core/effects.py",
           r"return (cx\.road_load_factor \* cx\.mass_kg \* cx\.g \* p\[\"c_r\"\])",
           r"return 1.05 * \1", "rolling resistance × 1.05"),
    Mutant("grade_sign", "sign", "src/biro_core/effects.py",
           r"return (cx\.mass_kg \* cx\.g \* ops\.sin\(cx\.alpha\))",
           r"return -\1", "grade force sign flipped (a climb pushes)"),
    Mutant("aero_x1.05", "physics", "src/biro_core/effects.py",
           r"return (cx\.road_load_factor \* 0\.5 \* st\.air_density)",
           r"return 1.05 * \1", "aerodynamic drag × 1.05"),
    Mutant("regen_soc_limit_95", "physics", "src/biro_core/profiles/biro.yaml",
           r"soc_limit: 0\.85\b", "soc_limit: 0.95", "recuperation allowed up to SOC 95 % (contract: < 85 %)"),
    Mutant("regen_gate_flipped", "sign", "src/biro_core/effects.py",
           r"ops\.lt\(st\.soc, p\[\"soc_limit\"\]\)", 'ops.gt(st.soc, p["soc_limit"])',
           "recuperation only ABOVE the SOC limit"),
    Mutant("battery_resistance_sign", "sign", "src/biro_core/battery.py",
           r"voltage = v_oc - current \* r\b", "voltage = v_oc + current * r",
           "terminal voltage rises with discharge current"),
    Mutant("recuperation_loss_sign", "sign", "src/biro_core/model.py",
           r"ops\.minimum\(0\.0, p_mech \+ loss\)", "ops.minimum(0.0, p_mech - loss)",
           "motor losses credited (not charged) while recuperating"),
    # --- the significance gates loosened (src/biro_core/diagnose.py) ----------------------------
    Mutant("dbic_threshold_-1", "gate", "src/biro_core/diagnose.py",
           r"DELTA_BIC_MAX\s*=\s*-10\.0", "DELTA_BIC_MAX = -1.0", "ΔBIC threshold −1 instead of −10",
           list(GATE_TESTS)),
    Mutant("dbic_off", "gate", "src/biro_core/diagnose.py",
           r"\(\s*delta_bic\s*<\s*DELTA_BIC_MAX\s+or\s+strong_heldout\s*\)", "(True or strong_heldout)",
           "ΔBIC switched off", list(GATE_TESTS)),
    Mutant("heldout_gain_negative", "gate", "src/biro_core/diagnose.py",
           r"and\s+cv_gain\s*>=\s*CV_GAIN_MIN", "and cv_gain >= -1.0",
           "held-out gain allowed to be anything (even negative)", list(GATE_TESTS)),
    Mutant("any_fold", "gate", "src/biro_core/diagnose.py",
           r"and\s+all\(folds_ok\)", "and any(folds_ok)", "both folds -> any fold", list(GATE_TESTS)),
    Mutant("matters_removed", "gate", "src/biro_core/diagnose.py",
           r"and\s+matters\b(?=\s*\n\s*and not dead)", "and True", "the 'it matters' gate removed",
           list(GATE_TESTS)),
    # --- cheap extras, reported but not part of the goal ------------------------------------------
    Mutant("strong_heldout_off", "extra", "src/biro_core/diagnose.py",
           r"strong_heldout\s*=\s*cv_gain\s*>=\s*CV_GAIN_STRONG", "strong_heldout = False",
           "the 'or a held-out gain ≥ 10 %' arm removed (real trips rely on it)", list(GATE_TESTS)),
]


def copy_src(dest: Path) -> Path:
    """src/ of the working tree, copied (no caches, no egg-info)."""
    shutil.copytree(ROOT / "src", dest / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc"))
    return dest / "src"


def apply(mutant: Mutant, root: Path) -> None:
    """Apply the edit to the copy under `root`; refuse unless the pattern occurs exactly once."""
    path = root / mutant.path
    text = path.read_text(encoding="utf-8")
    found = len(re.findall(mutant.pattern, text))
    if found != 1:
        raise LookupError(f"{mutant.path}: pattern of {mutant.name} occurs {found} times (must be 1)")
    path.write_text(re.sub(mutant.pattern, mutant.replacement, text, count=1), encoding="utf-8")


def run_tests(src: Path, tests: list[str], timeout_s: float) -> tuple[str, str, float, str]:
    """(status, first failing test id, seconds, tail of output) for pytest on `tests` against `src`."""
    env = dict(os.environ, PYTHONPATH=str(src), PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", *tests, "-x", "-q", "-p", "no:cacheprovider"]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the pytest we started and its children, nothing else
        out, _ = proc.communicate()
        return "timeout", "", time.monotonic() - t0, out[-800:]
    secs = time.monotonic() - t0
    m = re.search(r"^(?:FAILED|ERROR) (\S+)", out, re.M)
    if proc.returncode == 0:
        return "survived", "", secs, out[-300:]
    why = re.search(r"^>\s+(assert .*)$", out, re.M)  # the failing assertion's source line
    return "killed", m.group(1) if m else f"(pytest exit {proc.returncode})", secs, why.group(1)[:110] if why else ""


def check_shadowing(src: Path) -> None:
    """The copy, not the working tree, is what the tests import."""
    env = dict(os.environ, PYTHONPATH=str(src))
    got = subprocess.run([sys.executable, "-c", "import biro_core; print(biro_core.__file__)"], env=env, cwd=ROOT,
                         capture_output=True, text=True).stdout.strip()
    if not got.startswith(str(src)):
        raise SystemExit(f"PYTHONPATH={src} does not shadow the installed biro_core (imported {got})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="", help="comma-separated mutant names (default: all)")
    ap.add_argument("--tests", nargs="+", default=None, help="run these test paths for every mutant")
    ap.add_argument("--timeout", type=float, default=240.0, help="seconds per mutant (default 240)")
    ap.add_argument("--list", action="store_true", help="list the mutants (and whether each applies) and exit")
    ap.add_argument("--no-baseline", action="store_true", help="skip the baseline run")
    ap.add_argument("--matrix", action="store_true",
                    help="run each test file on its own for every mutant: which files catch which mutant")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or m.name in args.only.split(",")]
    if args.list:
        for m in MUTANTS:
            found = len(re.findall(m.pattern, (ROOT / m.path).read_text(encoding="utf-8")))
            print(f"{m.name:26s} {m.kind:8s} {m.path:34s} {'ok' if found == 1 else f'PATTERN x{found}':12s} {m.what}")
        return 0
    rows: list[tuple[str, str, str, str, float]] = []
    matrix: list[tuple[str, str, dict[str, str]]] = []
    with tempfile.TemporaryDirectory(prefix="biro-mutants-") as tmp:
        base_dir = Path(tmp) / "baseline"
        src = copy_src(base_dir)
        check_shadowing(src)
        if not args.no_baseline:
            tests = args.tests or sorted({t for m in chosen for t in m.tests}, key=PHYSICS_TESTS.index)
            print(f"[baseline] {' '.join(tests)} ...", flush=True)
            status, first, secs, tail = run_tests(src, tests, args.timeout * 2)
            print(f"[baseline] {'passed' if status == 'survived' else status} {first} ({secs:.0f} s)", flush=True)
            if status != "survived":
                print(tail)
                return 2
            rows.append(("baseline", "-", "passed", "", secs))
        for i, m in enumerate(chosen, 1):
            work = Path(tmp) / f"m{i}"
            copy_src(work)
            # the mutant's path is relative to the project root; the copy holds src/ only
            try:
                apply(m, work)
            except LookupError as exc:
                print(f"[{i}/{len(chosen)}] {m.name}: NOT APPLIED: {exc}", flush=True)
                rows.append((m.name, m.kind, "not-applied", str(exc), 0.0))
                continue
            tests = args.tests or m.tests
            if args.matrix:
                cells = []
                for path in tests:
                    status, first, secs, _why = run_tests(work / "src", [path], args.timeout)
                    cells.append("K" if status == "killed" else status[0].upper())
                    print(f"[{i}/{len(chosen)}] {m.name} x {path}: {status} {first} ({secs:.0f} s)", flush=True)
                matrix.append((m.name, m.kind, dict(zip(tests, cells))))
                shutil.rmtree(work, ignore_errors=True)
                continue
            print(f"[{i}/{len(chosen)}] {m.name} ({m.what}) ...", flush=True)
            status, first, secs, why = run_tests(work / "src", tests, args.timeout)
            print(f"[{i}/{len(chosen)}] {m.name}: {status} {first} ({secs:.0f} s)", flush=True)
            if status == "killed" and why:
                print(f"        {why}", flush=True)
            rows.append((m.name, m.kind, status, first, secs))
            shutil.rmtree(work, ignore_errors=True)
    if args.matrix:
        files = list(dict.fromkeys(f for _n, _k, c in matrix for f in c))
        print("\nK = killed by that file alone, S = survived it, T = timeout, - = not run")
        print(f"| {'mutant':26s} | " + " | ".join(Path(f).stem for f in files) + " |")
        print("|---|" + "---|" * len(files))
        for name, _kind, cells in matrix:
            print(f"| {name:26s} | " + " | ".join(cells.get(f, "-") for f in files) + " |")
        return 0
    print()
    print(f"| {'mutant':26s} | {'kind':7s} | {'result':11s} | first failing test | s |")
    print(f"|{'-' * 28}|{'-' * 9}|{'-' * 13}|---|---|")
    for name, kind, status, first, secs in rows:
        print(f"| {name:26s} | {kind:7s} | {status:11s} | {first} | {secs:.0f} |")
    bad = [r for r in rows if r[1] in MUST_DIE and r[2] != "killed"]
    print()
    if bad:
        print("SURVIVED or not applied (must be killed): " + ", ".join(r[0] for r in bad))
        return 1
    print("every physics, sign and gate mutant was killed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
