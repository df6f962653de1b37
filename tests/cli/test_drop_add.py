"""Contract §3: the model is the profile's default, less --drop, plus --add — so `--drop X --add X` re-fits X.

Truth: the ride is simulated with motor_losses at known, non-default values (c1 = 25 W·s/rad, c2 = 0.08
W/(N·m)², the profile's are 10 and 0.0311) and no sensor noise, so a correct re-fit recovers them.
"""

from __future__ import annotations

import json

import pytest

from biro_core.cli import main

C1, C2 = 25.0, 0.08


@pytest.fixture(scope="module")
def ride(tmp_path_factory):
    out = tmp_path_factory.mktemp("dropadd") / "ml.csv"
    rc = main(["simulate", "--cycle", "paper-route", "--noise", "none", "--csv", str(out),
               "--effect", f"motor_losses:c1_w_s_per_rad={C1},c2_w_per_nm2={C2}"])
    assert rc == 0
    return out


def _diagnose(ride, tmp_path, *extra) -> dict:
    out = tmp_path / "d.json"
    assert main(["diagnose", str(ride), "--json", str(out), *extra]) == 0
    return json.loads(out.read_text())


def test_drop_add_refits_the_effect_on_the_ride(ride, tmp_path):
    default = _diagnose(ride, tmp_path)
    refit = _diagnose(ride, tmp_path, "--drop", "motor_losses", "--add", "motor_losses")
    assert "motor_losses" in refit["model"]["effects"]
    (added,) = refit["added"]
    assert added["effect"] == "motor_losses" and added["fitted"]
    assert added["params"]["c1_w_s_per_rad"] == pytest.approx(C1, rel=0.03)
    assert added["params"]["c2_w_per_nm2"] == pytest.approx(C2, rel=0.03)
    # the profile's values (10, 0.0311) leave a large error that the re-fit removes
    assert default["fit"]["rmse_power_w"] > 5 * refit["fit"]["rmse_power_w"]
    assert abs(default["fit"]["energy_error_pct"]) > 10 > 20 * abs(refit["fit"]["energy_error_pct"])


def test_drop_add_with_values_uses_them_as_given(ride, tmp_path):
    spec = "motor_losses:c1_w_s_per_rad=12,c2_w_per_nm2=0.05"
    given = _diagnose(ride, tmp_path, "--drop", "motor_losses", "--add", spec)
    (added,) = given["added"]
    assert not added["fitted"]
    assert added["params"] == {"c1_w_s_per_rad": 12.0, "c2_w_per_nm2": 0.05}


def test_drop_add_with_some_values_fits_the_rest(ride, tmp_path):
    part = _diagnose(ride, tmp_path, "--drop", "motor_losses", "--add", f"motor_losses:c1_w_s_per_rad={C1}")
    (added,) = part["added"]
    assert added["fitted"]
    assert added["params"]["c1_w_s_per_rad"] == C1
    assert added["params"]["c2_w_per_nm2"] == pytest.approx(C2, rel=0.03)


def test_add_of_an_effect_already_in_the_model_without_values_is_refused(ride, capsys):
    assert main(["diagnose", str(ride), "--add", "motor_losses"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already in the model" in err[0]
