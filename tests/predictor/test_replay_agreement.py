"""The predictor's live path against `biro predict --ride` on the bundled sample ride (what `make demo` replays).

The live path is the graph's without DDS: the dynamics node's core (`biro_core.live.LiveEstimator`) turns the
ride's samples into its estimates, taken at its 10 Hz publish rate, and the predictor node's core
(`biro_core.predict.live.LiveFeed`) is fed their measured − modelled power, road-load effect power, distance
and measured energy, as the node is from /biro/energy (tests/predictor/test_predictor_node.py: the node is
exactly the feed). Independent truth: the CLI's checkpoints (`biro predict --route --ride --json`), computed
offline from the ride cut at each checkpoint. The slope is the offline ride's (the elevation node's fusion
is not part of this comparison); tests/bringup/test_bringup_route_advice.py compares the whole graph.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from biro_core.cli import main
from biro_core.live import LiveEstimator, LiveSample
from biro_core.model import Model
from biro_core.predict import Predictor
from biro_core.predict.live import LiveFeed, road_power_w
from biro_core.profile import load_profile
from biro_core.readers import load_ride
from biro_core.ride import prepare_ride
from biro_core.routefile import read_route

ROOT = Path(__file__).resolve().parents[2]
LOG, ROUTE = ROOT / "bags" / "sample_ride.log.gz", ROOT / "bags" / "sample_route.csv"
PUBLISH_EVERY = 5  # the dynamics node publishes 10 of its 50 estimates per second
# Live against offline: the window means come from 10 Hz estimates instead of 50 Hz samples, the live
# smoothing ends 1 s behind the newest sample while the CLI's cut ride smooths up to its end, and the
# checkpoint is interpolated between two 1 s estimates. Measured on this ride: within 0.13 % of the
# energy and of both quantiles; the tolerance 0.5 % is far below what a lost or doubled 15 s window
# (1-3 %) or a checkpoint off by seconds does, and the interval is ±25 % wide.
AGREEMENT_REL = 0.005


def test_live_feed_agrees_with_biro_predict_ride_at_the_checkpoints(tmp_path: Path) -> None:
    out = tmp_path / "predict.json"
    assert main(["predict", "--route", str(ROUTE), "--ride", str(LOG), "--json", str(out)]) == 0
    cli = json.loads(out.read_text())
    tel = load_ride(LOG)
    model = Model(load_profile("biro"))
    ride = prepare_ride(tel, model.profile)  # the slope and the inputs the dynamics node would get
    predictor = Predictor(model).fit([])
    plan = predictor.plan(read_route(ROUTE))
    est = LiveEstimator(model, crew_mass_kg=tel.crew_mass_kg)
    feed = LiveFeed(predictor, plan)
    c = tel.columns
    inp = ride.inputs
    temp_k = inp.ambient_temp_k if inp.ambient_temp_k is not None else np.full(len(inp), np.nan)
    series: list[tuple[float, float, float, float]] = []  # (fraction, energy, p05, p95) once a second
    n, last = 0, -np.inf
    for i in range(len(inp)):
        s = LiveSample(t=float(inp.t_s[i]), speed=float(c["speed_mps"][i]), voltage=float(c["battery_voltage_v"][i]),
                       current=float(c["battery_current_a"][i]), soc=float(c["soc_pct"][i]) / 100.0,
                       slope=float(inp.slope[i]), ambient_temp_k=float(temp_k[i]),
                       pressure_pa=float(c["pressure_pa"][i]))
        for e in est.push(s):
            n += 1
            if n % PUBLISH_EVERY:
                continue
            feed.push(e.t, e.measured_power_w - e.modeled_power_w,
                      road_power_w(list(e.effect_power_w), list(e.effect_power_w.values())),
                      e.distance_m, e.measured_energy_j)
            if e.t >= last + 1.0:
                last = e.t
                r = feed.estimate()
                series.append((r.fraction, r.energy_j, r.p05_j, r.p95_j))
    arr = np.array(series)
    assert len(cli["online"]) == 5 and np.all(np.diff(arr[:, 0]) >= 0)
    worst = 0.0
    for cp in cli["online"]:
        live = [np.interp(cp["fraction"], arr[:, 0], arr[:, k]) / 3600.0 for k in (1, 2, 3)]
        for value, key in zip(live, ("energy_wh", "p05_wh", "p95_wh"), strict=True):
            worst = max(worst, abs(value - cp[key]) / cp[key])
            assert value == pytest.approx(cp[key], rel=AGREEMENT_REL), (cp["fraction"], key, value, cp[key])
    print(f"live feed vs biro predict --ride, 5 checkpoints: worst relative difference {100 * worst:.3f} %")
