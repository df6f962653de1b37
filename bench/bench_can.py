"""CAN benchmark: decode throughput and receiver CPU at the Biro's message rates.

    .venv/bin/python bench/bench_can.py [--live-seconds 5]

Each line prints a figure, its reference and the ratio. The reference for throughput is the
Biro's real frame rate from the DBC (4 x 50 Hz on CAN_Motor + 10 Hz BME280 + 3 x 1 Hz on
CAN_Comfort = 213 frames/s); for CPU it is one core (100 %). Short on purpose (shared machine).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from biro_can_bridge.codec import Codec
from biro_can_bridge.receiver import LogSource, Receiver
from biro_can_bridge.synthesis import ride_to_messages, write_ride_log
from biro_can_bridge.telemetry import read_log_telemetry


def synthetic_ride(duration_s: float) -> dict[str, np.ndarray]:
    t = np.arange(0.0, duration_s + 1e-9, 0.1)
    return {
        "t_s": t, "speed_mps": 6 + 4 * np.sin(t / 5), "battery_voltage_v": 48 - 0.001 * t,
        "battery_current_a": 30 * np.sin(t / 3), "soc_pct": 80 - 0.001 * t, "pressure_pa": 98600 + 0 * t,
        "ambient_temp_c": 5 + 0 * t, "lat_deg": 49.83 + 1e-6 * t, "lon_deg": 18.13 + 1e-6 * t,
        "gnss_alt_m": 278 + 0 * t, "pdop": 1.9 + 0 * t, "heading_deg": np.mod(3 * t, 360),
        "accel_pedal": 0.5 + 0 * t, "brake_pedal": 0 * t, "wheel_torque_nm": 100 * np.sin(t),
        "motor_current_a": 30 * np.sin(t / 3),
    }


def line(what: str, figure: float, unit: str, reference: float, ref_text: str) -> None:
    ratio = figure / reference
    print(f"{what:<44} {figure:>12.4g} {unit:<10} reference {reference:>8.4g} ({ref_text})  ratio {ratio:>9.3g}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--live-seconds", type=float, default=5.0, help="real-time replay length for the CPU figure")
    args = ap.parse_args(argv)
    codec = Codec()
    biro_rate = sum(1.0 / m.cycle_s for m in codec.messages.values() if m.cycle_s > 0)
    msgs = ride_to_messages(synthetic_ride(60.0), {"crew_mass_kg": "80"}, codec)
    n = len(msgs)

    t0 = time.perf_counter()
    for m in msgs:
        codec.decode_message(m)
    dt = time.perf_counter() - t0
    line("codec.decode (DBC + range check)", n / dt, "frames/s", biro_rate, "Biro frames/s")

    rx = Receiver(codec)
    t0 = time.perf_counter()
    for m in msgs:
        rx.feed(m)
    dt = time.perf_counter() - t0
    line("Receiver.feed (+ stamping, counters)", n / dt, "frames/s", biro_rate, "Biro frames/s")

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ride.log"
        t0 = time.perf_counter()
        write_ride_log(path, synthetic_ride(60.0), {"crew_mass_kg": "80"})
        dt = time.perf_counter() - t0
        line("write_ride_log (.log, 60 s ride)", n / dt, "frames/s", biro_rate, "Biro frames/s")
        t0 = time.perf_counter()
        read_log_telemetry(path)
        dt = time.perf_counter() - t0
        line("read_log_telemetry (.log -> Telemetry)", n / dt, "frames/s", biro_rate, "Biro frames/s")

        # CPU of the receiver at the Biro's real rates: replay in real time, poll every 10 ms
        live = Path(tmp) / "live.log"
        write_ride_log(live, synthetic_ride(args.live_seconds), {"crew_mass_kg": "80"})
        rx = Receiver(codec, LogSource(live, rate=1.0))
        c0, w0 = time.process_time(), time.perf_counter()
        frames = 0
        while not rx.finished:
            frames += len(rx.poll(max_frames=2000, timeout=0.0))
            rx.check_timeouts()
            time.sleep(0.01)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        line(f"receiver CPU, real-time replay {args.live_seconds:g} s", 100.0 * cpu / wall, "% of core",
             100.0, "one core")
        line("  frames/s received in that replay", frames / wall, "frames/s", biro_rate, "Biro frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
