"""The live estimator gives the offline evaluation's numbers, and survives a restart."""

import math

import numpy as np
import pytest

from biro_core.commands.simulate import simulated_ride
from biro_core.diagnose import terminal_power
from biro_core.live import LiveEstimator, LiveSample
from biro_core.model import Model
from biro_core.ride import prepare_ride


def samples_of(tel):
    c = tel.columns
    n = len(tel)
    nan = np.full(n, math.nan)
    soc = c.get("soc_pct", nan) / 100.0
    for k in range(n):
        yield LiveSample(t=c["t_s"][k], speed=c["speed_mps"][k], voltage=c["battery_voltage_v"][k],
                         current=c["battery_current_a"][k], soc=soc[k], slope=SLOPE[k],
                         ambient_temp_k=c["ambient_temp_c"][k] + 273.15, pressure_pa=c["pressure_pa"][k])


SLOPE = None


@pytest.fixture(scope="module")
def ride():
    tel, _sim, _m = simulated_ride("paper-route", seed=4, noise=True)
    return tel


def test_live_equals_offline(ride):
    global SLOPE
    model = Model()
    pr = prepare_ride(ride, model.profile)
    SLOPE = pr.inputs.slope  # the live node gets its slope from the elevation node; here: the same slope
    pr.inputs.heading = None
    offline = terminal_power(model, pr.inputs)
    live = LiveEstimator(model, crew_mass_kg=ride.crew_mass_kg)
    est = [e for s in samples_of(ride) for e in live.push(s)]
    n = len(est)
    assert n > 0.99 * len(ride)  # only the last half-window is still pending
    got = np.array([e.modeled_power_w for e in est])
    assert np.max(np.abs(got - offline[:n])) < 1e-6 * np.max(np.abs(offline))
    e_off = float(np.sum(pr.weights[:n] * offline[:n]) - 0.5 * pr.weights[n - 1] * 0)  # same samples
    w = np.diff(pr.inputs.t_s[:n])
    e_off = float(np.sum(0.5 * (offline[1:n] + offline[: n - 1]) * w))
    assert est[-1].modeled_energy_j == pytest.approx(e_off, rel=1e-9)
    meas = pr.measured_power[:n]
    assert est[-1].measured_energy_j == pytest.approx(float(np.sum(0.5 * (meas[1:] + meas[:-1]) * w)), rel=1e-9)
    # SOC by eq. 7 falls with the ideal energy
    assert est[-1].modeled_soc < est[0].modeled_soc


def test_restart_resumes_from_saved_state(ride, tmp_path):
    model = Model()
    state = tmp_path / "dyn.json"
    first = LiveEstimator(model)
    samples = list(samples_of(ride))
    half = len(samples) // 2
    for s in samples[:half]:
        first.push(s)
    first.save(state)
    saved = first.counters
    second = LiveEstimator(model)
    msg = second.restore(state, now_t=samples[half].t)
    assert msg.startswith("resumed")
    assert second.counters.modeled_energy_j == saved.modeled_energy_j
    est = [e for s in samples[half:] for e in second.push(s)]
    assert est[-1].modeled_energy_j > saved.modeled_energy_j
    assert est[-1].modeled_soc < saved.modeled_soc


def test_implausible_saved_state_is_rejected(tmp_path):
    state = tmp_path / "bad.json"
    state.write_text('{"t_last": 5.0, "modeled_soc": 7.0, "measured_energy_j": 1.0, "modeled_energy_j": 1.0, '
                     '"distance_m": 0.0, "effect_energy_j": {}}')
    est = LiveEstimator(Model())
    assert "rejected" in est.restore(state) and "SOC" in est.restore(state)
    state.write_text("{not json")
    assert "unreadable" in est.restore(state)
    assert est.counters.modeled_energy_j == 0.0
