"""Route files (contract §8): a ride before it is driven, as a booking or a navigation app knows it.

```
# biro-route: 1
# vehicle: bmw_i3
# crew_mass_kg: 80
# ambient_temp_c: 4.5
# soc_pct: 82
# start_utc: 2019-01-15T07:42:00Z
distance_m,elevation_m,lat_deg,lon_deg,speed_limit_mps,stop
```

`distance_m` is required, non-decreasing and starts at 0; the other columns are optional and may
be empty. `stop` is 1 at a stop line. As for rides (contract §1, `biro_core.telemetry`), a bad row
is reported (line, column, value, reason) and skipped, the good rows are kept; the parsing helpers
are the telemetry reader's (one home for "what is a bad cell").

Also here: `route_from_ride`, the route of a recorded ride (what the study and the tests predict
before the ride), and `write_route`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

from biro_core.errors import BiroInputError, printable
from biro_core.telemetry import (
    RowIssue,
    Telemetry,
    _crew_mass,
    _fmt_value,
    _longest_nondecreasing,
    _short,
    _to_float,
    open_text,
    split_csv_head,
)

FORMAT_VERSION = "1"
REQUIRED: tuple[str, ...] = ("distance_m",)
OPTIONAL: tuple[str, ...] = ("elevation_m", "lat_deg", "lon_deg", "speed_limit_mps", "stop")
KNOWN: tuple[str, ...] = REQUIRED + OPTIONAL
LIMITS: dict[str, tuple[float, float]] = {
    "distance_m": (0.0, 5.0e6),
    "elevation_m": (-1000.0, 10_000.0),
    "lat_deg": (-90.0, 90.0),
    "lon_deg": (-180.0, 180.0),
    "speed_limit_mps": (0.0, 100.0),
    "stop": (0.0, 1.0),
}
META_LIMITS: dict[str, tuple[float, float]] = {"ambient_temp_c": (-90.0, 70.0), "soc_pct": (0.0, 100.0)}
FORMATS: dict[str, str] = {
    "distance_m": "%.2f", "elevation_m": "%.2f", "lat_deg": "%.7f", "lon_deg": "%.7f",
    "speed_limit_mps": "%.2f", "stop": "%d",
}
STOP_MIN_S = 3.0  # a recorded ride "stopped" where it stood at least this long (route_from_ride)


@dataclass
class RouteFile:
    """A route: columns on distance (float arrays, NaN = empty cell), metadata, the reported rows."""

    columns: dict[str, np.ndarray]
    meta: dict[str, str] = field(default_factory=dict)
    issues: list[RowIssue] = field(default_factory=list)
    source: str = ""

    @property
    def distance_m(self) -> np.ndarray:
        return self.columns["distance_m"]

    @property
    def length_m(self) -> float:
        return float(self.distance_m[-1])

    def column(self, name: str) -> np.ndarray | None:
        """The column when it holds at least one value, else None."""
        arr = self.columns.get(name)
        return arr if arr is not None and np.isfinite(arr).any() else None

    @property
    def vehicle(self) -> str | None:
        return self.meta.get("vehicle") or None

    @property
    def crew_mass_kg(self) -> float:
        return _crew_mass(self.meta.get("crew_mass_kg", "80"), self.source)

    def _meta_number(self, key: str) -> float | None:
        text = self.meta.get(key)
        if text is None or text == "":
            return None
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        lo, hi = META_LIMITS[key]
        if not (math.isfinite(value) and lo <= value <= hi):
            raise BiroInputError(
                f"{printable(self.source, 200) or 'route'}: metadata {key} is {printable(text)!r}, "
                f"expected {lo:g}..{hi:g}"
            )
        return value

    @property
    def ambient_temp_c(self) -> float | None:
        return self._meta_number("ambient_temp_c")

    @property
    def soc_pct(self) -> float | None:
        return self._meta_number("soc_pct")

    @property
    def start_utc(self) -> datetime | None:
        """The start time, or None when absent or not ISO 8601 (a note, not an error: it is optional)."""
        text = self.meta.get("start_utc", "").strip()
        if not text:
            return None
        try:
            return datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            return None

    def elevation(self) -> np.ndarray | None:
        """Elevation with empty cells interpolated along distance (None when there is none)."""
        z = self.column("elevation_m")
        if z is None:
            return None
        ok = np.isfinite(z)
        return np.interp(self.distance_m, self.distance_m[ok], z[ok])


def read_route(path: str | Path) -> RouteFile:
    """Read a route file (contract §8); refuse it when unusable, report and skip bad rows."""
    p = Path(path)
    if p.is_dir():
        raise BiroInputError(f"route {printable(p, 200)}: is a folder, not a route file")
    text, _fragment = open_text(p, what="route file")
    return parse_route(text, source=str(p))


def parse_route(text: str, source: str = "<route>") -> RouteFile:
    """Parse route text; `source` names it in messages."""
    where = printable(source, 200)
    head = split_csv_head(text, where, "biro-route", REQUIRED)
    meta, names = head.meta, head.names
    issues: list[RowIssue] = []
    rows: list[list[str]] = []
    line_no: list[int] = []
    for line, ln in zip(head.data, head.line_no, strict=True):
        cells = line.split(",")
        if len(cells) != len(names):
            issues.append(RowIssue(ln, "*", printable(_short(line)),
                                   f"expected {len(names)} fields, found {len(cells)}"))
            continue
        rows.append([c.strip().strip('"') for c in cells])
        line_no.append(ln)
    lines_arr = np.asarray(line_no, dtype=np.int64)
    bad = np.zeros(len(rows), dtype=bool)
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        if name not in KNOWN:
            continue  # unknown columns are ignored, as in rides
        cells = np.asarray([r[j] for r in rows], dtype=str) if rows else np.empty(0, dtype=str)
        values, unparsable, nantext = _to_float(cells)
        for k in np.flatnonzero(unparsable | nantext):
            issues.append(RowIssue(int(lines_arr[k]), name, printable(_short(str(cells[k]))), "not a number"))
        bad |= unparsable | nantext
        lo, hi = LIMITS[name]
        finite = np.isfinite(values)
        with np.errstate(invalid="ignore"):
            out = (np.isinf(values) | (finite & ((values < lo) | (values > hi)))) & ~bad
        if name == "stop":
            out |= finite & (values != 0.0) & (values != 1.0) & ~bad
        for k in np.flatnonzero(out):
            issues.append(RowIssue(int(lines_arr[k]), name, _fmt_value(values[k]),
                                   f"impossible value, outside [{lo:g}, {hi:g}]"))
        bad |= out
        if name == "distance_m":
            missing = ~finite & ~bad
            for k in np.flatnonzero(missing):
                issues.append(RowIssue(int(lines_arr[k]), name, "", "required value missing"))
            bad |= missing
        columns[name] = values
    d = columns["distance_m"]
    good = np.flatnonzero(~bad)
    if good.size > 1 and np.any(np.diff(d[good]) < 0):
        keep = _longest_nondecreasing(d[good])
        for k in np.flatnonzero(~keep):
            issues.append(RowIssue(int(lines_arr[good[k]]), "distance_m", _fmt_value(d[good[k]]),
                                   "distance goes backwards (the route's distance must not decrease)"))
        bad[good[~keep]] = True
    issues.sort(key=lambda r: (r.line, r.column))  # in file order, as rides report them
    route = RouteFile({k: v[~bad] for k, v in columns.items()}, meta, issues, source)
    if int((~bad).sum()) < 2:
        detail = f"; first problem: {route.issues[0]}" if route.issues else ""
        raise BiroInputError(f"{where}: fewer than 2 usable route rows ({len(route.issues)} reported){detail}")
    if route.distance_m[0] != 0.0:
        raise BiroInputError(f"{where}: distance_m must start at 0 (first usable row: {route.distance_m[0]:g} m)")
    if route.length_m <= 0.0:
        raise BiroInputError(f"{where}: the route has no length (distance_m ends at 0)")
    for key in META_LIMITS:  # refuse a bad ambient_temp_c / soc_pct now, not in the middle of a prediction
        route._meta_number(key)
    return route


def write_route(path: str | Path, route: RouteFile) -> None:
    """Write a route file: metadata ('# biro-route: 1' first), header, rows; NaN as an empty cell."""
    names = [n for n in KNOWN if n in route.columns]
    meta = {"biro-route": FORMAT_VERSION, **{k: v for k, v in route.meta.items() if k != "biro-route"}}
    out = [f"# {k}: {str(v).replace(chr(10), ' ')}" for k, v in meta.items()]
    out.append(",".join(names))
    cols = [np.asarray(route.columns[n], dtype=float) for n in names]
    for row in zip(*cols, strict=True):
        out.append(",".join("" if not np.isfinite(v) else FORMATS[n] % v for n, v in zip(names, row, strict=True)))
    Path(path).write_text("\n".join(out) + "\n", encoding="utf-8")


def held_value(d: np.ndarray, d_rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The value of the last row at or before each d (a speed limit holds until the next sign); NaN rows skipped."""
    ok = np.isfinite(values)
    if not ok.any():
        return np.full(d.shape, np.nan)
    dr, vr = d_rows[ok], values[ok]
    idx = np.clip(np.searchsorted(dr, d, side="right") - 1, 0, dr.size - 1)
    return vr[idx]


def route_from_ride(tel: Telemetry, step_m: float = 10.0, stops: bool = False) -> RouteFile:
    """The route of a recorded ride, as a planner would give it: distance every `step_m` along the
    driven speed, elevation (`elevation_m`, else GNSS altitude), lat/lon when logged; ambient
    temperature and SOC at the start, crew and start time from the metadata.

    With `stops`, `stop` is 1 where the car stood at least STOP_MIN_S: that is what the ride did, not
    what a planner knows (a planner knows stop lines, not which lights are red), so the study leaves
    it out by default. A logged `speed_limit_mps` column is carried, so history rides can teach the limits."""
    from biro_core.numerics import cumulative_trapezoid

    t = np.asarray(tel.column("t_s"), dtype=float)
    v = np.nan_to_num(np.asarray(tel.column("speed_mps"), dtype=float))
    dist = cumulative_trapezoid(v, t)
    total = float(dist[-1])
    if total <= step_m:
        raise BiroInputError(f"{printable(tel.source, 200) or 'ride'}: the ride covers only {total:.0f} m, no route")
    grid = np.append(np.arange(0.0, total, step_m), total)
    d_u, first = np.unique(dist, return_index=True)
    cols: dict[str, np.ndarray] = {"distance_m": grid}
    for name, src in (("elevation_m", "elevation_m"), ("elevation_m", "gnss_alt_m"), ("lat_deg", "lat_deg"),
                      ("lon_deg", "lon_deg")):
        if name in cols or not tel.has(src):
            continue
        y = np.asarray(tel.columns[src], dtype=float)[first]
        ok = np.isfinite(y)
        if ok.sum() >= 2:
            cols[name] = np.interp(grid, d_u[ok], y[ok])
    if tel.has("speed_limit_mps"):  # a logged limit holds until the next sign: held, not interpolated
        cols["speed_limit_mps"] = held_value(grid, dist, np.asarray(tel.columns["speed_limit_mps"], dtype=float))
    if stops:
        flag = np.zeros(grid.size)
        standing = v < 0.3
        edges = np.diff(np.r_[0, standing.astype(int), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            if t[b - 1] - t[a] >= STOP_MIN_S and dist[a] > 1.0:
                flag[min(grid.size - 1, int(np.searchsorted(grid, dist[a])))] = 1.0
        cols["stop"] = flag
    meta = {"vehicle": tel.vehicle, "crew_mass_kg": f"{tel.crew_mass_kg:g}"}
    for key, col in (("ambient_temp_c", "ambient_temp_c"), ("soc_pct", "soc_pct")):
        if tel.has(col):
            arr = tel.columns[col]
            meta[key] = f"{float(arr[np.flatnonzero(np.isfinite(arr))[0]]):.2f}"
    if tel.meta.get("start_utc"):
        meta["start_utc"] = tel.meta["start_utc"]
    return RouteFile(columns=cols, meta=meta, source=f"route of {tel.source}")
