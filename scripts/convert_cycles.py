"""Convert the public regulatory drive cycles of ../shared/data/drive_cycles into package data.

    .venv/bin/python scripts/convert_cycles.py [--src DIR] [--out DIR]

Reads the CSVs named in /work/shared/data/README.md (drive_cycles/) and writes compact
`t_s,speed_*` tables with a header comment naming the regulation, the source and its license to
src/biro_core/data/cycles/, which `biro_core.cycles` loads (`biro simulate --cycle wltc1` ...).
The speeds are copied digit for digit (no unit conversion, no rounding); only the all-zero grade
and road-type columns are dropped (checked). ECE-15 is not shipped: `biro_core.cycles.ece15`
builds it from its definition (one source), and this script checks that the urban part of the
NEDC table agrees with that definition before it writes the EUDC part on its own.
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SRC = ROOT.parent / "shared" / "data" / "drive_cycles"
DEFAULT_OUT = ROOT / "src" / "biro_core" / "data" / "cycles"
FASTSIM = "github.com/NREL/fastsim, resources/cycles (Apache-2.0)"
WLTP = "github.com/JRCSTU/wltp (EUPL 1.1), converted to time/speed"


@dataclass(frozen=True)
class Shipped:
    """One table to write: source file, output name, what it is, where it comes from."""

    src: str
    out: str
    title: str
    source: str
    first_s: int = 0  # first source second kept (the EUDC starts at 780 s of the NEDC)


TABLES = (
    Shipped("wltc_class1_t_s_v_kmh.csv", "wltc1.csv",
            "WLTC class 1 (low 1 + medium 1 + low 1, 1611 s), UN GTR No. 15 / Regulation (EU) 2017/1151", WLTP),
    Shipped("nedc.csv", "eudc.csv",
            "EUDC, the extra-urban part of the NEDC (seconds 780-1180), UNECE R83 Annex 4a / Directive 70/220/EEC; "
            "the closing standstill sample at 400 s, missing from the source, is added", FASTSIM, first_s=780),
    Shipped("wmtc_all.csv", "wmtc.csv",
            "WMTC (parts 1, 2, 3 of 600 s each), UN GTR No. 2 / Regulation (EU) 168/2013 (L-category)", FASTSIM),
    Shipped("udds.csv", "udds.csv",
            "UDDS (FTP-72, 1369 s), US EPA 40 CFR Part 86 Appendix I", FASTSIM),
)


def read_source(path: Path) -> tuple[str, list[tuple[str, str]]]:
    """(speed column name, [(t, speed) as written]) of a source CSV; refuses non-zero grades."""
    with path.open(encoding="utf-8-sig", newline="") as fh:
        rows = list(csv.reader(fh))
    header = [h.strip() for h in rows[0]]
    t_col = header[0]
    v_col = header[1]
    if (t_col, v_col) not in (("time_s", "speed_kmh"), ("cycSecs", "cycMps")):
        raise SystemExit(f"{path}: unexpected header {header}")
    out = []
    for i, r in enumerate(rows[1:], start=2):
        if not r or not r[0].strip():
            continue
        for extra in r[2:]:
            if extra.strip() not in ("", "0"):
                raise SystemExit(f"{path}, line {i}: grade/road type {extra!r} is not zero; not a flat cycle")
        out.append((r[0].strip(), r[1].strip()))
    return ("speed_kmh" if v_col == "speed_kmh" else "speed_mps"), out


def check_ece15_part(rows: list[tuple[str, str]]) -> None:
    """The NEDC table's urban part (4 x 195 s) against biro_core.cycles.ece15 (the definition):
    never more than one second of the steepest ramp apart, distance within 1 %."""
    sys.path.insert(0, str(ROOT / "src"))
    from biro_core.cycles import ece15

    ref = np.array([float(v) for _t, v in rows[:780]])
    mine = ece15().speed_mps[:195]
    for k in range(4):
        seg = ref[k * 195 : (k + 1) * 195]
        worst = float(np.abs(seg - mine).max())
        if worst > 15 / 3.6 / 4 + 1e-4:
            raise SystemExit(f"NEDC urban part {k + 1} differs from the ECE-15 definition by {worst:.3f} m/s")
        if abs(seg.sum() / mine.sum() - 1.0) > 0.01:
            raise SystemExit(f"NEDC urban part {k + 1}: distance differs from the ECE-15 definition by > 1 %")


def convert(src_dir: Path, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for tab in TABLES:
        v_name, rows = read_source(src_dir / tab.src)
        if tab.first_s:
            check_ece15_part(rows)
            t0 = int(rows[tab.first_s][0])
            rows = [(str(int(t) - t0), v) for t, v in rows[tab.first_s :]]
            rows.append((str(int(rows[-1][0]) + 1), "0"))  # the cycle ends at standstill at 400 s
            if float(rows[-2][1]) != 0.0:
                raise SystemExit(f"{tab.src}: the EUDC does not end at standstill")
        path = out_dir / tab.out
        lines = [f"# {tab.title}",
                 f"# source: {tab.source}; file {tab.src} of the project's shared drive_cycles folder",
                 "# written by scripts/convert_cycles.py (speeds copied as published); 1 Hz",
                 f"t_s,{v_name}"]
        lines += [f"{t},{v}" for t, v in rows]
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=DEFAULT_SRC, help="folder of the source CSVs")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="package data folder to write")
    args = ap.parse_args(argv)
    if not args.src.is_dir():
        print(f"convert_cycles: {args.src} not found (the shared drive_cycles folder)", file=sys.stderr)
        return 2
    for p in convert(args.src, args.out):
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
