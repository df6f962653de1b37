"""The diagnosis on rides made by the contract's equations written again in the tests (tests/reference_physics.py).

Not circular: the ride comes from an independent implementation, so a wrong factor or sign in
`biro_core` (rolling × 1.05, a flipped grade) shows as an unexplained residual, and a hidden
effect must be found with the value the reference car had. Then each significance gate of
docs/diagnose.md gets a ride on which it alone decides (the others pass, checked here by the
tests' own arithmetic), so loosening or removing that gate calls an effect significant.

The thresholds are written as numbers here, from docs/diagnose.md, never imported: a test that
read them from biro_core would move with a wrong value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_physics as rp

from biro_core.commands.diagnose import diagnose_file

DURATION_S = 300.0  # a few minutes of driving: ~2.2 km, 42 m of net climb (rolling hills on a 1 % rise)


def make_ride(tmp_path, name: str, hidden: rp.Hidden | None = None, heading: bool = False, exact: bool = False,
              crew_kg: float = rp.CREW_MASS_KG, soc0: float = 0.8):
    t, v, a, z, s = rp.drive(DURATION_S)
    psi = rp.loop_heading(t, v) if heading else None
    ride = rp.run(t, v, a, s, crew_kg=crew_kg, soc0=soc0, h=hidden or rp.Hidden(), elevation=z, heading=psi)
    return rp.write_ride(tmp_path / f"{name}.csv", ride, exact=exact)


def blocks_a(t: np.ndarray) -> np.ndarray:
    """docs/diagnose.md: alternating blocks of max(30 s, duration/10); True = the first half's blocks."""
    length = max(30.0, (t[-1] - t[0]) / 10.0)
    return (np.floor((t - t[0]) / length).astype(int) % 2) == 0


def zero_mean_per_block(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The disturbance with its mean taken out of every block: a constant fitted on any half sees the
    hidden load alone, so each gate's number follows from the design (see `gate_numbers`)."""
    length = max(30.0, (t[-1] - t[0]) / 10.0)
    idx = np.floor((t - t[0]) / length).astype(int)
    out = x.copy()
    for k in np.unique(idx):
        sel = idx == k
        out[sel] -= out[sel].mean()
    return out


def top(diag):
    sig = [c for c in diag.candidates if c.significant]
    return sig[0] if sig else None


def summary(diag) -> list:
    return [(c.effect, c.significant, round(c.delta_bic, 1), round(c.cv_gain, 3), c.reason[:60])
            for c in diag.candidates]


# --- the reference car and the Model agree on a clean ride --------------------------------------------


@pytest.mark.parametrize("exact", [True, False], ids=["exact", "logger-steps"])
def test_clean_reference_ride_is_explained(tmp_path, exact):
    """Nothing missing: the energy error is the numerics' own (acceleration from a 2 s local fit, slope
    over 20 m, the logger's 10 mA steps), measured 0.01 %; 0.5 % is 4× below what rolling × 1.05
    moves (the rolling work is 43 % of this ride's energy: +2.1 %), and a flipped grade moves it by
    tens of per cent (42 m of climb: 185 kJ of 742 kJ)."""
    diag, _ = diagnose_file(make_ride(tmp_path, "clean", exact=exact))
    print(f"\nclean reference ride: energy error {diag.energy_error_pct:+.3f} %, RMSE {diag.rmse_power_w:.1f} W")
    assert abs(diag.energy_error_pct) < 0.5
    assert diag.rmse_power_w < 25.0  # of a ride averaging 2.5 kW
    assert not any(c.significant for c in diag.candidates), summary(diag)


def test_clean_reference_ride_with_a_heavy_crew_and_full_battery(tmp_path):
    """Crew 160 kg from the metadata, SOC 90 %: no regen (the friction brakes take all braking)."""
    diag, _ = diagnose_file(make_ride(tmp_path, "heavy", crew_kg=160.0, soc0=0.9))
    print(f"\nheavy crew, SOC 90 %: energy error {diag.energy_error_pct:+.3f} %, RMSE {diag.rmse_power_w:.1f} W")
    assert abs(diag.energy_error_pct) < 0.5
    assert diag.rmse_power_w < 25.0
    assert not any(c.significant for c in diag.candidates), summary(diag)


# --- hidden effects of the reference car are found, with the value it had ----------------------------

NOISE = dict(sigma_w=60.0, corr_s=1.0)  # unmodeled power (driver, gusts): 60 W, correlated over ~1 s


def noisy(hidden: rp.Hidden, seed: int = 4) -> rp.Hidden:
    t = np.arange(0.0, DURATION_S + 0.05, 0.1)
    hidden.disturbance_w = rp.ar1_noise(t.size, NOISE["sigma_w"], NOISE["corr_s"], 0.1, seed)
    return hidden


@pytest.mark.parametrize(
    ("name", "hidden", "heading", "truth"),
    [
        ("aux_load", rp.Hidden(aux_w=150.0), False, {"power_w": 150.0}),
        ("extra_mass", rp.Hidden(extra_kg=90.0), False, {"mass_kg": 90.0}),
        ("wind", rp.Hidden(wind_mps=4.0, wind_from_deg=60.0), True, {"speed_mps": 4.0, "from_deg": 60.0}),
    ],
)
def test_hidden_effect_of_the_reference_car_is_found(tmp_path, name, hidden, heading, truth):
    diag, _ = diagnose_file(make_ride(tmp_path, name, noisy(hidden), heading=heading))
    best = top(diag)
    assert best is not None and best.effect == name, summary(diag)
    for key, value in truth.items():
        assert best.params[key] == pytest.approx(value, rel=0.1), best.params
    after, _ = diagnose_file(make_ride(tmp_path, name + "2", noisy(hidden), heading=heading), adds=[name])
    assert abs(after.energy_error_pct) < 0.5
    assert not any(c.significant for c in after.candidates), summary(after)


@pytest.mark.parametrize(
    ("drop", "truth"),
    [("motor_losses", {"c1_w_s_per_rad": 10.0, "c2_w_per_nm2": 0.0311}), ("grade", {}), ("regen", {})],
)
def test_dropped_effect_of_the_reference_car_is_found(tmp_path, drop, truth):
    """The reference car has the paper's loss model; the diagnosis runs without one of its effects."""
    diag, _ = diagnose_file(make_ride(tmp_path, "full", noisy(rp.Hidden())), drops=[drop])
    best = top(diag)
    assert best is not None and best.effect == drop, summary(diag)
    for key, value in truth.items():
        assert best.params[key] == pytest.approx(value, rel=0.1), best.params
    assert abs(best.energy_error_pct_after) < 0.5


def test_grade_sign_climbing_costs_what_the_climb_lifts(tmp_path):
    """One-way: the same ride reversed in height (a descent of 42 m) must cost less by 2·m·g·Δh
    less what regen and friction brakes cannot take back; the diagnosis explains both rides."""
    t, v, a, z, s = rp.drive(DURATION_S)
    up = rp.run(t, v, a, s, elevation=z)
    down = rp.run(t, v, a, -s, elevation=2 * z[0] - z)
    diag_up, _ = diagnose_file(rp.write_ride(tmp_path / "up.csv", up))
    diag_down, _ = diagnose_file(rp.write_ride(tmp_path / "down.csv", down))
    assert up.energy_j - down.energy_j > 2 * 449.0 * 9.81 * (z[-1] - z[0]) * 0.5
    assert abs(diag_up.energy_error_pct) < 0.5 and abs(diag_down.energy_error_pct) < 1.0


# --- each significance gate alone decides on its own ride -------------------------------------------


def gate_numbers(diag) -> dict:
    """The aux_load candidate's gate quantities by the tests' own arithmetic: a constant power's least
    squares fit is the weighted mean of the residual (bounded below by 0), on the ride and on each half."""
    ride = diag.ride
    w, r = ride.weights, ride.measured_power - diag.modeled_power
    p_hat = max(0.0, float(np.sum(w * r) / np.sum(w)))
    sse0, sse1 = float(np.sum(w * r * r)), float(np.sum(w * (r - p_hat) ** 2))
    a = blocks_a(ride.inputs.t_s)
    folds, held, held0 = [], 0.0, 0.0
    for train in (a, ~a):
        test = ~train
        p_tr = max(0.0, float(np.sum(w[train] * r[train]) / np.sum(w[train])))
        r1, r0 = float(np.sum(w[test] * (r[test] - p_tr) ** 2)), float(np.sum(w[test] * r[test] ** 2))
        folds.append(r1 < r0)
        held, held0 = held + r1, held0 + r0
    rmse0 = math.sqrt(sse0 / np.sum(w))
    e_meas = float(np.sum(w * ride.measured_power))
    d_e = p_hat * float(np.sum(w))
    return {
        "power_w": p_hat,
        "folds": folds,
        "heldout_gain": 1.0 - held / held0,
        "rmse_gain": 1.0 - math.sqrt(sse1 / sse0),
        "energy_matters": d_e >= 0.03 * e_meas and d_e / ride.duration_s >= 3.0 * rmse0 / math.sqrt(diag.n_eff),
    }


def gate_ride(tmp_path, name: str, aux_w, sigma_w: float, corr_s: float, seed: int):
    t = np.arange(0.0, DURATION_S + 0.05, 0.1)
    aux = aux_w(t) if callable(aux_w) else aux_w
    dist = zero_mean_per_block(rp.ar1_noise(t.size, sigma_w, corr_s, 0.1, seed), t)
    diag, _ = diagnose_file(make_ride(tmp_path, name, rp.Hidden(aux_w=aux, disturbance_w=dist)))
    cand = next(c for c in diag.candidates if c.effect == "aux_load")
    g = gate_numbers(diag)
    print(f"\n{name}: ΔBIC {cand.delta_bic:+.1f}, held-out gain {100 * cand.cv_gain:.2f} %, "
          f"folds {g['folds']}, RMSE gain {100 * g['rmse_gain']:.2f} %, energy matters {g['energy_matters']}, "
          f"n_eff {diag.n_eff:.0f}, fitted {cand.params.get('power_w', math.nan):.1f} W "
          f"-> significant {cand.significant}")
    # the tests' arithmetic is the diagnosis's: same fitted value, same held-out gain
    assert cand.params["power_w"] == pytest.approx(g["power_w"], rel=1e-3, abs=0.5)
    assert cand.cv_gain == pytest.approx(g["heldout_gain"], abs=2e-3)
    return cand, g


def test_gate_delta_bic(tmp_path):
    """A 100 W load under correlated 365 W noise (n_eff ≈ 130): ΔBIC between −10 and −1, every other
    gate passes (held-out gain 2–10 % in both halves, RMSE −4 %). Only ΔBIC < −10 refuses it; a
    threshold of −1, or no ΔBIC at all, would call it significant."""
    cand, g = gate_ride(tmp_path, "gate_bic", 100.0, 365.0, 1.8, seed=3)
    assert -10.0 <= cand.delta_bic < -1.0
    assert all(g["folds"]) and 0.02 <= cand.cv_gain < 0.10
    assert g["rmse_gain"] >= 0.03 or g["energy_matters"]
    assert not cand.significant, cand.reason


def test_gate_heldout_gain_at_least_2_percent(tmp_path):
    """A 100 W load (3.9 % of the energy) under white 900 W noise: ΔBIC −29, both halves better, it
    matters by energy, but the held-out gain is 1.2 %. Only the ≥ 2 % rule refuses it; allowing any
    gain (or a negative one) would call it significant."""
    cand, g = gate_ride(tmp_path, "gate_cv", 100.0, 900.0, 0.0, seed=1)
    assert cand.delta_bic < -10.0 and all(g["folds"]) and g["energy_matters"]
    assert 0.0 < cand.cv_gain < 0.02
    assert not cand.significant, cand.reason


def test_gate_both_halves(tmp_path):
    """A heater cycling 200 W / 76 W every other 30 s block: fitted on the 200 W half it makes the other
    half worse, fitted on the 76 W half it improves the first. ΔBIC −78, held-out gain 16 % in total,
    RMSE −24 %: only "both halves" refuses it; "any half" would call it significant."""
    cand, g = gate_ride(tmp_path, "gate_folds", lambda t: np.where(blocks_a(t), 200.0, 76.0), 150.0, 0.0, seed=1)
    assert cand.delta_bic < -10.0 and cand.cv_gain >= 0.02 and g["rmse_gain"] >= 0.03
    assert sorted(g["folds"]) == [False, True]
    assert not cand.significant, cand.reason


def test_gate_it_matters(tmp_path):
    """A 40 W load under white 196 W noise: statistically certain (ΔBIC −114, held-out gain 4 % in both
    halves) but the RMSE falls only 2 % and the energy changes 1.6 % (< 3 %). Only "it matters"
    refuses it; without that gate it would be significant."""
    cand, g = gate_ride(tmp_path, "gate_matters", 40.0, 196.0, 0.0, seed=1)
    assert cand.delta_bic < -10.0 and all(g["folds"]) and cand.cv_gain >= 0.02
    assert g["rmse_gain"] < 0.03 and not g["energy_matters"]
    assert not cand.significant, cand.reason


def test_gates_pass_a_load_that_clears_them_all(tmp_path):
    """The counterpart: the same kind of ride with a 250 W load clears every gate (so the gates above
    refuse for their own reason, not because aux_load can never win on these rides)."""
    cand, g = gate_ride(tmp_path, "gate_pass", 250.0, 365.0, 1.8, seed=3)
    assert cand.delta_bic < -10.0 and all(g["folds"]) and cand.cv_gain >= 0.02 and g["rmse_gain"] >= 0.03
    assert cand.significant, cand.reason
    assert cand.params["power_w"] == pytest.approx(250.0, rel=0.05)


def test_gate_strong_heldout_gain_admits_what_delta_bic_alone_would_not(tmp_path):
    """docs/diagnose.md: ΔBIC < −10 *or* a held-out gain ≥ 10 %. A 120 W load under noise correlated over
    8 s (n_eff ≈ 43, as on a real trip whose residual wanders): ΔBIC about −5, but fitted on either half it
    explains ≥ 10 % of the other. Significant, through the held-out arm alone."""
    cand, g = gate_ride(tmp_path, "gate_strong", 120.0, 300.0, 8.0, seed=1)
    assert -10.0 <= cand.delta_bic and cand.cv_gain >= 0.10 and all(g["folds"]) and g["rmse_gain"] >= 0.03
    assert cand.significant, cand.reason
