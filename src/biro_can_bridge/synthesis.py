"""A telemetry ride -> the CAN frames the Biro would send, at the DBC rates (`write_ride_log`).

How the simulator and the tests make candump/ASC/BLF logs that the receiver, the bridge node and
`read_log_telemetry` read back: each message at its DBC cycle time, with a fixed phase inside the
cycle (PHASE_S), its signals interpolated from the ride and packed with the range-checked codec.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Mapping
from pathlib import Path

import can
import numpy as np

from biro_can_bridge.codec import BUS_CHANNEL, MOTOR_CHANNEL, WHEEL_RADIUS_M, Codec
from biro_core.errors import BiroInputError

# Transmission offset of each message inside its cycle, s: an 8-byte frame at 250 kbit/s takes
# about 0.5 ms on the wire, so frames of one cycle follow each other, never share a stamp.
# BMS_PACK opens the 20 ms motor cycle and is the master clock of read_log_telemetry.
PHASE_S: dict[str, float] = {
    "BMS_PACK": 0.0,
    "MOTOR_L": 0.0006,
    "MOTOR_R": 0.0012,
    "PEDALS": 0.0016,
    "RENTAL": 0.0003,
    "GNSS_POS": 0.0008,
    "GNSS_STAT": 0.0014,
    "ENV_BME280": 0.0020,
}
GAP_S = 1.5  # a ride column with no finite sample within this time is "not available" there


def _interp_finite(t: np.ndarray, x: np.ndarray, tq: np.ndarray, gap_s: float = GAP_S) -> np.ndarray:
    """Linear interpolation over the finite samples only; NaN where no finite sample lies
    within gap_s of the query time (the signal is then sent as not available)."""
    ok = np.isfinite(x) & np.isfinite(t)
    if not np.any(ok):
        return np.full(tq.shape, np.nan)
    tf, xf = t[ok], x[ok]
    y = np.interp(tq, tf, xf)
    idx = np.clip(np.searchsorted(tf, tq), 0, tf.size - 1)
    near = np.minimum(np.abs(tf[idx] - tq), np.abs(tf[np.maximum(idx - 1, 0)] - tq))
    y[near > gap_s] = np.nan
    return y


def _ride_array(ride: Mapping[str, np.ndarray], name: str, n: int) -> np.ndarray | None:
    if name not in ride:
        return None
    arr = np.asarray(ride[name], dtype=np.float64).reshape(-1)
    if arr.shape[0] != n:
        raise BiroInputError(f"ride column {name!r} has {arr.shape[0]} values, t_s has {n}")
    return arr


def _meta_float(meta: Mapping[str, str], key: str) -> float:
    try:
        return float(str(meta[key]).strip())
    except (KeyError, ValueError):
        return math.nan


def _start_epoch(meta: Mapping[str, str]) -> float:
    text = str(meta.get("start_utc", "")).strip()
    if not text:
        return 0.0
    try:
        when = _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError as exc:
        raise BiroInputError(f"meta start_utc {text!r} is not ISO 8601") from exc
    if when.tzinfo is None:
        when = when.replace(tzinfo=_dt.UTC)
    return when.timestamp()


def ride_to_messages(
    ride: Mapping[str, np.ndarray], meta: Mapping[str, str] | None = None, codec: Codec | None = None
) -> list[can.Message]:
    """Frames of a ride at the DBC rates, sorted by time (see write_ride_log)."""
    codec = codec or Codec()
    meta = dict(meta or {})
    if "t_s" not in ride:
        raise BiroInputError("ride has no 't_s' column")
    t = np.asarray(ride["t_s"], dtype=np.float64).reshape(-1)
    n = t.shape[0]
    if n == 0 or not np.all(np.isfinite(t)):
        raise BiroInputError("ride 't_s' is empty or not finite")
    if np.any(np.diff(t) < 0):
        raise BiroInputError("ride 't_s' goes backwards")
    for req in ("speed_mps", "battery_voltage_v", "battery_current_a"):
        if req not in ride:
            raise BiroInputError(f"ride has no {req!r} column")
    base = _start_epoch(meta)
    t0, t1 = float(t[0]), float(t[-1])

    def col(name: str, tq: np.ndarray) -> np.ndarray | None:
        arr = _ride_array(ride, name, n)
        return None if arr is None else _interp_finite(t, arr, tq)

    def times(message: str) -> np.ndarray:
        cyc = codec.messages[message].cycle_s
        k = np.arange(int(math.floor((t1 - t0) / cyc + 1e-9)) + 1)
        return t0 + k * cyc + PHASE_S.get(message, 0.0)

    plans: list[tuple[str, np.ndarray, dict[str, np.ndarray]]] = []
    # CAN_Motor
    tm = times("BMS_PACK")
    plans.append(
        (
            "BMS_PACK",
            tm,
            {
                "PackVoltage": col("battery_voltage_v", tm),
                "PackCurrent": col("battery_current_a", tm),
                "PackSoc": col("soc_pct", tm),
            },
        )
    )
    for side in ("L", "R"):
        ts = times(f"MOTOR_{side}")
        speed = col("speed_mps", ts)
        torque = col("wheel_torque_nm", ts)
        current = col("motor_current_a", ts)
        plans.append(
            (
                f"MOTOR_{side}",
                ts,
                {
                    f"MotorSpeed{side}": speed / WHEEL_RADIUS_M,
                    f"MotorTorque{side}": None if torque is None else 0.5 * torque,
                    f"MotorCurrent{side}": None if current is None else 0.5 * current,
                },
            )
        )
    tp = times("PEDALS")
    plans.append(("PEDALS", tp, {"AccelPedal": col("accel_pedal", tp), "BrakePedal": col("brake_pedal", tp)}))
    # CAN_Comfort
    te = times("ENV_BME280")
    plans.append(
        ("ENV_BME280", te, {"AmbientPressure": col("pressure_pa", te), "AmbientTemp": col("ambient_temp_c", te)})
    )
    tg = times("GNSS_POS")
    plans.append(("GNSS_POS", tg, {"GnssLatitude": col("lat_deg", tg), "GnssLongitude": col("lon_deg", tg)}))
    ts_ = times("GNSS_STAT")
    heading = _ride_array(ride, "heading_deg", n)
    course = None
    if heading is not None:
        # interpolate the unwrapped angle so 359 deg -> 1 deg does not pass through 180 deg
        h = heading.copy()
        fin = np.isfinite(h)
        h[fin] = np.degrees(np.unwrap(np.radians(h[fin])))
        course = np.mod(_interp_finite(t, h, ts_), 360.0)
        course = np.where(course >= 359.995, 0.0, course)
    gnss_speed = col("speed_mps", ts_)
    if col("lat_deg", ts_) is None:
        gnss_speed = None  # no GNSS in this ride at all
    plans.append(
        (
            "GNSS_STAT",
            ts_,
            {
                "GnssAltitude": col("gnss_alt_m", ts_),
                "GnssPdop": col("pdop", ts_),
                "GnssCourse": course,
                "GnssGroundSpeed": gnss_speed,
            },
        )
    )
    crew = _meta_float(meta, "crew_mass_kg")
    rental_id = _meta_float(meta, "ride_id")
    occupants = _meta_float(meta, "occupants")
    if math.isfinite(crew) or math.isfinite(rental_id) or math.isfinite(occupants):
        tr = times("RENTAL")
        k = tr.shape[0]
        if math.isfinite(rental_id) and not (0 <= rental_id <= 16777214 and rental_id.is_integer()):
            rental_id = math.nan  # a non-numeric ride id cannot travel in 24 bits
        plans.append(
            (
                "RENTAL",
                tr,
                {
                    "RentalId": np.full(k, rental_id),
                    "Occupants": np.full(k, occupants),
                    "CrewMass": np.full(k, crew),
                },
            )
        )

    frames: list[tuple[float, int, can.Message]] = []
    for order, (name, tq, cols) in enumerate(plans):
        present = {k: v for k, v in cols.items() if v is not None}
        if not present or not any(np.any(np.isfinite(v)) for v in present.values()):
            continue  # nothing this ride can say in that message: do not send it
        info = codec.messages[name]
        channel = BUS_CHANNEL.get(info.bus, MOTOR_CHANNEL)
        for ti, data in zip(tq, codec.pack(name, present, tq.shape[0]), strict=True):
            msg = can.Message(
                timestamp=base + float(ti),
                arbitration_id=info.frame_id,
                is_extended_id=False,
                dlc=info.dlc,
                data=data,
                channel=channel,
            )
            frames.append((float(ti), order, msg))
    frames.sort(key=lambda f: (f[0], f[1]))
    return [f[2] for f in frames]


def write_ride_log(path: str | Path, ride: Mapping[str, np.ndarray], meta: Mapping[str, str]) -> int:
    """Write a ride as a CAN log at the DBC rates; returns the frame count.

    `ride` holds telemetry columns (contract §1: t_s, speed_mps, battery_voltage_v,
    battery_current_a [positive discharging], soc_pct, pressure_pa, ambient_temp_c, lat_deg,
    lon_deg, gnss_alt_m, pdop, heading_deg, accel_pedal, brake_pedal) and optionally
    wheel_torque_nm (total at the wheels) and motor_current_a (total DC into both inverters);
    they are interpolated to each frame time. Wheel speed = speed_mps / WHEEL_RADIUS_M (the biro
    profile's), and torque and current are split equally left/right. A signal the ride lacks is sent as its
    not-available value; a message with no signal at all is not sent. `meta` gives
    crew_mass_kg, ride_id (integer) and occupants for RENTAL (0x44), and start_utc for the
    absolute timestamps (else they start at the ride's t_s). The format follows the suffix:
    .log (candump -L), .asc, .blf (python-can writers).
    """
    path = Path(path)
    msgs = ride_to_messages(ride, meta)
    suffix = path.suffix.lower()
    if suffix not in (".log", ".asc", ".blf"):
        raise BiroInputError(f"{path}: unsupported CAN log suffix {suffix!r} (use .log, .asc or .blf)")
    try:
        writer = can.Logger(str(path))
    except OSError as exc:
        raise BiroInputError(f"{path}: cannot write ({exc.strerror or exc})") from exc
    try:
        for msg in msgs:
            writer.on_message_received(msg)
    finally:
        writer.stop()
    return len(msgs)

