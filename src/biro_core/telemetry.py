"""Telemetry CSV, version 1 (contract §1): the interchange format for one ride.

Reading is vectorised per column (numpy), so a 1 h ride at 10 Hz reads in a few tens of
milliseconds. Bad rows are never silently used: each is reported as a `RowIssue` (file line,
column, value, reason) and skipped, while the good rows are kept.

Signs and units are those of the contract: `battery_current_a` is **positive when the battery
discharges**; `speed_mps` >= 0 along the direction of travel; `heading_deg` 0 = north, clockwise.
"""

from __future__ import annotations

import bisect
import io
import math
import os
import re
import tempfile
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biro_core.errors import BiroInputError, printable

FORMAT_VERSION = "1"

REQUIRED: tuple[str, ...] = ("t_s", "speed_mps", "battery_voltage_v", "battery_current_a")
OPTIONAL: tuple[str, ...] = (
    "soc_pct",
    "pressure_pa",
    "ambient_temp_c",
    "lat_deg",
    "lon_deg",
    "gnss_alt_m",
    "pdop",
    "heading_deg",
    "elevation_m",
    "accel_pedal",
    "brake_pedal",
    "aux_power_w",
    "accel_long_mps2",
)
KNOWN: tuple[str, ...] = REQUIRED + OPTIONAL

DEFAULT_META: dict[str, str] = {"vehicle": "biro", "crew_mass_kg": "80"}

# Physically possible ranges, inclusive unless noted in LIMIT_OPEN_LOW. A value outside is an
# "impossible value": the row is reported and skipped. Wide on purpose: they catch garbage
# (sign errors, unit slips by 1000, sentinel values), not unusual rides.
LIMITS: dict[str, tuple[float, float]] = {
    "t_s": (-math.inf, math.inf),
    "speed_mps": (0.0, 100.0),
    "battery_voltage_v": (0.0, 1000.0),
    "battery_current_a": (-2000.0, 2000.0),
    "soc_pct": (0.0, 100.0),
    "pressure_pa": (20_000.0, 120_000.0),
    "ambient_temp_c": (-90.0, 70.0),
    "lat_deg": (-90.0, 90.0),
    "lon_deg": (-180.0, 180.0),
    "gnss_alt_m": (-1000.0, 10_000.0),
    "pdop": (0.0, 1000.0),
    "heading_deg": (-360.0, 360.0),
    "elevation_m": (-1000.0, 10_000.0),
    "accel_pedal": (0.0, 1.0),
    "brake_pedal": (0.0, 1.0),
    "aux_power_w": (-1000.0, 200_000.0),
    "accel_long_mps2": (-50.0, 50.0),
}
LIMIT_OPEN_LOW: frozenset[str] = frozenset({"battery_voltage_v"})  # voltage must be > 0

# printf formats used by write_telemetry (the precision each sensor really has, plus a margin).
FLOAT_FORMAT: dict[str, str] = {
    "t_s": "%.3f",
    "speed_mps": "%.3f",
    "battery_voltage_v": "%.2f",
    "battery_current_a": "%.2f",
    "soc_pct": "%.2f",
    "pressure_pa": "%.1f",
    "ambient_temp_c": "%.2f",
    "lat_deg": "%.7f",
    "lon_deg": "%.7f",
    "gnss_alt_m": "%.2f",
    "pdop": "%.2f",
    "heading_deg": "%.1f",
    "elevation_m": "%.2f",
    "accel_pedal": "%.3f",
    "brake_pedal": "%.3f",
    "aux_power_w": "%.1f",
    "accel_long_mps2": "%.3f",
}
EXTRA_FORMAT = "%.10g"
MAX_REPORTED_VALUE = 60  # characters of a bad cell kept in a RowIssue


@dataclass
class RowIssue:
    """One reported and skipped row: `line` is the 1-based line number in the source file."""

    line: int
    column: str
    value: str
    reason: str

    def __str__(self) -> str:
        return f"line {self.line}, column {self.column!r}, value {self.value!r}: {self.reason}"


@dataclass
class Telemetry:
    """One ride: columns in contract names and units (float64, NaN = empty cell).

    `meta` holds the '# key: value' lines; `vehicle` and `crew_mass_kg` fall back to the
    contract defaults. `issues` lists the rows that were reported and skipped while reading.
    `extra_columns` are unknown columns, kept (numeric ones in `columns`, text ones in
    `extra_text`) and ignored by the physics.
    """

    columns: dict[str, np.ndarray]
    meta: dict[str, str] = field(default_factory=dict)
    issues: list[RowIssue] = field(default_factory=list)
    source: str = ""
    extra_columns: list[str] = field(default_factory=list)
    extra_text: dict[str, list[str]] = field(default_factory=dict)

    def __len__(self) -> int:
        for arr in self.columns.values():
            return int(arr.shape[0])
        for vals in self.extra_text.values():
            return len(vals)
        return 0

    def has(self, name: str) -> bool:
        """True when the column exists and holds at least one value (not all NaN)."""
        arr = self.columns.get(name)
        return arr is not None and arr.size > 0 and bool(np.any(~np.isnan(arr)))

    def column(self, name: str) -> np.ndarray:
        """The column as a float64 array; a clear BiroInputError when the ride lacks it."""
        arr = self.columns.get(name)
        if arr is None:
            where = f" in {self.source}" if self.source else ""
            have = ", ".join(self.columns) or "none"
            raise BiroInputError(f"missing column {name!r}{where} (columns: {have})")
        return arr

    @property
    def vehicle(self) -> str:
        return self.meta.get("vehicle", DEFAULT_META["vehicle"]).strip() or DEFAULT_META["vehicle"]

    @property
    def crew_mass_kg(self) -> float:
        return _crew_mass(self.meta.get("crew_mass_kg", DEFAULT_META["crew_mass_kg"]), self.source)

    @property
    def duration_s(self) -> float:
        t = self.columns.get("t_s")
        if t is None or t.size == 0:
            return 0.0
        return float(t[-1] - t[0])

    def select(self, mask: np.ndarray) -> Telemetry:
        """A copy with only the rows where `mask` is true (meta, issues, source kept)."""
        mask = np.asarray(mask)
        idx = np.flatnonzero(mask) if mask.dtype == bool else mask
        return Telemetry(
            columns={k: v[idx].copy() for k, v in self.columns.items()},
            meta=dict(self.meta),
            issues=list(self.issues),
            source=self.source,
            extra_columns=list(self.extra_columns),
            extra_text={k: [v[i] for i in idx] for k, v in self.extra_text.items()},
        )


def _crew_mass(text: str, source: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0.0 <= value <= 2000.0):
        where = f" in {source}" if source else ""
        raise BiroInputError(f"metadata crew_mass_kg{where} is {text!r}: expected kilograms, 0..2000")
    return value


def _short(value: str) -> str:
    return value if len(value) <= MAX_REPORTED_VALUE else value[: MAX_REPORTED_VALUE - 3] + "..."


def gunzip_tolerant(raw: bytes) -> tuple[bytes, bool]:
    """Decompress gzip data; a truncated stream gives what decompresses and True.

    A logger that lost power leaves a cut gzip file; its complete rows are still good data.
    """
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        out = d.decompress(raw)
    except zlib.error:
        return b"", True
    return out, not d.eof


def cut_partial_last_line(text: str) -> tuple[str, str]:
    """Split off an incomplete last line (no newline after it): (complete text, the fragment)."""
    if not text or text.endswith(("\n", "\r")):
        return text, ""
    k = max(text.rfind("\n"), text.rfind("\r"))
    return text[: k + 1], text[k + 1 :]


def open_text(path: Path, what: str = "telemetry file", encoding: str | None = None) -> tuple[str, str]:
    """The file as text and, for a truncated gzip file, the cut-off last line (else '').

    gzip is found by its magic number; `encoding`, else UTF-8 (BOM tolerated), else latin-1.
    Shared by every reader of logged text (telemetry CSV, `biro import`).
    """
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise BiroInputError(f"{what} not found: {path}") from None
    except OSError as exc:
        raise BiroInputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    truncated = False
    if raw[:2] == b"\x1f\x8b":
        raw, truncated = gunzip_tolerant(raw)  # a cut file keeps its complete rows
        if not raw:
            raise BiroInputError(f"{path}: damaged gzip data, nothing could be decompressed")
    if encoding:
        text = raw.decode(encoding, errors="replace")
    else:
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")
    fragment = ""
    if truncated:
        text, fragment = cut_partial_last_line(text)
    return text, fragment


def read_telemetry(path: str | Path) -> Telemetry:
    """Read a telemetry CSV (contract §1); refuse it when unusable, report and skip bad rows."""
    path = Path(path)
    text, fragment = open_text(path)
    tel = parse_telemetry(text, source=str(path))
    if fragment:
        line = len(text.splitlines()) + 1
        tel.issues.append(RowIssue(line, "*", _short(fragment), "incomplete last line of a truncated gzip file"))
    return tel


@dataclass
class CsvHead:
    """A biro CSV's head: the '# key: value' metadata, the column names, and the data lines (with their
    1-based line numbers; blank and '#' lines after the header skipped). Shared by the telemetry CSV and
    the route file (biro_core.routefile), so both read metadata and headers the same way."""

    meta: dict[str, str]
    names: list[str]
    header_line: int
    data: list[str]
    line_no: list[int]


def split_csv_head(text: str, source: str, version_key: str, required: Sequence[str]) -> CsvHead:
    """Split CSV text into metadata, header and data lines; refuse (one line) a missing header, another
    format version than FORMAT_VERSION, an empty or repeated column name, a missing required column."""
    lines = text.splitlines()
    meta: dict[str, str] = {}
    header_idx = -1
    for i, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if ":" in body:
                key, _, value = body.partition(":")
                meta[key.strip()] = value.strip()
            continue
        header_idx = i
        break
    if header_idx < 0:
        raise BiroInputError(f"{source}: no header line (empty file or only comments)")

    version = meta.get(version_key)
    if version is not None and version != FORMAT_VERSION:
        raise BiroInputError(f"{source}: unsupported {version_key} version {printable(version)!r} (this reads 1)")

    names = [c.strip().strip('"').strip() for c in lines[header_idx].split(",")]
    seen: set[str] = set()
    for name in names:
        if not name:
            raise BiroInputError(f"{source}, line {header_idx + 1}: empty column name in header")
        if name in seen:
            raise BiroInputError(f"{source}, line {header_idx + 1}: column {printable(name)!r} appears twice")
        seen.add(name)
    missing = [c for c in required if c not in seen]
    if missing:
        raise BiroInputError(
            f"{source}: missing required column(s) {', '.join(missing)} "
            f"(header on line {header_idx + 1}: {printable(', '.join(names), 160)})"
        )
    data: list[str] = []
    line_no: list[int] = []
    for i in range(header_idx + 1, len(lines)):
        line = lines[i]
        if not line or line.isspace() or line.lstrip().startswith("#"):
            continue
        data.append(line)
        line_no.append(i + 1)
    return CsvHead(meta, names, header_idx + 1, data, line_no)


def parse_telemetry(text: str, source: str = "<text>") -> Telemetry:
    """Parse telemetry CSV text; `source` names it in messages."""
    head = split_csv_head(text, source, "biro-telemetry", REQUIRED)
    meta, names, data, line_no = head.meta, head.names, head.data, head.line_no
    if "crew_mass_kg" in meta:
        _crew_mass(meta["crew_mass_kg"], source)

    # Data rows. Fast path: purely numeric text goes through numpy's C parser in one call;
    # anything else (letters, ragged rows) takes the per-column path that pinpoints each cell.
    issues: list[RowIssue] = []
    columns, extra_text, extra_columns, lines_arr, bad = _parse_rows(data, line_no, names, issues)

    issues_v, bad_v = _validate(columns, lines_arr, already_bad=bad)
    issues.extend(issues_v)
    bad |= bad_v
    keep = ~bad
    tel = Telemetry(
        columns={k: v[keep] for k, v in columns.items()},
        meta=meta,
        issues=sorted(issues, key=lambda r: (r.line, r.column)),
        source=source,
        extra_columns=extra_columns,
        extra_text={k: [v for v, ok in zip(vals, keep, strict=True) if ok] for k, vals in extra_text.items()},
    )
    if len(tel) == 0:
        detail = f"; first problem: {tel.issues[0]}" if tel.issues else ""
        raise BiroInputError(f"{source}: no usable data rows ({len(tel.issues)} reported){detail}")
    return tel


_Parsed = tuple[dict[str, np.ndarray], dict[str, list[str]], list[str], np.ndarray, np.ndarray]


def _parse_rows(data: list[str], line_no: list[int], names: list[str], issues: list[RowIssue]) -> _Parsed:
    """Data lines -> (columns, extra_text, extra_columns, line numbers, bad-row mask).

    Three speeds: a clean file goes through numpy's C parser in one call; a file with a few
    bad lines has its clean lines parsed that way and only the suspicious ones cell by cell;
    anything else (e.g. a text column on every line) is parsed cell by cell throughout.
    """
    ncol = len(names)
    grid = _fast_grid(data, ncol)
    if grid is not None:
        extra = [nm for nm in names if nm not in KNOWN]
        cols = {nm: grid[:, j].copy() for j, nm in enumerate(names)}
        return cols, {}, extra, np.asarray(line_no, dtype=np.int64), np.zeros(len(data), dtype=bool)
    if data:
        suspicious = np.fromiter(
            (ln.count(",") != ncol - 1 or _NOT_NUMERIC.search(ln) is not None for ln in data),
            dtype=bool,
            count=len(data),
        )
        if suspicious.mean() < 0.5:
            clean = np.flatnonzero(~suspicious)
            grid = _fast_grid([data[k] for k in clean], ncol)
            if grid is not None:
                sus = np.flatnonzero(suspicious)
                sub: list[RowIssue] = []
                s_cols, s_text, extra, s_lines, s_bad = _slow_rows(
                    [data[k] for k in sus], [line_no[k] for k in sus], names, sub
                )
                if not s_text:  # no unknown column turned out to be text: merge in file order
                    lines_all = np.concatenate([np.asarray(line_no, dtype=np.int64)[clean], s_lines])
                    order = np.argsort(lines_all, kind="stable")
                    cols = {
                        nm: np.concatenate([grid[:, j], s_cols[nm]])[order] for j, nm in enumerate(names)
                    }
                    bad = np.concatenate([np.zeros(clean.size, dtype=bool), s_bad])[order]
                    issues.extend(sub)
                    return cols, {}, extra, lines_all[order], bad
    return _slow_rows(data, line_no, names, issues)


def _slow_rows(data: list[str], line_no: list[int], names: list[str], issues: list[RowIssue]) -> _Parsed:
    """Cell by cell: every bad cell of a known column is reported with its line and text."""
    ncol = len(names)
    rows: list[list[str]] = []
    kept_lines: list[int] = []
    for line, ln in zip(data, line_no, strict=True):
        cells = line.split(",")
        if len(cells) != ncol:
            issues.append(RowIssue(ln, "*", _short(line), f"expected {ncol} fields, found {len(cells)}"))
            continue
        rows.append(cells)
        kept_lines.append(ln)
    lines_arr = np.asarray(kept_lines, dtype=np.int64)
    n = len(rows)
    if n:
        cols_raw = [np.asarray([c.strip().strip('"') for c in col], dtype=str) for col in zip(*rows, strict=True)]
    else:
        cols_raw = [np.empty(0, dtype=str) for _ in names]
    columns: dict[str, np.ndarray] = {}
    extra_text: dict[str, list[str]] = {}
    extra_columns: list[str] = []
    bad = np.zeros(n, dtype=bool)
    for j, name in enumerate(names):
        cells_j = cols_raw[j]
        values, unparsable, nantext = _to_float(cells_j)
        if name in KNOWN:
            for k in np.flatnonzero(unparsable):
                issues.append(RowIssue(int(lines_arr[k]), name, _short(str(cells_j[k])), "not a number"))
            for k in np.flatnonzero(nantext & ~bad):
                issues.append(RowIssue(int(lines_arr[k]), name, str(cells_j[k]), "not a finite number"))
            bad |= unparsable | nantext
            columns[name] = values
        else:
            extra_columns.append(name)
            if np.any(unparsable):
                extra_text[name] = [str(c) for c in cells_j]
            else:
                columns[name] = values
    return columns, extra_text, extra_columns, lines_arr, bad


def _fast_grid(data: list[str], ncol: int) -> np.ndarray | None:
    """All rows as a float grid when the text is plain numbers and empty cells, else None.

    Letters other than exponents (nan, inf, garbage) and ragged rows send the caller to the
    per-cell path, so an explicit 'nan' is reported there and never confused with an empty cell.
    """
    if not data:
        return np.empty((0, ncol))
    block = "\n".join(data)
    if _NOT_NUMERIC.search(block):
        return None
    # empty cells -> nan (twice for runs of empties), at line starts and ends too
    block = block.replace(",,", ",nan,").replace(",,", ",nan,")
    block = "\n" + block.replace("\n,", "\nnan,").replace(",\n", ",nan\n") + "\n"
    block = block.replace("\n,", "\nnan,").replace(",\n", ",nan\n")
    try:
        grid = np.loadtxt(io.StringIO(block), delimiter=",", dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        return None
    if grid.shape != (len(data), ncol):
        return None
    return grid


_NOT_NUMERIC = re.compile(r"[^0-9eE+\-.,\n \t]")


def _to_float(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells (stripped str array) to float64; empty -> NaN.

    Returns (values, unparsable mask, explicit-NaN-text mask): an empty cell is a missing
    value, but the text 'nan' is an issue, so the two must be told apart here.
    """
    empty = cells == ""
    try:
        values = np.where(empty, "nan", cells).astype(np.float64)
        unparsable = np.zeros(cells.shape, dtype=bool)
    except ValueError:
        values = np.full(cells.shape, np.nan)
        unparsable = np.zeros(cells.shape, dtype=bool)
        for k, c in enumerate(cells.tolist()):
            if c == "":
                continue
            try:
                values[k] = float(c)
            except ValueError:
                unparsable[k] = True
    nantext = np.isnan(values) & ~empty & ~unparsable
    return values, unparsable, nantext


def _validate(
    columns: Mapping[str, np.ndarray], lines: np.ndarray, already_bad: np.ndarray | None = None
) -> tuple[list[RowIssue], np.ndarray]:
    """Check known columns row by row (vectorised): not finite, out of range, missing required
    values, time going backwards. Returns the issues and the mask of rows to skip.

    Empty (NaN) cells in optional columns are missing values, not issues; explicit NaN/inf
    text shows up as NaN/inf only where the cell was not empty, so callers that build columns
    from other sources pass NaN for "missing" and get no issue for it.
    """
    n = lines.shape[0]
    bad = np.zeros(n, dtype=bool) if already_bad is None else already_bad.copy()
    issues: list[RowIssue] = []

    def report(mask: np.ndarray, name: str, values: np.ndarray, reason: str) -> None:
        for k in np.flatnonzero(mask):
            v = values[k]
            issues.append(RowIssue(int(lines[k]), name, _fmt_value(v), reason))

    for name, values in columns.items():
        if name not in LIMITS:
            continue
        lo, hi = LIMITS[name]
        nan = np.isnan(values)
        inf = np.isinf(values)
        if name in REQUIRED:
            m = nan & ~bad
            report(m, name, values, "required value missing")
            bad |= m
        m = inf & ~bad
        report(m, name, values, "not a finite number")
        bad |= m
        finite = ~nan & ~inf
        with np.errstate(invalid="ignore"):
            low = (values <= lo) if name in LIMIT_OPEN_LOW else (values < lo)
            out = finite & (low | (values > hi)) & ~bad
        if np.any(out):
            rng = f"({lo:g}, {hi:g}]" if name in LIMIT_OPEN_LOW else f"[{lo:g}, {hi:g}]"
            report(out, name, values, f"impossible value, outside {rng}")
            bad |= out

    t = columns.get("t_s")
    if t is not None and n:
        # Keep the longest non-decreasing run of time stamps, so that a clock glitch (a few
        # rows far ahead) costs those rows only, not every row after them; the rest are
        # reported. Plain files (already in order) skip the search.
        good = np.flatnonzero(~bad)
        tg = t[good]
        if tg.size > 1 and np.any(np.diff(tg) < 0):
            keep = _longest_nondecreasing(tg)
            kept_t = np.where(keep, tg, -np.inf)
            prev_max = np.maximum.accumulate(kept_t)
            for k in np.flatnonzero(~keep):
                before = prev_max[k - 1] if k > 0 else -np.inf
                if tg[k] < before:
                    reason = f"time goes backwards (earlier than {before:.6g} s on a previous row)"
                else:
                    reason = "time jumps ahead of the rows after it (clock glitch)"
                issues.append(RowIssue(int(lines[good[k]]), "t_s", _fmt_value(tg[k]), reason))
            bad[good[~keep]] = True
    return issues, bad


def _longest_nondecreasing(t: np.ndarray) -> np.ndarray:
    """Mask of a longest non-decreasing subsequence; O(n log n).

    Longest = fewest rows dropped. Among equally long ones, the earliest rows are kept, so a
    late row that goes backwards is the one reported (as the contract reads), while a glitch
    that runs ahead of thousands of good rows is what gets dropped.
    """
    n = t.size
    # length of the longest non-decreasing run *starting* at i: patience sorting on the
    # reversed, negated sequence gives the longest run *ending* at each reversed position
    r = (-t[::-1]).tolist()
    tails: list[float] = []
    start_len = np.empty(n, dtype=np.int64)
    for i, x in enumerate(r):
        j = bisect.bisect_right(tails, x)
        if j == len(tails):
            tails.append(x)
        else:
            tails[j] = x
        start_len[n - 1 - i] = j + 1
    keep = np.zeros(n, dtype=bool)
    need = len(tails)
    last = -math.inf
    for i in range(n):
        if need == 0:
            break
        if start_len[i] == need and t[i] >= last:
            keep[i] = True
            last = t[i]
            need -= 1
    return keep


def _fmt_value(v: float) -> str:
    if np.isnan(v):
        return ""
    return repr(float(v)) if not float(v).is_integer() else f"{v:g}"


def telemetry_from_columns(
    columns: Mapping[str, Sequence[float] | np.ndarray],
    meta: Mapping[str, str] | None = None,
    *,
    source: str = "",
    validate: bool = True,
    line_numbers: Sequence[int] | np.ndarray | None = None,
    issues: Sequence[RowIssue] | None = None,
) -> Telemetry:
    """Build a Telemetry from arrays (simulator, importers, bag export).

    Every column must have the same length; the required columns must be present. With
    `validate`, rows failing the same checks as `read_telemetry` are reported and dropped;
    `line_numbers` (default 1..n) say where each row came from, for the messages. NaN means
    "missing" (no issue in optional columns). `issues` are earlier ones (e.g. from a parser) to keep.
    """
    arrays: dict[str, np.ndarray] = {}
    length: int | None = None
    for name, values in columns.items():
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
        if length is None:
            length = arr.shape[0]
        elif arr.shape[0] != length:
            raise BiroInputError(
                f"{source or 'telemetry'}: column {name!r} has {arr.shape[0]} values, expected {length}"
            )
        arrays[name] = arr.copy()
    missing = [c for c in REQUIRED if c not in arrays]
    if missing:
        raise BiroInputError(f"{source or 'telemetry'}: missing required column(s) {', '.join(missing)}")
    n = length or 0
    lines = np.arange(1, n + 1) if line_numbers is None else np.asarray(line_numbers, dtype=np.int64)
    if lines.shape[0] != n:
        raise BiroInputError(f"{source or 'telemetry'}: {lines.shape[0]} line numbers for {n} rows")
    all_issues = list(issues or [])
    if validate and n:
        found, bad = _validate(arrays, lines)
        all_issues.extend(found)
        arrays = {k: v[~bad] for k, v in arrays.items()}
    return Telemetry(
        columns=arrays,
        meta={str(k): str(v) for k, v in (meta or {}).items()},
        issues=sorted(all_issues, key=lambda r: (r.line, r.column)),
        source=source,
        extra_columns=[c for c in arrays if c not in KNOWN],
    )


# a formatted non-finite number as a whole cell: NaN and inf are written as empty cells
_NONFINITE = re.compile(r"(?m)(?<![^,\n])-?(?:nan|inf)(?=,|$)")


def write_telemetry(
    path: str | Path, tel: Telemetry, float_format: dict[str, str] | None = None
) -> None:
    """Write a telemetry CSV: metadata first ('# biro-telemetry: 1' on line 1), then the header
    and one row per sample; NaN becomes an empty cell. The file is replaced atomically.

    `float_format` overrides the per-column printf formats of FLOAT_FORMAT (e.g. {'t_s': '%.4f'}).
    """
    path = Path(path)
    if path.is_dir():  # else the atomic rename would fail naming its temporary file
        raise BiroInputError(f"cannot write {printable(path, 200)}: it is a folder; give a file name (OUT.csv)")
    formats = dict(FLOAT_FORMAT)
    if float_format:
        formats.update(float_format)
    n = len(tel)
    names = list(tel.columns)
    for name in tel.extra_text:
        if name not in names:
            names.append(name)
    missing = [c for c in REQUIRED if c not in tel.columns]
    if missing:
        raise BiroInputError(f"cannot write {path}: missing required column(s) {', '.join(missing)}")

    cols: list[list] = []
    fmts: list[str] = []
    for name in names:
        if name in tel.columns:
            arr = np.asarray(tel.columns[name], dtype=np.float64)
            if arr.shape[0] != n:
                raise BiroInputError(f"cannot write {path}: column {name!r} has {arr.shape[0]} rows, not {n}")
            cols.append((arr + 0.0).tolist())  # + 0.0 turns -0.0 into 0.0
            fmts.append(formats.get(name, EXTRA_FORMAT))
        else:
            cols.append([v.replace(",", ";") for v in tel.extra_text[name]])
            fmts.append("%s")

    buf = io.StringIO()
    meta = {"biro-telemetry": FORMAT_VERSION}
    meta.update({k: v for k, v in tel.meta.items() if k != "biro-telemetry"})
    for key, value in meta.items():
        buf.write(f"# {key}: {str(value).replace(chr(10), ' ')}\n")
    buf.write(",".join(names) + "\n")
    if n:
        row_fmt = ",".join(fmts)
        body = "\n".join([row_fmt % row for row in zip(*cols, strict=True)]) + "\n"
        if "nan" in body or "inf" in body:
            body = _NONFINITE.sub("", body)
        buf.write(body)

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=str(path.parent))
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(buf.getvalue())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
