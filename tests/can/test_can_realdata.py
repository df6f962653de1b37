"""A real trip through the codec: Renault Twizy (an L7e quadricycle like the Biro), Rabat 2021.

Real speed, SoC, GNSS position and altitude and temperature (1 Hz, NaiT Malek et al., CC BY 4.0)
written as Biro CAN frames and read back must come out within the DBC quantization.
The dataset has no battery voltage or current: those required columns are filled with constants
and not checked.
"""

from __future__ import annotations

import csv
import datetime as dt
import gzip
import os
from pathlib import Path

import numpy as np
import pytest

from biro_can_bridge.codec import Codec
from biro_can_bridge.logs import LogFrames
from biro_can_bridge.synthesis import write_ride_log
from biro_can_bridge.telemetry import read_log_telemetry


def real_data_dir() -> Path | None:
    """$BIRO_REAL_DATA, else ../shared/data beside the project root (as tests/conftest.py)."""
    env = os.environ.get("BIRO_REAL_DATA")
    if env and Path(env).is_dir():
        return Path(env)
    p = Path(__file__).resolve().parents[2].parent / "shared" / "data"
    return p if p.is_dir() else None

pytestmark = pytest.mark.realdata
TRIP = "renault_twizy/T3_05_25_2021_1.csv.gz"
SECONDS = 300  # the first five minutes keep the test short


def _twizy_ride() -> dict[str, np.ndarray]:
    base = real_data_dir()
    if base is None or not (base / TRIP).exists():
        pytest.skip(f"real data {TRIP} not found: set BIRO_REAL_DATA (or provide ../shared/data)")
    with gzip.open(base / TRIP, "rt", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))[: SECONDS + 1]
    t0 = dt.datetime.strptime(rows[0]["Time"], "%H:%M:%S")
    t = np.array([(dt.datetime.strptime(r["Time"], "%H:%M:%S") - t0).total_seconds() for r in rows])

    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) for r in rows])

    return {
        "t_s": t,
        "speed_mps": col("Speed") / 3.6,
        "soc_pct": col("Soc"),
        "lat_deg": col("LAT"),
        "lon_deg": col("LON"),
        "gnss_alt_m": col("ALT"),
        "ambient_temp_c": col("Temperature"),
        "battery_voltage_v": np.full(t.shape, 48.0),  # not in the dataset
        "battery_current_a": np.full(t.shape, 0.0),  # not in the dataset
    }


def test_real_twizy_trip_survives_the_can_round_trip(tmp_path: Path) -> None:
    ride = _twizy_ride()
    path = tmp_path / "twizy.log"
    write_ride_log(path, ride, {"crew_mass_kg": "75"})
    tel = read_log_telemetry(path)
    assert not tel.issues
    t = tel.columns["t_s"]
    assert t[-1] == pytest.approx(ride["t_s"][-1], abs=0.02)
    # 20 ms signals: quantization plus at most 3 ms of in-cycle offset at the real slope
    for name, step in (("speed_mps", 0.01 * 0.2526), ("soc_pct", 0.01)):
        truth = np.interp(t, ride["t_s"], ride[name])
        slope = np.max(np.abs(np.diff(ride[name])))  # per second (1 Hz data)
        assert np.max(np.abs(tel.columns[name] - truth)) <= step / 2 + slope * 0.003 + 1e-9, name
    assert np.max(tel.columns["speed_mps"]) == pytest.approx(np.max(ride["speed_mps"]), abs=0.01)
    # GNSS frames (1 s) carry the real track within 1e-7 deg / 0.1 m of its value at the frame time
    codec = Codec()
    start = None
    checked = 0
    for _, msg in LogFrames(path):
        start = msg.timestamp if start is None else start
        dec = codec.decode_message(msg)
        if dec.message == "GNSS_POS":
            tf = msg.timestamp - start
            assert dec.signals["GnssLatitude"] == pytest.approx(
                np.interp(tf, ride["t_s"], ride["lat_deg"]), abs=0.5e-7 + 1e-9)
            assert dec.signals["GnssLongitude"] == pytest.approx(
                np.interp(tf, ride["t_s"], ride["lon_deg"]), abs=0.5e-7 + 1e-9)
            checked += 1
        elif dec.message == "GNSS_STAT":
            tf = msg.timestamp - start
            assert dec.signals["GnssAltitude"] == pytest.approx(
                np.interp(tf, ride["t_s"], ride["gnss_alt_m"]), abs=0.05 + 1e-6)
    assert checked == SECONDS + 1
    assert tel.meta["crew_mass_kg"] == "75"
