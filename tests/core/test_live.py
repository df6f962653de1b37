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


def test_smoothing_is_exact_on_a_polynomial_ride_with_regular_and_jittered_stamps():
    """Speed and acceleration come from a 4th-order least-squares fit over each 2 s window (Savitzky-Golay
    on regular stamps, a fit on the actual times otherwise): on a ride whose speed IS a 4th-order polynomial
    of time, both must equal the polynomial and its derivative at every sample, whichever path, window
    position or buffer compaction (6 000 samples: the array buffers fill and move a dozen times)."""
    rng = np.random.default_rng(5)
    n = 6_000
    t0 = 1_767_225_600.0  # bus time as epoch seconds, as live
    rel = 0.02 * np.arange(n)
    jitter = np.where((np.arange(n) > n // 2) & (rng.random(n) < 0.1), rng.uniform(-4e-3, 4e-3, n), 0.0)
    rel = rel + jitter  # the first half regular (Savitzky-Golay path), the second half not (polyfit path)
    coef = np.array([8.0, 0.03, -2e-5, 1e-8, -1e-12])  # m/s, positive over the 120 s
    speed = np.polynomial.polynomial.polyval(rel, coef)
    accel = np.polynomial.polynomial.polyval(rel, np.polynomial.polynomial.polyder(coef))
    live = LiveEstimator(Model())
    est = [e for k in range(n) for e in live.push(LiveSample(t=t0 + rel[k], speed=float(speed[k])))]
    assert len(est) > n - 60  # only the last half-window is pending
    k = np.searchsorted(t0 + rel, [e.t for e in est])
    assert np.array_equal(t0 + rel[k], [e.t for e in est])
    assert np.max(np.abs(np.array([e.speed for e in est]) - speed[k])) < 1e-6
    assert np.max(np.abs(np.array([e.accel for e in est]) - accel[k])) < 1e-5
    assert live._i1 - live._i0 == len(live.buf) < 200  # the arrays hold the window, not the ride
    # with noise the window matters: at jittered stamps, the fit over exactly |t - t_k| <= 1 s
    noisy = speed + rng.normal(0.0, 0.3, n)
    live = LiveEstimator(Model())
    est = {e.t: e for k in range(n // 2, n) for e in live.push(LiveSample(t=t0 + rel[k], speed=float(noisy[k])))}
    checked = 0
    for k in rng.choice(np.arange(n // 2 + 100, n - 100), 40, replace=False):
        inside = np.abs(rel - rel[k]) <= 1.0 + 1e-6
        c = np.polynomial.polynomial.polyfit(rel[inside] - rel[k], noisy[inside], 4)
        e = est[t0 + rel[k]]
        assert e.speed == pytest.approx(max(c[0], 0.0), abs=1e-6) and e.accel == pytest.approx(c[1], abs=1e-5)
        checked += 1
    assert checked == 40
