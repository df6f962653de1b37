"""Read/write speed of the telemetry CSV: a 1 h ride at 10 Hz (36,000 rows, 11 columns).

Reference: the brief asks for "well under a second" to read; printed as a ratio to 1 s.
Run: .venv/bin/python bench/bench_telemetry_io.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from biro_core.telemetry import read_telemetry, telemetry_from_columns, write_telemetry


def main() -> None:
    n = 36_000
    t = np.arange(n) * 0.1
    cols = {
        "t_s": t,
        "speed_mps": 8.0 * np.abs(np.sin(t / 60.0)),
        "battery_voltage_v": 48.0 + np.sin(t),
        "battery_current_a": 20.0 * np.sin(t / 7.0),
        "soc_pct": 80.0 - t / 120.0,
        "pressure_pa": 98_000.0 + 50.0 * np.sin(t / 100.0),
        "ambient_temp_c": np.full(n, 5.1),
        "lat_deg": np.where(np.arange(n) % 10 == 0, 49.83 + t * 1e-6, np.nan),
        "lon_deg": np.where(np.arange(n) % 10 == 0, 18.13 + t * 1e-6, np.nan),
        "gnss_alt_m": np.where(np.arange(n) % 10 == 0, 278.0, np.nan),
        "pdop": np.where(np.arange(n) % 10 == 0, 1.9, np.nan),
    }
    tel = telemetry_from_columns(cols, {"vehicle": "biro"})
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "hour.csv"
        best_w = best_r = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            write_telemetry(p, tel)
            t1 = time.perf_counter()
            back = read_telemetry(p)
            t2 = time.perf_counter()
            best_w, best_r = min(best_w, t1 - t0), min(best_r, t2 - t1)
        # the slow path: one garbled row forces per-cell parsing
        text = p.read_text().splitlines()
        text[500] = text[500].replace(",", ",x", 1)
        p.write_text("\n".join(text) + "\n")
        t0 = time.perf_counter()
        slow = read_telemetry(p)
        t_slow = time.perf_counter() - t0
    assert len(back) == n and len(slow) == n - 1
    print(f"read 36,000 rows:  {best_r:.3f} s   reference 1.0 s   ratio {best_r / 1.0:.3f}")
    print(f"read, 1 bad row:   {t_slow:.3f} s   reference 1.0 s   ratio {t_slow / 1.0:.3f}")
    print(f"write 36,000 rows: {best_w:.3f} s   reference 1.0 s   ratio {best_w / 1.0:.3f}")


if __name__ == "__main__":
    main()
