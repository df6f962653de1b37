"""`biro export BAG --csv OUT.csv`: a recorded bag as telemetry CSV v1 (contract §1).

Rows follow the 50 Hz /biro/motor stream (or /biro/battery when a bag has no motor data); every
other signal is held at its last value (zero-order hold, causal) while fresher than `max_age`,
else left empty. Time is the messages' header stamp (bus time), falling back to the bag time.
Signs: the CSV's `battery_current_a` is positive when the battery discharges, the opposite of
sensor_msgs/BatteryState, so the current is negated here. Written with
biro_core.telemetry.write_telemetry, so the rows pass the same checks as any reader applies.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from biro_bringup.bagio import header_stamp_ns, is_closed, repair_bag, typestore
from biro_core.errors import BiroInputError, printable
from biro_core.numerics import hold_last
from biro_core.readers import RideReader
from biro_core.rostime import NS_PER_S
from biro_core.signs import from_battery_state_current
from biro_core.telemetry import RowIssue, Telemetry, telemetry_from_columns, write_telemetry

# topic -> {column: function(msg) -> float}; the base streams first.
EXTRACT: dict[str, dict[str, Any]] = {
    "/biro/motor": {
        "speed_mps": lambda m: m.vehicle_speed_mps,
        "accel_pedal": lambda m: m.accel_pedal,
        "brake_pedal": lambda m: m.brake_pedal,
    },
    "/biro/battery": {
        "battery_voltage_v": lambda m: m.voltage,
        "battery_current_a": lambda m: from_battery_state_current(m.current),  # ROS: − discharging; CSV: +
        "soc_pct": lambda m: 100.0 * m.percentage,
    },
    "/biro/pressure": {"pressure_pa": lambda m: m.fluid_pressure},
    "/biro/ambient_temperature": {"ambient_temp_c": lambda m: m.temperature},
    "/biro/fix": {
        "lat_deg": lambda m: m.latitude if m.status.status >= 0 else math.nan,
        "lon_deg": lambda m: m.longitude if m.status.status >= 0 else math.nan,
        "gnss_alt_m": lambda m: m.altitude if m.status.status >= 0 else math.nan,
    },
    "/biro/gnss": {
        "pdop": lambda m: m.pdop,
        "heading_deg": lambda m: math.degrees(m.course_rad) % 360.0,
    },
    "/biro/elevation": {"altitude_m": lambda m: m.altitude_m, "slope": lambda m: m.slope},
}
# Longest hold per topic, s: a value older than this is missing, not stale data passed as fresh.
MAX_AGE_S: dict[str, float] = {"/biro/motor": 0.5, "/biro/battery": 0.5, "/biro/pressure": 2.0,
                               "/biro/ambient_temperature": 2.0, "/biro/fix": 3.0, "/biro/gnss": 3.0,
                               "/biro/elevation": 2.0}
COLUMN_ORDER = ["t_s", "speed_mps", "battery_voltage_v", "battery_current_a", "soc_pct", "pressure_pa",
                "ambient_temp_c", "lat_deg", "lon_deg", "gnss_alt_m", "pdop", "heading_deg", "accel_pedal",
                "brake_pedal", "altitude_m", "slope"]


BAG_SUFFIXES = (".mcap", ".db3")


def _bag_dir(path: Path) -> Path:
    """The bag directory of a bag path (the directory, or the directory of its .mcap / .db3 file)."""
    where = printable(path, 200)  # the path as given, in every message
    if path.is_file() and path.suffix.lower() in BAG_SUFFIXES:
        if not (path.parent / "metadata.yaml").is_file():
            raise BiroInputError(f"{where}: not a rosbag2 bag (no metadata.yaml beside it)")
        path = path.parent
    if not path.exists():
        raise BiroInputError(f"{where}: no such bag")
    if not (path / "metadata.yaml").is_file():
        inner = sorted(p.parent.name for p in path.glob("*/metadata.yaml")) if path.is_dir() else []
        hint = f"; give one of the bags in it: {', '.join(printable(n, 40) for n in inner[:3])}" if inner else ""
        raise BiroInputError(f"{where}: not a rosbag2 bag (no metadata.yaml){hint}")
    return path


def _claims(path: Path) -> bool:
    """What the bag reader takes on (not whether it is a good bag: `launcher.is_bag` asks that): any
    directory (it says why when it holds no bag), a .mcap or .db3 file."""
    return path.is_dir() or (path.is_file() and path.suffix.lower() in BAG_SUFFIXES)


def read_bag_series(bag: str | Path) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
    """Per topic: {'t': ns array, column: values}; plus facts for the metadata (rental, repair)."""
    bag = _bag_dir(Path(bag))
    if not is_closed(bag):  # cut short (kill -9, power loss): read a repaired copy, say what was lost
        with tempfile.TemporaryDirectory(prefix="biro-bag-") as tmp:
            copy = Path(tmp) / bag.name
            shutil.copytree(bag, copy)
            try:
                repair = repair_bag(copy)
            except Exception as exc:
                raise BiroInputError(f"{printable(bag, 200)}: cut short and cannot be repaired "
                                     f"({type(exc).__name__}: {printable(exc, 160)})") from exc
            if repair is not None and repair.messages == 0:  # torn inside its first chunk: a bag, but empty
                said = printable(str(repair).replace(copy.name, bag.name, 1), 240)
                raise BiroInputError(f"{printable(bag, 200)}: cannot read the bag: cut short before any message "
                                     f"was on disk whole ({said})")
            series, facts = _read_series(copy)
        facts["bag"] = bag
        facts["repair"] = str(repair).replace(copy.name, bag.name, 1) if repair else ""
        return series, facts
    return _read_series(bag)


def _namespace(bag: Path, topics: set[str]) -> str:
    """'' for a bag of an un-namespaced graph; '/car2' when its ride topics are /car2/biro/* (one
    namespace only: a bag holding two graphs' rides is refused, naming them)."""
    if "/biro/motor" in topics or "/biro/battery" in topics:
        return ""
    spaces = sorted({t[: -len(suffix)] for t in topics for suffix in ("/biro/motor", "/biro/battery")
                     if t.endswith(suffix) and len(t) > len(suffix)})
    if len(spaces) > 1:
        raise BiroInputError(f"{printable(bag, 200)}: the bag holds the rides of several namespaces "
                             f"({', '.join(printable(n, 40) for n in spaces)}): export one graph's bag")
    return spaces[0] if spaces else ""


def _read_series(bag: Path) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
    from rosbags.highlevel import AnyReader

    rows: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    rental: list[tuple[int, int, float]] = []
    bad: dict[str, int] = defaultdict(int)
    try:
        with AnyReader([bag], default_typestore=typestore()) as reader:
            ns = _namespace(bag, {c.topic for c in reader.connections})
            conns = [c for c in reader.connections if c.topic.removeprefix(ns) in EXTRACT
                     or c.topic.removeprefix(ns) == "/biro/rental"]
            # (AnyReader reads every connection when given none)
            for conn, t_bag, raw in reader.messages(connections=conns) if conns else ():
                topic = conn.topic.removeprefix(ns)
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception:
                    bad[topic] += 1
                    continue
                t = header_stamp_ns(msg) or t_bag
                if topic == "/biro/rental":
                    rental.append((t, int(msg.rental_id), float(msg.crew_mass_kg)))
                    continue
                r = rows[topic]
                r["t"].append(t)
                for col, fn in EXTRACT[topic].items():
                    try:
                        v = float(fn(msg))
                    except (TypeError, ValueError):
                        v = math.nan
                    r[col].append(v if math.isfinite(v) else math.nan)
    except BiroInputError:
        raise
    except Exception as exc:
        raise BiroInputError(
            f"{printable(bag, 200)}: cannot read the bag, damaged or cut short "
            f"({type(exc).__name__}: {printable(exc, 160)})"
        ) from exc
    series = {}
    for topic, r in rows.items():
        t = np.asarray(r["t"], dtype=np.int64)
        order = np.argsort(t, kind="stable")
        series[topic] = {k: np.asarray(v)[order] for k, v in r.items()}
    return series, {"rental": rental, "undecodable": dict(bad), "bag": bag, "repair": ""}


def bag_to_telemetry(bag: str | Path) -> Telemetry:
    """A project bag as biro_core.telemetry.Telemetry (rows checked like any CSV)."""
    series, facts = read_bag_series(bag)
    base_topic = "/biro/motor" if "/biro/motor" in series else "/biro/battery" if "/biro/battery" in series else None
    missing = [t for t in ("/biro/motor", "/biro/battery") if t not in series]
    if base_topic is None or "/biro/battery" not in series:
        raise BiroInputError(f"{facts['bag']}: no {' or '.join(missing)} messages: cannot export speed and battery")
    t = series[base_topic]["t"]
    cols: dict[str, np.ndarray] = {}
    for topic, extract in EXTRACT.items():
        if topic not in series:
            continue
        s = series[topic]
        age = MAX_AGE_S[topic] * NS_PER_S
        for col in extract:
            cols[col] = s[col].astype(np.float64) if topic == base_topic else hold_last(s["t"], s[col], t, age)
    # Start where speed and battery are both known (the streams start a few ms apart).
    have = ~np.isnan(cols["battery_voltage_v"])
    if "speed_mps" not in cols:
        raise BiroInputError(f"{facts['bag']}: no /biro/motor messages: cannot export speed_mps")
    have &= ~np.isnan(cols["speed_mps"])
    if not have.any():
        raise BiroInputError(f"{facts['bag']}: /biro/motor and /biro/battery never overlap in time")
    first = int(np.argmax(have))
    t = t[first:]
    cols = {k: v[first:] for k, v in cols.items()}
    t0 = int(t[0])
    out = {"t_s": (t - t0) / NS_PER_S}
    for name in COLUMN_ORDER[1:]:
        if name in cols and not np.all(np.isnan(cols[name])):
            out[name] = cols[name]
    meta = {"vehicle": "biro",
            "start_utc": datetime.fromtimestamp(t0 / NS_PER_S, tz=UTC).isoformat(timespec="milliseconds")}
    rental = [r for r in facts["rental"] if r[2] > 0]
    if rental:
        masses = sorted(r[2] for r in rental)
        meta["crew_mass_kg"] = f"{masses[len(masses) // 2]:g}"  # median: robust to one garbled frame
        meta["ride_id"] = str(rental[-1][1])
    else:
        meta["crew_mass_kg"] = "80"
    meta["source_bag"] = Path(facts["bag"]).name
    tel = telemetry_from_columns(out, meta, source=str(facts["bag"]))
    if facts["repair"]:  # every command reading the bag shows it (diagnose prints the issues)
        tel.meta["bag_repair"] = facts["repair"]
        tel.issues.insert(0, RowIssue(0, "(bag)", Path(facts["bag"]).name, facts["repair"]))
    return tel


def export_bag(bag: str | Path, csv: str | Path, rate_hz: float | None = None) -> str:
    """Write `bag` as telemetry CSV v1 to `csv`; return a one-line summary."""
    tel = bag_to_telemetry(bag)
    if rate_hz is not None and len(tel) > 1:
        t = tel.columns["t_s"]
        keep = np.unique(np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, 1.0 / rate_hz)))
        tel = tel.select(keep[keep < len(t)])
    write_telemetry(csv, tel)
    rows_skipped = [i for i in tel.issues if i.column != "(bag)"]
    skipped = f", {len(rows_skipped)} rows reported and skipped" if rows_skipped else ""
    repaired = f"\nbag {tel.meta['bag_repair']}" if tel.meta.get("bag_repair") else ""
    return (f"wrote {csv}: {len(tel)} rows, {tel.duration_s:.1f} s, columns "
            f"{', '.join(tel.columns)}{skipped}{repaired}")


BAG_READER = RideReader(
    "rosbag2 bag", _claims, bag_to_telemetry,
    "rosbag2 bag of the graph (its directory with metadata.yaml, or the .mcap / .db3 in it)",
)
