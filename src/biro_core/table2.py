"""Paper Table 2 (dynamometer measurement of motor + inverter losses): ingestion, checks, fits.

The table is transcribed as printed in `data/paper_table2.csv`. From the raw columns (v, F, U_b,
I_b) we recompute what the paper's own equations give — P = F·v (12), P_v = m·g·C_r·v (13) with
m = 449 kg and C_r = 0.02 on the rollers, P_mm = U_b·I_b − P − P_v (14), μ = (P + P_v)/(U_b·I_b)
(15), and M = F·r — report every printed cell that disagrees beyond its printed rounding, and fit:

- the `motor_losses` effect's c1, c2 (loss = c1·ω + c2·T², ω = v/r, T the wheel torque that the
  motors deliver: the rollers' force plus the rolling loss between wheel and rollers), by
  non-negative least squares on the effect's own loss function;
- the pack's internal resistance R_i from U_b = V_oc − R_i·I_b (the pack's OCV is constant over the
  short test).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import lsq_linear

from biro_core.effects import Context, G, MotorLosses, RideState, Rolling
from biro_core.errors import BiroInputError, printable, read_utf8
from biro_core.ops import NUMPY
from biro_core.profile import load_profile

TABLE2_PATH = Path(__file__).resolve().parent / "data" / "paper_table2.csv"
DYNO_MASS_KG = 449.0  # paper 3.6
DYNO_C_R = 0.02  # paper 3.6, smooth rollers
COLUMNS = ("v_kmh", "F_n", "M_nm", "P_kw", "U_b_v", "I_b_a", "P_e_kw", "P_v_kw", "P_mm_kw", "mu_mm")


@dataclass(eq=False)
class Disagreement:
    row: int  # 1-based row of the table (file line is row + header lines)
    line: int
    column: str
    printed: str
    expected: float
    note: str

    def __str__(self) -> str:
        return (f"row {self.row} (v={self._v} km/h, F={self._f} N), line {self.line}: {self.column} printed "
                f"{self.printed}, its equation gives {self.expected:.3g} — {self.note}")

    _v: str = ""
    _f: str = ""


@dataclass
class Table2Result:
    v_mps: np.ndarray
    force_n: np.ndarray
    u_b: np.ndarray
    i_b: np.ndarray
    electrical_w: np.ndarray  # U_b·I_b
    mechanical_w: np.ndarray  # P + P_v, what the motors deliver at the wheels
    loss_w: np.ndarray  # P_mm recomputed
    efficiency: np.ndarray  # μ recomputed
    c1: float
    c2: float
    loss_rmse_w: float
    r_i_ohm: float
    v_oc: float
    disagreements: list[Disagreement] = field(default_factory=list)
    column_notes: list[str] = field(default_factory=list)

    def report(self) -> str:
        lines = ["Paper Table 2: motor + inverter losses, recomputed from v, F, U_b, I_b (eqs. 12-15)", ""]
        lines.append(f"{'v km/h':>7} {'F N':>6} {'U_b·I_b W':>10} {'P+P_v W':>8} {'P_mm W':>7} {'mu':>5}")
        for k in range(self.v_mps.size):
            lines.append(
                f"{self.v_mps[k] * 3.6:7.0f} {self.force_n[k]:6.0f} {self.electrical_w[k]:10.0f} "
                f"{self.mechanical_w[k]:8.0f} {self.loss_w[k]:7.0f} {self.efficiency[k]:5.2f}"
            )
        lines += ["", "Columns that do not follow the paper's equations:"]
        lines += [f"  - {n}" for n in self.column_notes] or ["  (none)"]
        whole = {c.split()[0] for c in self.column_notes}
        by_row: dict[int, list[Disagreement]] = {}
        dev = {d: abs(float(d.printed) - d.expected) for d in self.disagreements}
        typical = {c: np.median([x for d, x in dev.items() if d.column == c]) for c in whole}
        for d in self.disagreements:
            gross = d.column in whole and dev[d] > 5 * typical[d.column]  # a misprint inside a wrong column
            if d.column not in whole or "misprint" in d.note or gross:
                by_row.setdefault(d.row, []).append(d)
        lines += ["", f"Rows that disagree with the equations, beyond their printed rounding ({len(by_row)} rows;"
                  " columns listed above left out):"]
        for row, ds in by_row.items():
            cells = "; ".join(f"{d.column} printed {d.printed}, expected {d.expected:.3g} ({d.note.split('; ')[-1]})"
                              for d in ds)
            lines.append(f"  - row {row} (v = {ds[0]._v} km/h, F = {ds[0]._f} N, line {ds[0].line}): {cells}")
        lines += [
            "",
            f"Fit of motor_losses: c1 = {self.c1:.2f} W·s/rad, c2 = {self.c2:.4f} W/(N·m)², "
            f"loss RMSE {self.loss_rmse_w:.0f} W over {self.v_mps.size} rows",
            f"Fit of battery_resistance: R_i = {self.r_i_ohm * 1000:.1f} mΩ (V_oc = {self.v_oc:.2f} V)",
        ]
        return "\n".join(lines)


def _read(path: Path) -> tuple[list[dict[str, str]], list[int]]:
    text = read_utf8(path, "Table 2 CSV")  # a folder, binary or latin-1 file: one line, no traceback
    where = printable(path, 200)
    rows, lines, header = [], [], None
    try:
        for lineno, raw in enumerate(csv.reader(io.StringIO(text, newline="")), start=1):
            if not raw or raw[0].startswith("#"):
                continue
            if header is None:
                header = [c.strip() for c in raw]
                missing = [c for c in COLUMNS if c not in header]
                if missing:
                    raise BiroInputError(f"{where}, line {lineno}: missing column(s) {', '.join(missing)}")
                continue
            if len(raw) != len(header):
                raise BiroInputError(f"{where}, line {lineno}: {len(raw)} cells, header has {len(header)}")
            rows.append(dict(zip(header, (c.strip() for c in raw))))
            lines.append(lineno)
    except csv.Error as exc:
        raise BiroInputError(f"{where}: not a CSV file ({printable(exc)})") from None
    if not rows:
        raise BiroInputError(f"{where}: no data rows")
    return rows, lines


def _num(path: Path, line: int, col: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise BiroInputError(
            f"{printable(path, 200)}, line {line}, column {col}: '{printable(text)}' is not a number"
        ) from None


def _decimals(text: str) -> int:
    return len(text.split(".")[1]) if "." in text else 0


def ingest_table2(path: str | Path = TABLE2_PATH, wheel_radius_m: float | None = None) -> Table2Result:
    """Read Table 2, check it against eqs. 12-15, fit c1, c2 and R_i (wheel radius: the biro profile's)."""
    path = Path(path)
    if wheel_radius_m is None:
        wheel_radius_m = float(load_profile("biro").vehicle["wheel_radius_m"])
    rows, lines = _read(path)
    raw = {c: np.array([_num(path, ln, c, r[c]) for r, ln in zip(rows, lines)]) for c in COLUMNS}
    v = raw["v_kmh"] / 3.6
    force = raw["F_n"]
    u_b, i_b = raw["U_b_v"], raw["I_b_a"]
    n = v.size
    zero = np.zeros(n)
    roller = RideState(speed=v, accel=zero, slope=zero)
    cx = Context(mass_kg=DYNO_MASS_KG, alpha=zero, air_speed=v, road_load_factor=1.0, g=G)
    f_rolling = Rolling().force_n({"c_r": DYNO_C_R}, roller, cx, NUMPY)  # eq. 13 is the rolling effect
    p_mech = force * v  # eq. 12
    p_v = f_rolling * v
    p_e = u_b * i_b
    p_mm = p_e - p_mech - p_v  # eq. 14
    mu = (p_mech + p_v) / p_e  # eq. 15

    expected = {
        "M_nm": force * wheel_radius_m,
        "P_kw": p_mech / 1000,
        "P_e_kw": p_e / 1000,
        "P_v_kw": p_v / 1000,
        "P_mm_kw": p_mm / 1000,
        "mu_mm": mu,
    }
    notes = {
        "M_nm": f"M = F·r with r = {wheel_radius_m} m",
        "P_kw": "eq. 12, P = F·v",
        "P_e_kw": "U_b·I_b",
        "P_v_kw": f"eq. 13, P_v = m·g·C_r·v (m = {DYNO_MASS_KG:g} kg, C_r = {DYNO_C_R})",
        "P_mm_kw": "eq. 14, P_mm = P_e − P − P_v",
        "mu_mm": "eq. 15, μ = (P + P_v)/(U_b·I_b)",
    }
    bad: list[Disagreement] = []
    bad_count = dict.fromkeys(expected, 0)
    for k, (row, line) in enumerate(zip(rows, lines)):
        for col, values in expected.items():
            exp = float(values[k])
            text = row[col]
            printed = raw[col][k]
            half_step = 0.5 * 10.0 ** (-_decimals(text))
            tol = max(half_step * 1.05, 0.02 * abs(exp)) if col == "M_nm" else half_step * 1.05 + 1e-3 * abs(exp)
            odd = text.startswith("0") and len(text) > 1 and text[1] != "."  # "05.03": a leading-zero misprint
            if abs(printed - exp) > tol or odd:
                why = "misprint (leading zero)" if odd else f"off by {printed - exp:+.3g}"
                d = Disagreement(k + 1, line, col, text, float(exp), f"{notes[col]}; {why}")
                d._v, d._f = row["v_kmh"], row["F_n"]
                bad.append(d)
                bad_count[col] += 1
    column_notes = []
    if np.allclose(raw["P_v_kw"], raw["P_e_kw"]):
        column_notes.append("P_v_kw repeats P_e_kw in every row (eq. 13 gives 0.37-0.98 kW of roller rolling loss)")
    for col in ("P_mm_kw", "mu_mm"):
        if bad_count[col] > n // 2:
            column_notes.append(f"{col} disagrees with {notes[col]} in {bad_count[col]} of {n} rows")

    # fit loss = c1·ω + c2·T² with the motor_losses effect's own function, bounded c ≥ 0
    omega = v / wheel_radius_m
    torque = (force + f_rolling) * wheel_radius_m
    eff = MotorLosses()
    basis = np.column_stack([
        eff.drive_loss_w({"c1_w_s_per_rad": 1.0, "c2_w_per_nm2": 0.0}, omega, torque, zero, NUMPY),
        eff.drive_loss_w({"c1_w_s_per_rad": 0.0, "c2_w_per_nm2": 1.0}, omega, torque, zero, NUMPY),
    ])
    sol = lsq_linear(basis, p_mm, bounds=([0, 0], [np.inf, np.inf]))
    c1, c2 = (float(x) for x in sol.x)
    rmse = float(np.sqrt(np.mean((basis @ sol.x - p_mm) ** 2)))
    # U_b = V_oc − R_i·I_b
    design = np.column_stack([np.ones(n), -i_b])
    (v_oc, r_i), *_ = np.linalg.lstsq(design, u_b, rcond=None)
    return Table2Result(
        v_mps=v, force_n=force, u_b=u_b, i_b=i_b, electrical_w=p_e, mechanical_w=p_mech + p_v, loss_w=p_mm,
        efficiency=mu, c1=c1, c2=c2, loss_rmse_w=rmse, r_i_ohm=float(r_i), v_oc=float(v_oc),
        disagreements=bad, column_notes=column_notes,
    )
