"""The hybrid predictor on virtual rides whose energies are known exactly (tests/predict/virtual.py).

The virtual driver is a different driver from the predictor's planned drive (trapezoids between stop
lines with waits, random leg speeds), so the predictor has to learn its pace and loads from the history.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from virtual import measured_energy_j, model, route_of, virtual_ride

from biro_core.cli import main
from biro_core.predict import Predictor, checkpoints, history_ride, refine
from biro_core.predict.hybrid import Z90
from biro_core.ride import prepare_ride
from biro_core.routefile import write_route
from biro_core.telemetry import write_telemetry

LENGTHS = [4500.0, 5000.0, 5500.0, 6000.0, 6500.0, 7000.0, 7500.0, 5200.0, 6800.0, 5800.0]
# each past ride has its own pace (the driver, the traffic) and temperature (the cabin heating): what the
# route cannot tell, so the before-ride interval is wide and the ride itself narrows it
CRUISE = [10.5, 13.5, 12.0, 11.0, 14.0, 12.5, 10.0, 13.0, 11.5, 12.0]
TEMPS = [-5.0, 0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 2.0, 8.0, 12.0]


def cabin_w(temp_c: float) -> float:
    """The virtual car's auxiliaries: 300 W plus heating below 16 °C (known to no model, learned as a load)."""
    return 300.0 + 150.0 * max(0.0, 16.0 - temp_c)


def ride(seed: int, length_m: float, cruise: float = 12.0, temp_c: float = 10.0, **kw):
    return virtual_ride(seed, length_m=length_m, cruise_mps=cruise, temp_c=temp_c, base_aux_w=cabin_w(temp_c), **kw)


@pytest.fixture(scope="module")
def trained() -> Predictor:
    m = model()
    hist = [history_ride(ride(seed, length, c, t), m)
            for seed, (length, c, t) in enumerate(zip(LENGTHS, CRUISE, TEMPS, strict=True))]
    return Predictor(m).fit(hist)


def test_empty_history_is_physics_only_and_says_so() -> None:
    p = Predictor(model()).fit([])
    plan = p.plan(route_of(6000.0, limit_mps=13.9, stop_every_m=700.0))
    assert any("physics-only" in n for n in plan.notes)
    b = plan.before
    # the stated interval: exp(±1.645 · 0.15)
    assert b.p95_j / b.energy_j == pytest.approx(np.exp(Z90 * 0.15), rel=1e-6)
    assert b.p05_j / b.energy_j == pytest.approx(np.exp(-Z90 * 0.15), rel=1e-6)
    # physics at 0.75 × the limit with a stop at every stop line: the virtual ride (12 m/s legs, stops
    # every 700 m, 300 W of aux the physics cannot know) lies inside the stated interval
    truth = measured_energy_j(virtual_ride(20, length_m=6000.0))
    assert b.p05_j < truth < b.p95_j


def test_history_teaches_the_pace_and_the_energy(trained: Predictor) -> None:
    tel = ride(30, 6200.0)
    plan = trained.plan(route_of(6200.0))
    truth = measured_energy_j(tel)
    # the learned pace: the planned drive takes the time the history's mean driver takes, within 10 %
    assert plan.drive.t_s[-1] == pytest.approx(tel.duration_s, rel=0.10)
    assert plan.before.energy_j == pytest.approx(truth, rel=0.06)
    assert plan.before.p05_j < truth < plan.before.p95_j
    assert not any("physics-only" in n for n in plan.notes)
    # the learned unseen load: 300 W + 150 W/K below 16 °C, i.e. a0 = 300 W and a1 = 1500 W per 10 K
    assert trained.loads.power_w(10.0, np.array([1800.0]))[0] == pytest.approx(cabin_w(10.0), rel=0.15)
    assert trained.loads.power_w(25.0, np.array([1800.0]))[0] == pytest.approx(cabin_w(25.0), rel=0.25)


def test_checkpoints_use_only_the_ride_so_far_and_narrow(trained: Predictor) -> None:
    tel = ride(31, 6000.0, cruise=13.5, temp_c=3.0)  # a brisk driver on a cold day
    plan = trained.plan(route_of(6000.0, temp_c=3.0))
    ests, measured = checkpoints(trained, plan, tel)
    assert [e.fraction for e in ests] == [0.10, 0.25, 0.50, 0.75, 0.90]
    assert measured == pytest.approx(measured_energy_j(tel), rel=1e-3)
    widths = [(e.p95_j - e.p05_j) for e in ests]
    before = plan.before.p95_j - plan.before.p05_j
    # on these rides the before-ride spread is small (2-3 %: the pace changes the city energy little) and as
    # large as the plan's phase error (a stop just behind or ahead), so the interval cannot narrow much; it
    # must not widen either (the narrowing on real trips, whose before-ride spread is ~18 %, is asserted in
    # test_realdata_predict.py)
    assert max(widths) <= before * 1.05
    t = tel.columns["t_s"]
    for e in ests:
        # the time of each checkpoint is where the ride reached that share of the route
        assert 0.0 < e.t_s < t[-1]
        assert e.p05_j <= measured <= e.p95_j
    # the energy so far is a floor: the estimate at 90 % cannot be below what was used by then
    cut = prepare_ride(tel.select(t <= ests[-1].t_s), model().profile)
    assert ests[-1].p05_j >= cut.measured_energy_j - 1.0


def test_a_heater_switched_on_halfway_is_caught_within_two_minutes(trained: Predictor) -> None:
    """3 kW from t = 300 s, unknown to the route and the history: before it the interval is the heater-less
    ride's; within 2 minutes of it the interval covers the true total, which includes the heater."""
    on = 300.0
    tel = ride(40, 6000.0, heater_w=3000.0, heater_from_s=on)
    truth = measured_energy_j(tel)
    plan = trained.plan(route_of(6000.0))
    t = tel.columns["t_s"]
    m = model()
    before_on = refine(trained, plan, prepare_ride(tel.select(t <= on), m.profile))
    assert before_on.p95_j < truth  # not yet: nothing could tell
    caught = []
    for after in (30.0, 60.0, 90.0, 120.0):
        est = refine(trained, plan, prepare_ride(tel.select(t <= on + after), m.profile))
        caught.append(est.p05_j <= truth <= est.p95_j)
    assert caught[-1] and sum(caught) >= 3, caught


def test_a_warm_up_burst_is_counted_once_not_extrapolated(trained: Predictor) -> None:
    """An extra 3 kW·exp(−t / 90 s) (a cold cabin warmed up fast), unknown to the route and the history: by 25 %
    of the route (~2.5 min) most of it is spent, and the estimate counts what was used in full and forecasts
    the rest from the plan. Measured: +4.7 % at 25 %, 0.0 % at 50 %; the earlier online form (before e4b97a5:
    a share-driven part of the deviation, every state extrapolated) +8.6 % at 25 %."""
    from biro_core.telemetry import telemetry_from_columns

    base = ride(42, 6000.0)
    c = dict(base.columns)
    burst = 3000.0 * np.exp(-c["t_s"] / 90.0)
    c["battery_current_a"] = c["battery_current_a"] + burst / c["battery_voltage_v"]
    tel = telemetry_from_columns(c, dict(base.meta), source="virtual-burst")
    truth = measured_energy_j(tel)
    assert truth - measured_energy_j(base) == pytest.approx(3000.0 * 90.0, rel=0.02)
    plan = trained.plan(route_of(6000.0))
    ests, _measured = checkpoints(trained, plan, tel, (0.25, 0.50))
    errors = [(e.energy_j - truth) / truth for e in ests]
    assert abs(errors[0]) < 0.065 and abs(errors[1]) < 0.02, errors
    assert all(e.p05_j <= truth <= e.p95_j for e in ests)


def test_the_filter_finds_the_extra_power(trained: Predictor) -> None:
    from biro_core.predict.online import OnlineRefiner, feed_ride

    tel = ride(41, 6000.0, heater_w=1500.0, heater_from_s=0.0)
    plan = trained.plan(route_of(6000.0))
    r = OnlineRefiner(trained, plan)
    part = prepare_ride(tel.select(tel.columns["t_s"] <= 240.0), model().profile)
    feed_ride(r, part)
    assert r.kf.x[0, 0] == pytest.approx(1500.0, abs=250.0)
    assert np.sqrt(r.kf.P[0, 0]) < trained.sigma_aux_w + 1e-9 or np.sqrt(r.kf.P[0, 0]) < 200.0


def test_cli_json_has_the_contract_fields(tmp_path, trained: Predictor, capsys) -> None:
    hist = []
    for seed, length in enumerate(LENGTHS[:4]):
        path = tmp_path / f"h{seed}.csv"
        write_telemetry(path, virtual_ride(seed, length_m=length))
        hist.append(str(path))
    ride = tmp_path / "ride.csv"
    write_telemetry(ride, virtual_ride(50, length_m=5000.0))
    route = tmp_path / "route.csv"
    write_route(route, route_of(5000.0))
    out, png = tmp_path / "p.json", tmp_path / "p.png"
    rc = main(["predict", "--route", str(route), "--history", *hist, "--ride", str(ride), "--json", str(out),
               "--plot", str(png)])
    assert rc == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(out.read_text())
    assert {"route_distance_m", "before", "online", "measured_energy_wh"} <= set(data)
    assert data["route_distance_m"] == pytest.approx(5000.0)
    assert set(data["before"]) == {"energy_wh", "p05_wh", "p95_wh", "range_km"}
    assert [o["fraction"] for o in data["online"]] == [0.10, 0.25, 0.50, 0.75, 0.90]
    for o in data["online"]:
        assert set(o) == {"fraction", "t_s", "energy_wh", "p05_wh", "p95_wh", "range_km"}
        assert o["p05_wh"] <= o["energy_wh"] <= o["p95_wh"]
    assert data["measured_energy_wh"] == pytest.approx(measured_energy_j(virtual_ride(50, length_m=5000.0)) / 3600,
                                                       rel=2e-3)
    # range: the usable energy (80 % of the i3's pack) over the predicted consumption
    b = data["before"]
    usable_wh = model().profile.energy_j * 0.8 / 3600
    assert b["range_km"] == pytest.approx(usable_wh / (b["energy_wh"] / 5.0), rel=2e-3)


def test_cli_without_history_and_with_a_bad_route(tmp_path, capsys) -> None:
    route = tmp_path / "route.csv"
    route.write_text("# vehicle: bmw_i3\ndistance_m,elevation_m,speed_limit_mps\n0,500,13.9\n500,x,13.9\n"
                     "1000,505,13.9\n900,505,13.9\n2000,510,13.9\n", encoding="utf-8")
    out = tmp_path / "p.json"
    assert main(["predict", "--route", str(route), "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert "line 4" in err and "line 6" in err  # the bad cell and the backwards distance, by line
    data = json.loads(out.read_text())
    assert data["online"] == [] and "measured_energy_wh" not in data
    assert data["route_distance_m"] == 2000.0
    assert any("physics-only" in n for n in data["notes"])
    # a past ride too short to learn from is left out with a line, the rest of the history is used
    short = tmp_path / "short.csv"
    write_telemetry(short, virtual_ride(60, length_m=5000.0).select(np.arange(5)))
    assert main(["predict", "--route", str(route), "--history", str(short), "--json", str(out)]) == 0
    assert "left out" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("elevation_m\n1\n2\n", encoding="utf-8")
    assert main(["predict", "--route", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "distance_m" in err and "\n" not in err
