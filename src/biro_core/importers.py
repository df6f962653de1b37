"""Real logs -> telemetry CSV (contract §1): TUM BMW i3 trips, LeafSpy exports, any delimited CSV.

Every source column is mapped to a contract column through a *unit alias* that names the unit
the source uses (`speed_kmh`, `current_a_neg`, `temp_f`, ...), so conversion never guesses.
Conversions to the contract's SI units and signs:

- TUM: `Battery Current [A]` is negative when discharging -> flipped (contract: positive =
  discharge); km/h -> m/s; `Elevation [m]` -> elevation_m; `Longitudinal Acceleration [m/s^2]` ->
  accel_long_mps2; heating + A/C -> aux_power_w [W]; `Motor Torque [Nm]` -> the extra column
  motor_torque_nm (motor side, positive driving) and `Battery Temperature [°C]` -> battery_temp_c.
- LeafSpy: mph, ft, °F, SOC in 1e-4 %, lat/lon as "deg decimal-minutes"; `Pack Amps` is
  already positive when discharging.

Rows with unparsable or impossible values are reported (file line, column, value, reason) in
`Telemetry.issues` and skipped; splices (speed steps above 10 m/s²) and gaps in the time axis are
reported, kept, and written to the metadata (`splices_t_s`, `gaps_t_s`, `fills_t_s`: biro_core.seams) so the
report can mark them and keep them out of its worst stretches.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from biro_core.atmosphere import ZERO_C_K
from biro_core.errors import BiroInputError
from biro_core.seams import FILLS_KEY, GAPS_KEY, SPLICES_KEY, find_fills, find_gaps
from biro_core.telemetry import (
    KNOWN,
    LIMITS,
    REQUIRED,
    RowIssue,
    Telemetry,
    open_text,
    telemetry_from_columns,
)

KEPT = "; cell left empty, row kept"  # optional columns: a bad cell does not cost the row
SPLICE_ACCEL_MPS2 = 10.0  # a real car does not change speed faster than this: a splice
DEFAULT_CREW_KG = 80.0


def _dm(text: str) -> float:
    """'34 11.28809' (degrees, decimal minutes) -> 34.188135; '-117 25.75793' -> -117.429...

    A value without a space is taken as decimal degrees.
    """
    s = text.strip()
    parts = s.split()
    if len(parts) == 1:
        return float(parts[0])
    if len(parts) != 2:
        raise ValueError(f"not 'deg minutes': {text!r}")
    deg = float(parts[0])
    minutes = float(parts[1])
    if not 0.0 <= minutes < 60.0:
        raise ValueError(f"minutes out of 0..60: {text!r}")
    sign = -1.0 if parts[0].startswith("-") else 1.0
    return sign * (abs(deg) + minutes / 60.0)


@dataclass(frozen=True)
class Alias:
    """A unit-suffixed destination: which contract column, and how to convert to it."""

    column: str
    scale: float = 1.0
    offset: float = 0.0  # applied after scale: si = raw * scale + offset
    parser: Callable[[str], float] | None = None  # for text formats (deg-minutes)
    doc: str = ""


# DEST_UNIT aliases for --map 'SRC=DEST_UNIT'. Every contract column is an alias of itself.
ALIASES: dict[str, Alias] = {name: Alias(name, doc="contract unit") for name in KNOWN}
ALIASES.update(
    {
        "t_ms": Alias("t_s", 1e-3, doc="milliseconds"),
        "epoch_s": Alias("t_s", doc="Unix time in seconds; shifted to start at 0, start_utc set"),
        "epoch_ms": Alias("t_s", 1e-3, doc="Unix time in milliseconds; shifted, start_utc set"),
        "speed_kmh": Alias("speed_mps", 1 / 3.6, doc="km/h"),
        "speed_mph": Alias("speed_mps", 0.44704, doc="miles per hour"),
        "current_a_neg": Alias("battery_current_a", -1.0, doc="A, negative = discharge (flipped)"),
        "voltage_mv": Alias("battery_voltage_v", 1e-3, doc="millivolts"),
        "soc_frac": Alias("soc_pct", 100.0, doc="0..1"),
        "soc_1e4pct": Alias("soc_pct", 1e-4, doc="SOC in units of 0.0001 % (LeafSpy)"),
        "pressure_hpa": Alias("pressure_pa", 100.0, doc="hPa = mbar"),
        "pressure_kpa": Alias("pressure_pa", 1000.0, doc="kPa"),
        "temp_c": Alias("ambient_temp_c", doc="ambient °C"),
        "temp_f": Alias("ambient_temp_c", 5 / 9, -32 * 5 / 9, doc="ambient °F"),
        "temp_k": Alias("ambient_temp_c", 1.0, -ZERO_C_K, doc="ambient kelvin"),
        "lat_dm": Alias("lat_deg", parser=_dm, doc="'deg decimal-minutes', e.g. '34 11.28809'"),
        "lon_dm": Alias("lon_deg", parser=_dm, doc="'deg decimal-minutes', e.g. '-117 25.75793'"),
        "gnss_alt_ft": Alias("gnss_alt_m", 0.3048, doc="feet"),
        "elevation_ft": Alias("elevation_m", 0.3048, doc="feet"),
        "accel_pedal_pct": Alias("accel_pedal", 0.01, doc="0..100 %"),
        "brake_pedal_pct": Alias("brake_pedal", 0.01, doc="0..100 %"),
        "aux_power_kw": Alias("aux_power_w", 1000.0, doc="kW; several aux sources are summed"),
        "aux_power_100w": Alias("aux_power_w", 100.0, doc="units of 100 W (LeafSpy Aux Pwr)"),
        "aux_power_250w": Alias("aux_power_w", 250.0, doc="units of 250 W (LeafSpy A/C Pwr)"),
        # extra columns beyond the contract (kept by every reader, ignored where unknown)
        "motor_torque_nm": Alias("motor_torque_nm", doc="extra column: motor-side torque, N·m, positive driving"),
        "battery_temp_c": Alias("battery_temp_c", doc="extra column: battery (cell) temperature, °C"),
    }
)
SUMMED = frozenset({"aux_power_w"})  # several sources add up (heating + A/C)
_AIRCON_ALONE = "_aircon_w"  # internal: TUM A/C power kept apart while CAN heating is checked
_INTERNAL = {_AIRCON_ALONE: Alias(_AIRCON_ALONE, 1000.0, doc="internal")}


@dataclass
class RawTable:
    """A delimited text file: header names and per-row string cells, with file line numbers."""

    path: Path
    names: list[str]
    rows: list[list[str]]
    lines: list[int]
    issues: list[RowIssue] = field(default_factory=list)
    delimiter: str = ","

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise BiroInputError(
                f"{self.path}: no column {name!r} (columns: {', '.join(n for n in self.names if n)})"
            ) from None


def read_table(path: str | Path, delimiter: str | None = None, encoding: str | None = None) -> RawTable:
    """Read a (maybe gzip) delimited file; rows with too few fields become issues."""
    path = Path(path)
    text, fragment = open_text(path, "file", encoding)
    lines = text.splitlines()
    header_i = next((i for i, s in enumerate(lines) if s.strip() and not s.startswith("#")), None)
    if header_i is None:
        raise BiroInputError(f"{path}: empty file (no header line)")
    header = lines[header_i]
    if delimiter is None:
        delimiter = max((";", ",", "\t"), key=header.count)
    names = [n.strip().strip('"').strip() for n in header.split(delimiter)]
    while names and names[-1] == "":
        names.pop()  # a trailing delimiter in the header
    table = RawTable(path, names, [], [], delimiter=delimiter)
    for i in range(header_i + 1, len(lines)):
        s = lines[i]
        if not s.strip():
            continue
        cells = s.split(delimiter)
        table.rows.append(cells)
        table.lines.append(i + 1)
    if fragment:
        table.issues.append(
            RowIssue(len(lines) + 1, "*", fragment[:60], "incomplete last line of a truncated gzip file")
        )
    return table


@dataclass
class ImportResult:
    """The imported ride and what was said about it (for stderr)."""

    telemetry: Telemetry
    notes: list[str]


def parse_map(entries: Sequence[str]) -> list[tuple[str, str]]:
    """'SRC=DEST_UNIT' strings -> (source column, alias); BiroInputError naming a bad entry."""
    out = []
    for e in entries:
        src, sep, dest = e.rpartition("=")
        src, dest = src.strip(), dest.strip()
        if not sep or not src or not dest:
            raise BiroInputError(f"--map {e!r}: expected 'SOURCE COLUMN=DEST_UNIT'")
        if dest not in ALIASES:
            raise BiroInputError(
                f"--map {e!r}: unknown destination {dest!r}; use a contract column or one of "
                + ", ".join(k for k in ALIASES if k not in KNOWN)
            )
        out.append((src, dest))
    return out


def _convert(table: RawTable, j: int, alias: Alias) -> tuple[np.ndarray, list[tuple[int, str, str]]]:
    """One source column to SI floats; returns values (NaN = empty/bad) and the bad cells."""
    n = len(table.rows)
    cells = [r[j].strip().strip('"').strip() if j < len(r) else "" for r in table.rows]
    bad: list[tuple[int, str, str]] = []
    if alias.parser is None:
        try:
            vals = np.array([c if c else "nan" for c in cells], dtype=np.float64)
            nantext = [k for k, c in enumerate(cells) if c and not math.isfinite(vals[k])]
            for k in nantext:
                bad.append((k, cells[k], "not a finite number"))
        except ValueError:
            vals = np.full(n, np.nan)
            for k, c in enumerate(cells):
                if not c:
                    continue
                try:
                    v = float(c)
                except ValueError:
                    bad.append((k, c, "not a number"))
                    continue
                if not math.isfinite(v):
                    bad.append((k, c, "not a finite number"))
                    continue
                vals[k] = v
    else:
        vals = np.full(n, np.nan)
        for k, c in enumerate(cells):
            if not c:
                continue
            try:
                vals[k] = alias.parser(c)
            except ValueError:
                bad.append((k, c, f"not a number in the {alias.doc or 'expected'} format"))
    for k, _c, _r in bad:
        vals[k] = np.nan
    return vals * alias.scale + alias.offset, bad


def apply_mapping(
    table: RawTable, mapping: Sequence[tuple[str, str]]
) -> tuple[dict[str, np.ndarray], np.ndarray, list[RowIssue], dict[str, str]]:
    """Map source columns to contract columns. Returns columns, a bad-row mask, issues, and
    for each contract column the source(s) it came from (for messages and metadata)."""
    n = len(table.rows)
    columns: dict[str, np.ndarray] = {}
    sources: dict[str, str] = {}
    bad = np.zeros(n, dtype=bool)
    issues: list[RowIssue] = []
    lines = table.lines
    for src, dest in mapping:
        alias = ALIASES.get(dest) or _INTERNAL[dest]
        j = table.index(src)
        vals, bad_cells = _convert(table, j, alias)
        col = alias.column
        for k, c, reason in bad_cells:
            if col in REQUIRED:
                issues.append(RowIssue(lines[k], src, c[:60], reason))
                bad[k] = True
            else:
                issues.append(RowIssue(lines[k], src, c[:60], reason + KEPT))
        if col in LIMITS and col not in REQUIRED:
            lo, hi = LIMITS[col]
            with np.errstate(invalid="ignore"):
                out = (vals < lo) | (vals > hi)
            for k in np.flatnonzero(out):
                raw = table.rows[k][j].strip() if j < len(table.rows[k]) else ""
                reason = f"impossible value ({vals[k]:.6g} {col}), outside [{lo:g}, {hi:g}]{KEPT}"
                issues.append(RowIssue(lines[k], f"{src} ({col})", raw[:60], reason))
            vals = np.where(out, np.nan, vals)
        if col in columns:
            if col not in SUMMED:
                raise BiroInputError(f"two sources map to {col}: {sources[col]!r} and {src!r}")
            columns[col] = columns[col] + vals
            sources[col] += f" + {src}"
        else:
            columns[col] = vals
            sources[col] = src
        if dest.startswith("epoch"):
            sources["_epoch"] = col
    # a row with fewer fields than the header is a truncated or garbled line (its last cell may
    # be cut short), one with more non-empty fields is two lines run together: both are dropped
    width = len(table.names)
    for k, r in enumerate(table.rows):
        if bad[k] or len(r) == width:
            continue
        if len(r) < width or any(c.strip() for c in r[width:]):
            text = table.delimiter.join(r)
            text = text if len(text) <= 60 else text[:57] + "..."
            issues.append(RowIssue(lines[k], "*", text, f"expected {width} fields as in the header, found {len(r)}"))
            bad[k] = True
    return columns, bad, issues, sources


def build_telemetry(
    table: RawTable,
    mapping: Sequence[tuple[str, str]],
    meta: dict[str, str],
    notes: list[str],
) -> Telemetry:
    """Mapped columns -> validated Telemetry; row issues name the source column too."""
    columns, bad, issues, sources = apply_mapping(table, mapping)
    issues = table.issues + issues
    missing = [c for c in REQUIRED if c not in columns]
    if missing:
        raise BiroInputError(
            f"{table.path}: nothing maps to required column(s) {', '.join(missing)}; "
            "add --map 'SOURCE=DEST_UNIT' (see docs/telemetry.md)"
        )
    keep = ~bad
    lines = np.asarray(table.lines, dtype=np.int64)[keep]
    cols = {k: v[keep] for k, v in columns.items()}
    if "_epoch" in sources and cols["t_s"].size:
        t0 = float(np.nanmin(cols["t_s"]))
        cols["t_s"] = cols["t_s"] - t0
        meta.setdefault("start_utc", datetime.fromtimestamp(t0, UTC).isoformat())
    tel = telemetry_from_columns(cols, meta, source=str(table.path), line_numbers=lines, issues=issues)
    # name the source column in range issues raised on contract names
    for iss in tel.issues:
        if iss.column in sources and iss.column in KNOWN:
            iss.column = f"{sources[iss.column]} ({iss.column})"
    if len(tel) == 0:
        first = f"; first: {tel.issues[0]}" if tel.issues else ""
        raise BiroInputError(f"{table.path}: no usable rows ({len(tel.issues)} reported){first}")
    if tel.issues:
        notes[:0] = _dropped_summary(tel)
    emptied = sum(1 for i in tel.issues if i.reason.endswith(KEPT))
    tel.meta["import_dropped_rows"] = str(len({i.line for i in tel.issues if not i.reason.endswith(KEPT)}))
    tel.meta["import_emptied_cells"] = str(emptied)
    notes.extend(_splices(tel))
    notes.extend(_gaps(tel))
    dt = np.diff(tel.column("t_s"))
    if dt.size and float(np.median(dt)) > 1.0:
        notes.append(
            f"sampling every {float(np.median(dt)):.1f} s (median): slower than the 1 Hz the "
            "telemetry format expects; rows kept as logged"
        )
    return tel


def _dropped_summary(tel: Telemetry, first: int = 5) -> list[str]:
    """'dropped N row(s)' and 'emptied M cell(s)' lines, each with the first few cases."""
    out = []
    dropped = [i for i in tel.issues if not i.reason.endswith(KEPT)]
    emptied = [i for i in tel.issues if i.reason.endswith(KEPT)]
    for items, what in ((dropped, "dropped {n} row(s)"), (emptied, "emptied {n} cell(s), rows kept,")):
        if not items:
            continue
        n = len({i.line for i in items}) if items is dropped else len(items)
        head = "; ".join(str(i).removesuffix(KEPT) for i in items[:first])
        more = f"; ... ({len(items) - first} more)" if len(items) > first else ""
        out.append(f"{what.format(n=n)} in {tel.source}: {head}{more}")
    return out


def _splices(tel: Telemetry) -> list[str]:
    """Report speed steps faster than any car can accelerate (joined recordings); kept as is."""
    t = tel.column("t_s")
    v = tel.column("speed_mps")
    dt = np.diff(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        acc = np.diff(v) / dt
    k = np.flatnonzero((dt > 0) & (np.abs(acc) > SPLICE_ACCEL_MPS2))
    if k.size == 0:
        return []
    tel.meta[SPLICES_KEY] = ",".join(f"{t[i + 1]:.1f}" for i in k)
    parts = [f"t={t[i + 1]:.1f} s ({v[i] * 3.6:.1f} -> {v[i + 1] * 3.6:.1f} km/h, {acc[i]:+.0f} m/s²)" for i in k]
    return [f"{len(k)} splice(s) (speed steps above {SPLICE_ACCEL_MPS2:g} m/s², kept): " + "; ".join(parts)]


def _gaps(tel: Telemetry) -> list[str]:
    """Report holes in t_s (a stopped logger, rows dropped above) and stretches filled by linear
    interpolation (biro_core.seams); kept as is. `gaps_t_s` and `fills_t_s` list them as start-end
    pairs for a reader of the CSV; the diagnosis finds them again from the ride itself."""
    out = []
    for key, found, what in (
        (GAPS_KEY, find_gaps(tel.column("t_s")), "gap(s) in t_s"),
        (FILLS_KEY, find_fills(tel.columns), "stretch(es) filled in on straight lines"),
    ):
        if not found:
            continue
        tel.meta[key] = ",".join(f"{g.t_start_s:.1f}-{g.t_end_s:.1f}" for g in found)
        shown = "; ".join(str(g) for g in found[:5]) + (f"; ... ({len(found) - 5} more)" if len(found) > 5 else "")
        out.append(f"{len(found)} {what} (kept; the report marks them): {shown}")
    return out


# ---------------------------------------------------------------------------------------------
# TUM BMW i3 (Steinstraeter, Buberger, Trifonov, IEEE DataPort 2020, CC BY 4.0)

TUM_MAP: tuple[tuple[str, str], ...] = (
    ("Time [s]", "t_s"),
    ("Velocity [km/h]", "speed_kmh"),
    ("Battery Voltage [V]", "battery_voltage_v"),
    ("Battery Current [A]", "current_a_neg"),
    ("SoC [%]", "soc_pct"),
    ("Ambient Temperature [°C]", "temp_c"),
    ("Elevation [m]", "elevation_m"),
    ("Throttle [%]", "accel_pedal_pct"),
    ("Longitudinal Acceleration [m/s^2]", "accel_long_mps2"),  # positive forward (follows dv/dt)
    ("Motor Torque [Nm]", "motor_torque_nm"),  # motor side, positive driving, negative recuperating
    ("Battery Temperature [°C]", "battery_temp_c"),  # B trips only
)
TUM_HEAT_LIN = "Heating Power LIN [W]"
TUM_HEAT_CAN = "Heating Power CAN [kW]"
TUM_AIRCON = "AirCon Power [kW]"
PARKED_MPS = 0.1
MIN_PARKED_S = 10.0
# Parked, battery power - heating - A/C is the car's own standby draw (drive electronics, 12 V
# DC/DC): 468-591 W wherever the heating log is verified (LIN heating, B trips) or there is no
# heating (A01, A11, A12: 509-558 W; `pytest tests/importers -s -k can_heating` prints them). Below
# about half of that, the CAN heating reads more than the heater drew (summer caveat): left out.
MIN_STANDBY_W = 300.0


def import_tum(
    path: str | Path,
    *,
    aux: bool = True,
    extra_map: Sequence[tuple[str, str]] = (),
    overview: str | Path | None = None,
) -> ImportResult:
    """One TUM trip (gzip, ';', latin-1). Heating: LIN where the file has it, else CAN if it leaves
    a plausible standby draw while parked (README caveat: summer CAN heating reads kilowatts with
    the heater off), else left out; `aux_source` in the metadata says which."""
    path = Path(path)
    table = read_table(path, delimiter=";", encoding="latin-1")
    notes: list[str] = []
    ride_id = re.sub(r"\.csv(\.gz)?$", "", path.name)
    meta = {"vehicle": "bmw_i3", "ride_id": ride_id, "source": "TUM BMW i3 dataset (CC BY 4.0), " + path.name}
    meta.update(_tum_overview(path, ride_id, overview, notes))
    user_cols = {ALIASES[d].column for _s, d in extra_map}
    mapping = [(s, d) for s, d in TUM_MAP if ALIASES[d].column not in user_cols and s in table.names]
    mapping += list(extra_map)
    aux_map: list[tuple[str, str]] = []
    if "aux_power_w" in user_cols:
        meta["aux_source"] = "--map " + " + ".join(s for s, d in extra_map if ALIASES[d].column == "aux_power_w")
    elif not aux:
        meta["aux_source"] = "none (--no-aux: heating and A/C left out)"
    else:
        has_ac = TUM_AIRCON in table.names
        if TUM_HEAT_LIN in table.names:
            aux_map = [(TUM_HEAT_LIN, "aux_power_w")] + ([(TUM_AIRCON, "aux_power_kw")] if has_ac else [])
            meta["aux_source"] = " + ".join(s for s, _d in aux_map)
        elif TUM_HEAT_CAN in table.names:
            aux_map = [(TUM_HEAT_CAN, "aux_power_kw")] + ([(TUM_AIRCON, "aux_power_kw")] if has_ac else [])
            meta["aux_source"] = " + ".join(s for s, _d in aux_map)
        elif has_ac:
            aux_map = [(TUM_AIRCON, "aux_power_kw")]
            meta["aux_source"] = TUM_AIRCON
    can = bool(aux_map) and aux_map[0][0] == TUM_HEAT_CAN
    if can and TUM_AIRCON in table.names:
        aux_map.append((TUM_AIRCON, _AIRCON_ALONE))  # kept apart in case CAN heating is implausible
    tel = build_telemetry(table, mapping + aux_map, meta, notes)
    aircon = tel.columns.pop(_AIRCON_ALONE, None)
    if _AIRCON_ALONE in tel.extra_columns:
        tel.extra_columns.remove(_AIRCON_ALONE)
    if can:
        verdict = _can_heating_check(tel)
        if verdict:
            if aircon is not None:
                tel.columns["aux_power_w"] = aircon
                tel.meta["aux_source"] = f"{TUM_AIRCON} only; {TUM_HEAT_CAN} left out: {verdict}"
            else:
                del tel.columns["aux_power_w"]
                tel.meta["aux_source"] = f"none; {TUM_HEAT_CAN} left out: {verdict}"
            notes.append(f"aux_power_w: {tel.meta['aux_source']}")
    return ImportResult(tel, notes)


def parked_standby_draw(tel: Telemetry) -> tuple[float, float, float]:
    """(parked s, battery W, logged aux W): time-weighted means while parked (speed < 0.1 m/s).

    Battery minus aux is the car's own standby draw; the importer's CAN-heating check and the
    real-data study's aux check both judge a trip's aux log by it. NaN means when never parked."""
    v = tel.column("speed_mps")
    p_bat = tel.column("battery_voltage_v") * tel.column("battery_current_a")
    t = tel.column("t_s")
    aux = tel.columns["aux_power_w"] if tel.has("aux_power_w") else np.zeros_like(t)
    dt = np.diff(t, append=t[-1])
    parked = (v < PARKED_MPS) & np.isfinite(p_bat) & np.isfinite(aux)
    parked_s = float(np.sum(dt[parked]))
    if parked_s <= 0.0:
        return 0.0, math.nan, math.nan
    bat_w = float(np.sum(dt[parked] * p_bat[parked]) / parked_s)
    aux_w = float(np.sum(dt[parked] * aux[parked]) / parked_s)
    return parked_s, bat_w, aux_w


def _can_heating_check(tel: Telemetry) -> str:
    """'' when the standby draw left under CAN heating + A/C while parked is plausible, else the reason.

    Summer CAN heating reads kilowatts with the heater off; the car's own standby draw (battery
    power minus heating and A/C) then comes out negative or near zero, which no car does."""
    parked_s, bat_w, aux_w = parked_standby_draw(tel)
    if parked_s < MIN_PARKED_S:
        return ""
    standby_w = bat_w - aux_w
    if standby_w >= MIN_STANDBY_W:
        return ""
    return (
        f"parked {parked_s:.0f} s: battery {bat_w:.0f} W, logged heating + A/C {aux_w:.0f} W, "
        f"standby draw {standby_w:.0f} W < {MIN_STANDBY_W:.0f} W"
    )


def _tum_overview(path: Path, ride_id: str, overview: str | Path | None, notes: list[str]) -> dict[str, str]:
    """crew_mass_kg, start_utc, route and weather from Overview.xlsx when it can be read."""
    ov = Path(overview) if overview else path.parent / "Overview.xlsx"
    default = {"crew_mass_kg": f"{DEFAULT_CREW_KG:g}"}
    if not ov.is_file():
        default["crew_mass_source"] = f"default {DEFAULT_CREW_KG:g} kg (no Overview.xlsx beside the trip)"
        notes.append(f"crew_mass_kg: {default['crew_mass_source']}")
        return default
    try:
        import openpyxl
    except ImportError:
        default["crew_mass_source"] = f"default {DEFAULT_CREW_KG:g} kg (openpyxl not installed to read {ov.name})"
        notes.append(f"crew_mass_kg: {default['crew_mass_source']}")
        return default
    try:
        wb = openpyxl.load_workbook(ov, read_only=True, data_only=True)
        rows = list(wb.worksheets[0].iter_rows(values_only=True))
        wb.close()
    except Exception as exc:  # a damaged workbook must not stop the import
        default["crew_mass_source"] = f"default {DEFAULT_CREW_KG:g} kg ({ov.name} unreadable: {exc})"
        notes.append(f"crew_mass_kg: {default['crew_mass_source']}")
        return default
    header = [str(c).strip() if c is not None else "" for c in rows[0]] if rows else []
    row = next((r for r in rows[1:] if r and str(r[0]).strip() == ride_id), None)
    if row is None:
        default["crew_mass_source"] = f"default {DEFAULT_CREW_KG:g} kg ({ride_id} not in {ov.name})"
        notes.append(f"crew_mass_kg: {default['crew_mass_source']}")
        return default
    rec = {h: row[i] for i, h in enumerate(header) if h and i < len(row)}
    out: dict[str, str] = {}
    note = str(rec.get("Note") or "")
    m = re.search(r"\+\s*(\d+(?:\.\d+)?)\s*kg", note)
    if m:
        added = float(m.group(1))
        out["crew_mass_kg"] = f"{DEFAULT_CREW_KG + added:g}"
        out["crew_mass_source"] = f"driver {DEFAULT_CREW_KG:g} kg (default) + {added:g} kg added ({ov.name}: {note!r})"
    else:
        out["crew_mass_kg"] = f"{DEFAULT_CREW_KG:g}"
        out["crew_mass_source"] = f"default {DEFAULT_CREW_KG:g} kg driver ({ov.name} notes no added mass)"
    date = rec.get("Date")
    if date:
        try:
            from zoneinfo import ZoneInfo

            parts = [int(x) for x in re.split(r"[-_ :]", str(date).strip())]
            local = datetime(*parts[:6])
            out["start_utc"] = local.replace(tzinfo=ZoneInfo("Europe/Berlin")).astimezone(UTC).isoformat()
        except (ValueError, TypeError, KeyError, ImportError):
            notes.append(f"{ov.name}: date {date!r} of {ride_id} not understood; start_utc left out")
    for key, name in (("route", "Route/Area"), ("weather", "Weather"), ("distance_km", "Distance [km]")):
        if rec.get(name) not in (None, ""):
            val = rec[name]
            out[key] = f"{float(val):.3f}" if key == "distance_km" else str(val).strip()
    return out


# ---------------------------------------------------------------------------------------------
# LeafSpy (Nissan Leaf)

LEAFSPY_MAP: tuple[tuple[str, str], ...] = (
    ("epoch time", "epoch_s"),
    ("Speed", "speed_mph"),
    ("Pack Volts", "battery_voltage_v"),
    ("Pack Amps", "battery_current_a"),  # positive = discharge already
    ("SOC", "soc_1e4pct"),
    ("Ambient", "temp_f"),
    ("Lat", "lat_dm"),
    ("Long", "lon_dm"),
    ("Elv", "gnss_alt_ft"),
)
LEAFSPY_AUX: tuple[tuple[str, str], ...] = (("Aux Pwr(100w)", "aux_power_100w"), ("A/C Pwr(250w)", "aux_power_250w"))


def import_leafspy(path: str | Path, *, aux: bool = True, extra_map: Sequence[tuple[str, str]] = ()) -> ImportResult:
    """A LeafSpy Pro CSV export (about one row per 5 s)."""
    path = Path(path)
    table = read_table(path, delimiter=",", encoding="latin-1")
    notes: list[str] = []
    meta = {
        "vehicle": "nissan_leaf",
        "ride_id": path.stem,
        "crew_mass_kg": f"{DEFAULT_CREW_KG:g}",
        "crew_mass_source": f"default {DEFAULT_CREW_KG:g} kg (LeafSpy logs no occupants)",
        "source": "LeafSpy export " + path.name,
    }
    user_cols = {ALIASES[d].column for _s, d in extra_map}
    mapping = [(s, d) for s, d in LEAFSPY_MAP if ALIASES[d].column not in user_cols and s in table.names]
    if "aux_power_w" in user_cols:
        meta["aux_source"] = "--map " + " + ".join(s for s, d in extra_map if ALIASES[d].column == "aux_power_w")
    elif aux:
        aux_map = [(s, d) for s, d in LEAFSPY_AUX if s in table.names]
        mapping += aux_map
        meta["aux_source"] = " + ".join(s for s, _d in aux_map) if aux_map else "none (no aux columns)"
    else:
        meta["aux_source"] = "none (--no-aux)"
    mapping += list(extra_map)
    tel = build_telemetry(table, mapping, meta, notes)
    return ImportResult(tel, notes)


def import_generic(path: str | Path, extra_map: Sequence[tuple[str, str]]) -> ImportResult:
    """Any delimited CSV, mapped entirely by --map (contract column names map to themselves)."""
    table = read_table(path)
    mapping = list(extra_map)
    have = {ALIASES[d].column for _s, d in mapping}
    mapping += [(n, n) for n in table.names if n in KNOWN and n not in have]
    if not mapping:
        raise BiroInputError(f"{path}: no column maps to the telemetry format; give --map 'SRC=DEST_UNIT'")
    notes: list[str] = []
    tel = build_telemetry(table, mapping, {"source": Path(path).name}, notes)
    return ImportResult(tel, notes)


PRESETS = ("tum-bmw-i3", "leafspy")


def import_ride(
    path: str | Path, preset: str | None = None, map_entries: Sequence[str] = (), aux: bool = True
) -> ImportResult:
    """Entry point behind `biro import`: a preset (or none) plus --map entries."""
    extra = parse_map(map_entries)
    if preset == "tum-bmw-i3":
        return import_tum(path, aux=aux, extra_map=extra)
    if preset == "leafspy":
        return import_leafspy(path, aux=aux, extra_map=extra)
    if preset is None:
        return import_generic(path, extra)
    raise BiroInputError(f"unknown preset {preset!r}: expected one of {', '.join(PRESETS)}")
