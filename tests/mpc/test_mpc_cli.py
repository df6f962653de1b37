"""`biro mpc` per contract §7: every JSON field, the CSV with the reference and the advice, a plot, and
bad input refused in one line with exit status 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from biro_core.cli import main
from biro_core.telemetry import read_telemetry

CONTRACT_FIELDS = {"mode", "horizon_s", "dt_s", "steps", "failed_steps", "step_ms", "speed_rmse_kmh",
                   "band_violation_s", "max_stop_error_m", "distance_m", "reference_distance_m",
                   "battery_energy_wh", "traction_energy_wh", "pid"}


@pytest.fixture(scope="module")
def cycle_csv(tmp_path_factory, cycle):
    path = tmp_path_factory.mktemp("mpc") / "cycle.csv"
    rows = "\n".join(f"{t:g},{v:.6f}" for t, v in zip(cycle.t_s, cycle.speed_mps))
    path.write_text("t_s,speed_mps\n" + rows + "\n", encoding="utf-8")
    return path


def test_json_csv_and_plot_of_a_tracking_run(tmp_path, cycle_csv, capsys):
    out_json, out_csv, out_png = tmp_path / "m.json", tmp_path / "m.csv", tmp_path / "m.png"
    code = main(["mpc", "--cycle", str(cycle_csv), "--horizon", "5", "--plant-effect", "rolling:c_r=0.035",
                 "--plant-crew-mass", "100", "--json", str(out_json), "--csv", str(out_csv), "--plot", str(out_png)])
    assert code == 0
    result = json.loads(out_json.read_text())
    assert CONTRACT_FIELDS <= set(result)
    assert set(result["step_ms"]) == {"median", "p95", "max"}
    assert {"speed_rmse_kmh", "battery_energy_wh", "distance_m"} <= set(result["pid"])
    assert result["mode"] == "track" and result["horizon_s"] == 5.0 and result["dt_s"] == 0.2
    assert result["steps"] == 281 and result["failed_steps"] == 0
    assert abs(result["distance_m"] - result["reference_distance_m"]) < 2.0
    tel = read_telemetry(out_csv)
    assert not tel.issues
    for name in ("reference_speed_mps", "advised_speed_mps", "speed_mps", "battery_current_a"):
        assert name in tel.columns
    # the advice leads the car: one control step ahead it is nearer the car's next speed than the car now
    v, adv = tel.columns["speed_mps"], tel.columns["advised_speed_mps"]
    assert np.sqrt(np.mean((adv[:-2] - v[2:]) ** 2)) < np.sqrt(np.mean((v[:-2] - v[2:]) ** 2))
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "PID" in capsys.readouterr().out


def test_eco_on_a_recorded_ride_uses_its_own_speed(tmp_path, cycle_csv):
    """A telemetry CSV (what `biro simulate` writes) is a cycle: `--mode eco` answers what its driver
    could have saved."""
    ride = tmp_path / "ride.csv"
    assert main(["simulate", "--cycle", str(cycle_csv), "--noise", "none", "--csv", str(ride)]) == 0
    out_json = tmp_path / "eco.json"
    assert main(["mpc", "--cycle", str(ride), "--mode", "eco", "--horizon", "6", "--json", str(out_json)]) == 0
    result = json.loads(out_json.read_text())
    assert result["mode"] == "eco" and result["band_kmh"] == 3.0
    assert result["battery_energy_wh"] < result["pid"]["battery_energy_wh"]


@pytest.mark.parametrize("argv, words", [
    (["--mode", "eco", "--band", "0"], "--band"),
    (["--horizon", "0.1"], "--horizon"),
    (["--mode", "eco", "--horizon", "0.4"], "too short for --mode eco"),  # it would miss stops (eco.MIN_HORIZON_S)
    (["--dt", "5"], "--dt"),
    (["--plant-effect", "nonsense"], "unknown effect"),
    (["--plant-crew-mass", "-5"], "--plant-crew-mass"),
])
def test_bad_input_is_one_line_and_exit_2(cycle_csv, capsys, argv, words):
    assert main(["mpc", "--cycle", str(cycle_csv), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and words in err


def test_a_missing_cycle_is_refused(capsys):
    assert main(["mpc", "--cycle", "/nonexistent/ride.csv"]) == 2
    assert "ride.csv" in capsys.readouterr().err
