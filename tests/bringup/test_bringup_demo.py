"""The demo summary: figures read back from a bag of known signals (analytic integrals)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from test_bringup_export import T0, make_bag

from biro_bringup.bagio import RecorderConfig, RideRecorder, typestore
from biro_bringup.demo import summarize


def test_summary_of_motor_and_battery(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "rides", seconds=20.0)
    text = "\n".join(summarize(bag))
    # distance = integral of 5 + 4 sin(t/3) over the 19.98 s of motor samples
    t_end = 999 * 0.02
    dist = 5 * t_end + 12 * (1 - math.cos(t_end / 3))
    assert f"distance {dist / 1000:.3f} km" in text
    # energy = sum of V*I over the battery samples (V = 48 - 0.01 i, I = 10 + 0.1 i, 50 Hz)
    i = np.arange(1000)
    e = np.trapezoid((48.0 - 0.01 * i) * (10.0 + 0.1 * i), i * 0.02) / 3600
    assert f"battery energy measured {e:.1f} Wh" in text
    assert "SOC 80.0 -> 70.0 %" in text
    assert "no /biro/energy messages" in text


def test_summary_uses_energy_messages(tmp_path: Path) -> None:
    ts = typestore()
    E = ts.types["biro_interfaces/msg/EnergyEstimate"]
    FX = ts.types["biro_interfaces/msg/EffectEnergy"]
    H, T = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    rec = RideRecorder(RecorderConfig(tmp_path), log=lambda t: None)
    for k in range(11):
        t = T0 + k * 0.1
        m = E(header=H(stamp=T(sec=int(t), nanosec=round((t % 1) * 1e9)), frame_id=""), speed_mps=5.0,
              distance_m=0.5 * k, measured_power_w=3600.0, modeled_power_w=3240.0, residual_power_w=360.0,
              measured_energy_j=360.0 * k, modeled_energy_j=324.0 * k, measured_soc=0.8 - 0.001 * k,
              modeled_soc=0.8 - 0.0011 * k, over_demand=k == 3,
              effects=[FX(name="rolling", power_w=1.0, energy_j=180.0 * k), FX(name="aero", power_w=2.0,
                                                                             energy_j=36.0 * k)],
              effect_names=["rolling", "aero"],
              effect_power_w=np.array([1.0, 2.0]), effect_energy_j=np.array([180.0 * k, 36.0 * k]))
        rec.on_message("/biro/energy", "biro_interfaces/msg/EnergyEstimate",
                       ts.serialize_cdr(m, "biro_interfaces/msg/EnergyEstimate"), int(t * 1e9), header_ns=int(t * 1e9))
    rec.close()
    text = "\n".join(summarize(rec.bags[0]))
    assert "/biro/energy (11 messages): distance 0.005 km, measured 1.0 Wh, modeled 0.9 Wh (-10.0 %)" in text
    assert "SOC measured 80.0 -> 79.0 %, modeled 80.0 -> 78.9 %" in text
    assert "over demand (pack cannot deliver the modeled power) in 1 of 11 updates" in text
    assert "energy by effect: rolling +0.5 Wh, aero +0.1 Wh" in text
    assert "no /biro/energy" not in text
