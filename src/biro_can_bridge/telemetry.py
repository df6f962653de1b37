"""Decoded frames -> contract telemetry (`read_log_telemetry`), and the CAN log as a RIDE reader.

The 20 ms BMS_PACK frames are the rows; slower signals are held until their message times out. The
per-frame decoding is the receiver's, the same as live. `LOG_READER` is what `biro_core.load_ride`
uses for `.log` / `.asc` / `.blf` files (entry point `biro.ride_readers`, pyproject.toml).
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Iterable, Mapping
from pathlib import Path

import can
import numpy as np

from biro_can_bridge.codec import WHEEL_RADIUS_M, Codec
from biro_can_bridge.logs import LOG_SUFFIXES, LogFrames, LogIssue, log_kind
from biro_can_bridge.receiver import Receiver
from biro_can_bridge.timeouts import default_timeouts
from biro_core.errors import BiroInputError
from biro_core.numerics import hold_last
from biro_core.readers import RideReader
from biro_core.telemetry import RowIssue, Telemetry, telemetry_from_columns

MASTER_MESSAGE = "BMS_PACK"  # opens the 20 ms motor cycle: the rows of the telemetry


# telemetry column <- (signal names, combination)
_COLUMNS: dict[str, tuple[tuple[str, ...], str]] = {
    "speed_mps": (("MotorSpeedL", "MotorSpeedR"), "speed"),
    "battery_voltage_v": (("PackVoltage",), "one"),
    "battery_current_a": (("PackCurrent",), "one"),
    "soc_pct": (("PackSoc",), "one"),
    "pressure_pa": (("AmbientPressure",), "one"),
    "ambient_temp_c": (("AmbientTemp",), "one"),
    "lat_deg": (("GnssLatitude",), "one"),
    "lon_deg": (("GnssLongitude",), "one"),
    "gnss_alt_m": (("GnssAltitude",), "one"),
    "pdop": (("GnssPdop",), "one"),
    "heading_deg": (("GnssCourse",), "one"),
    "accel_pedal": (("AccelPedal",), "one"),
    "brake_pedal": (("BrakePedal",), "one"),
    "wheel_torque_nm": (("MotorTorqueL", "MotorTorqueR"), "sum"),
    "motor_current_a": (("MotorCurrentL", "MotorCurrentR"), "sum"),
    "humidity_pct": (("AmbientHumidity",), "one"),
    "battery_temp_max_c": (("BatteryTempMax",), "one"),
    "battery_temp_min_c": (("BatteryTempMin",), "one"),
    "inverter_temp_left_c": (("InverterTempL",), "one"),
    "inverter_temp_right_c": (("InverterTempR",), "one"),
}
_REQUIRED = ("t_s", "speed_mps", "battery_voltage_v", "battery_current_a")


def telemetry_from_frames(
    frames: Iterable[tuple[int, can.Message]],
    source: str = "<frames>",
    codec: Codec | None = None,
    earlier_issues: list[LogIssue] | None = None,
) -> Telemetry:
    """Decode frames into a biro_core.telemetry.Telemetry on the BMS_PACK (20 ms) grid.

    Slower signals are held until their message times out (then NaN). Every bad frame,
    out-of-range value and clock jump is an issue (line, column, value, reason); good frames
    around them are kept.
    """
    codec = codec or Codec()
    rx = Receiver(codec)  # the same per-frame logic as live decoding
    per_msg: dict[str, tuple[list[float], list[tuple[float, ...]]]] = {m: ([], []) for m in codec.messages}
    master_t: list[float] = []
    master_line: list[int] = []
    first_raw: float | None = None
    issues: list[RowIssue] = []
    unknown: dict[int, list[int]] = {}
    for line, msg in frames:
        sample = rx.feed(msg)
        for ev in rx.take_events() if rx.events else ():
            if ev.kind == "unknown_id":
                rec = unknown.setdefault(ev.frame_id or 0, [line, 0])
                rec[1] += 1
            else:
                issues.append(RowIssue(line, ev.what, ev.value, ev.reason))
        if sample is None:
            continue
        if first_raw is None:
            first_raw = sample.raw_time
        rec = per_msg[sample.message]
        rec[0].append(sample.bus_time)
        rec[1].append(tuple(sample.signals.values()))  # in the DBC's signal order
        if sample.message == MASTER_MESSAGE:
            master_t.append(sample.bus_time)
            master_line.append(line)
    for fid, (line, count) in sorted(unknown.items()):
        issues.append(RowIssue(line, "frame", f"0x{fid:X}", f"unknown id, {count} frame(s), ignored"))
    for li in earlier_issues or []:
        issues.append(RowIssue(li.line, li.what, li.value, li.reason))
    if not master_t:
        detail = f"; first problem: {issues[0]}" if issues else ""
        raise BiroInputError(f"{source}: no decodable {MASTER_MESSAGE} (0x130) frames, not a Biro ride{detail}")
    grid = np.asarray(master_t)
    timeouts = default_timeouts(codec)
    window = 0.5 * codec.messages[MASTER_MESSAGE].cycle_s
    held: dict[str, np.ndarray] = {}
    series: dict[str, np.ndarray] = {}
    for msg_name, (ts, rows) in per_msg.items():
        sigs = codec.messages[msg_name].signals
        ts_arr = np.asarray(ts, dtype=np.float64)
        vals = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(sigs))
        for j, sig in enumerate(sigs):
            series[sig.name] = vals[:, j]
            held[sig.name] = hold_last(ts_arr, vals[:, j], grid, timeouts.get(msg_name, math.inf), lookahead=window)
    cols: dict[str, np.ndarray] = {"t_s": grid - grid[0]}
    for col, (sigs, how) in _COLUMNS.items():
        arrs = [held[s] for s in sigs]
        if how == "one":
            val = arrs[0]
        elif how == "sum":
            val = arrs[0] + arrs[1]
        else:  # speed: mean wheel speed x radius, the magnitude along the direction of travel
            with np.errstate(invalid="ignore"):
                both = np.vstack(arrs)
                cnt = np.sum(np.isfinite(both), axis=0)
                mean = np.where(cnt > 0, np.nansum(both, axis=0) / np.maximum(cnt, 1), np.nan)
            val = np.abs(mean) * WHEEL_RADIUS_M
        if col in _REQUIRED or np.any(np.isfinite(val)):
            cols[col] = val
    meta: dict[str, str] = {"biro-telemetry": "1", "vehicle": "biro", "source_log": source}
    for key, sig, fmt in (("crew_mass_kg", "CrewMass", "{:g}"), ("ride_id", "RentalId", "{:d}"),
                          ("occupants", "Occupants", "{:d}")):
        vs = series[sig]
        vs = vs[np.isfinite(vs)]
        if vs.size:
            meta[key] = fmt.format(int(vs[0]) if fmt == "{:d}" else float(vs[0]))
    if first_raw is not None and first_raw > 1e9:
        first_master_raw = first_raw + (grid[0] - rx.first_bus_time)
        meta["start_utc"] = _dt.datetime.fromtimestamp(first_master_raw, _dt.UTC).isoformat(
            timespec="milliseconds").replace("+00:00", "Z")
    tel = telemetry_from_columns(cols, meta, source=source, line_numbers=master_line, issues=issues)
    if len(tel) == 0:
        raise BiroInputError(f"{source}: no usable rows ({len(tel.issues)} problem(s) reported); "
                             f"first: {tel.issues[0] if tel.issues else 'none'}")
    return tel


def read_log_telemetry(path: str | Path) -> Telemetry:
    """Decode a candump .log / .asc / .blf Biro log into a biro_core.telemetry.Telemetry:
    contract columns on the 20 ms BMS_PACK frames, slower signals held; `issues` lists each
    bad line or frame, range error and clock jump (line, column, value, reason)."""
    frames = LogFrames(path)
    collected = list(frames)  # read to the end first, so the reader's own issues are known
    return telemetry_from_frames(collected, source=str(frames.path), earlier_issues=frames.issues)


def _is_can_log(path: Path) -> bool:
    return path.is_file() and log_kind(path) in LOG_SUFFIXES


LOG_READER = RideReader(
    "CAN log", _is_can_log, read_log_telemetry, "CAN log of the Biro buses (candump .log, .log.gz, .asc, .blf)"
)


def quantize_columns(columns: Mapping[str, np.ndarray], codec: Codec | None = None) -> dict[str, np.ndarray]:
    """The ride's columns as they would read back from the bus (DBC scales, clipping; NaN kept),
    without the resampling: how the simulator gives its telemetry CAN-realistic quantization."""
    codec = codec or Codec()
    out = {k: np.asarray(v, dtype=np.float64).copy() for k, v in columns.items()}
    single = {c: sigs[0] for c, (sigs, how) in _COLUMNS.items() if how == "one"}
    for col, arr in out.items():
        if col in single:
            out[col] = codec.quantize(single[col], arr)
    if "speed_mps" in out:
        out["speed_mps"] = np.abs(codec.quantize("MotorSpeedL", out["speed_mps"] / WHEEL_RADIUS_M)) * WHEEL_RADIUS_M
    for col, sig in (("wheel_torque_nm", "MotorTorqueL"), ("motor_current_a", "MotorCurrentL")):
        if col in out:
            out[col] = 2.0 * codec.quantize(sig, 0.5 * out[col])
    if "heading_deg" in out:
        h = np.mod(out["heading_deg"], 360.0)
        out["heading_deg"] = np.mod(codec.quantize("GnssCourse", np.where(h >= 359.995, 0.0, h)), 360.0)
    return out
