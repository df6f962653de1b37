"""The Parquet tables of `biro fleet` (pyarrow): rides.parquet and vehicles.parquet (contract §10).

rides.parquet starts with the contract's columns in its order, then what else a ride row carries
(the tracked parameters with their standard errors, path, content hash, worker, …). vehicles.parquet
has one row per car: its joint fit, its current parameters, the effects found (flags), ride counts
and its distances from its own history and from the fleet.
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from biro_fleet.history import CarHistory, flag_json

RIDE_COLUMNS: list[tuple[str, pa.DataType]] = [
    ("vehicle_id", pa.string()),
    ("ride_id", pa.string()),
    ("start_utc", pa.timestamp("us", tz="UTC")),
    ("distance_m", pa.float64()),
    ("energy_wh", pa.float64()),
    ("energy_error_pct", pa.float64()),
    ("rmse_power_w", pa.float64()),
    ("top_effect", pa.string()),
    ("top_effect_params", pa.string()),  # JSON object: parameter -> value (SI, the catalog's units)
    ("significant", pa.bool_()),
    ("error", pa.string()),  # null when the ride was analysed; else why not
]
CONTRACT_RIDE_COLUMNS = [name for name, _ in RIDE_COLUMNS]


def _timestamp(text: Any) -> datetime | None:
    if not text:
        return None
    try:
        dt = datetime.fromisoformat(str(text).replace("Z", "+00:00"))
    except ValueError:
        return None
    return dt if dt.tzinfo else dt.replace(tzinfo=UTC)


def _clean(v: Any) -> Any:
    """Plain Python values (numpy scalars unwrapped), NaN and inf as null."""
    if isinstance(v, np.generic):
        v = v.item()
    return None if isinstance(v, float) and not math.isfinite(v) else v


def rides_table(rows: list[dict[str, Any]]) -> pa.Table:
    """One row per ride: the contract's columns first, every other key of the rows after them."""
    extra = sorted({k for r in rows for k in r} - set(CONTRACT_RIDE_COLUMNS))
    arrays, fields = [], []
    for name, typ in RIDE_COLUMNS:
        vals = [_timestamp(r.get(name)) if name == "start_utc" else _clean(r.get(name)) for r in rows]
        arrays.append(pa.array(vals, type=typ))
        fields.append(pa.field(name, typ))
    for name in extra:
        vals = [_clean(r.get(name)) for r in rows]
        kinds = {type(v) for v in vals if v is not None}
        if kinds <= {int, float} and kinds:
            typ = pa.float64()
            vals = [None if v is None else float(v) for v in vals]
        elif kinds == {bool}:
            typ = pa.bool_()
        else:
            typ = pa.string()
            vals = [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals]
        arrays.append(pa.array(vals, type=typ))
        fields.append(pa.field(name, typ))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def vehicle_row(car: CarHistory, joint: dict[str, Any] | None, rank: int) -> dict[str, Any]:
    rows = car.rows
    ok = [r for r in rows if not r.get("error")]
    stamps = [r.get("start_utc") for r in ok if r.get("start_utc")]
    row: dict[str, Any] = {
        "vehicle_id": car.vehicle_id,
        "rank": rank,
        "rides": len(rows),
        "rides_failed": len(rows) - len(ok),
        "first_utc": min(stamps) if stamps else None,
        "last_utc": max(stamps) if stamps else None,
        "distance_km": sum(r.get("distance_m") or 0.0 for r in ok) / 1000.0,
        "energy_kwh": sum(r.get("energy_wh") or 0.0 for r in ok) / 1000.0,
        "flagged": bool(car.flags),
        "n_flags": len(car.flags),
        "effects_found": [f.effect for f in car.flags],
        "flags_text": [f.describe() for f in car.flags],
        "flags": json.dumps([flag_json(f) for f in car.flags]),
        "history_distance": car.history_distance,
        "fleet_distance": car.fleet_distance,
        "regime_from_ride": str(rows[car.regime_start].get("ride_id")) if rows else None,
    }
    for p, v in car.current.items():
        row[f"current_{p}"] = v
    for p, z in car.fleet_z.items():
        row[f"fleet_z_{p}"] = z
    for p, (slope, se) in car.trend.items():
        row[f"trend_{p}_per_30d"] = slope
        row[f"trend_{p}_per_30d_se"] = se
    for k, v in (joint or {}).items():
        row[f"joint_{k}"] = v
    return row


def vehicles_table(rows: list[dict[str, Any]]) -> pa.Table:
    names = list(dict.fromkeys(k for r in rows for k in r))
    cols = {}
    for n in names:
        vals = [_clean(r.get(n)) for r in rows]
        kinds = {type(v) for v in vals if v is not None}
        if n in ("first_utc", "last_utc"):
            cols[n] = pa.array([_timestamp(v) for v in vals], type=pa.timestamp("us", tz="UTC"))
        elif kinds == {list}:
            cols[n] = pa.array(vals, type=pa.list_(pa.string()))
        elif kinds == {bool}:
            cols[n] = pa.array(vals, type=pa.bool_())
        elif kinds <= {int} and kinds:
            cols[n] = pa.array(vals, type=pa.int64())
        elif kinds <= {int, float} and kinds:
            cols[n] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
        else:
            cols[n] = pa.array([None if v is None else str(v) for v in vals], type=pa.string())
    return pa.table(cols)


def write_table(table: pa.Table, path: str | Path) -> None:
    """Write atomically (a reader never sees half a file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)
