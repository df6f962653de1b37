"""Model against measurement, computed once: the modeled terminal power and the residual metrics.

`diagnose`, `fit`, the report, the live checks and the benches all compare a model with a ride
through these, so "RMSE" and "energy error" mean the same number everywhere:
- power RMSE (W): the time-weighted root mean square of measured − modeled terminal power
  (trapezoid weights, so an uneven sample rate does not weigh a stretch twice);
- energy error (%): (modeled − measured battery energy) / measured, positive when the model
  over-predicts; NaN for a ride whose measured energy is zero.
Powers are at the battery terminals, V·I, positive discharging.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from biro_core.model import Model, RideInputs
from biro_core.ops import NUMPY


def terminal_power(model: Model, inputs: RideInputs) -> np.ndarray:
    """Modeled battery terminal power (W) along the ride; regen gated by the car's own SOC when known.

    The terminal power V·I does not depend on R_i (it only splits V and I), so the comparison needs
    no SOC integration: this fast path is what fitting calls hundreds of times."""
    soc = inputs.soc_measured
    if soc is None:
        soc = np.full(len(inputs), inputs.soc0 if inputs.soc0 is not None else 0.8)
    pt = model.point(model.state(inputs, soc), inputs.crew_mass_kg, NUMPY)
    p = np.broadcast_to(np.asarray(pt.terminal_power, dtype=float), (len(inputs),)).astype(float)
    if inputs.aux_known_w is not None:
        p = p + np.nan_to_num(inputs.aux_known_w)
    return p


def rmse_w(ride: Any, power: np.ndarray) -> float:
    """Time-weighted RMS of the ride's measured minus `power` (W); `ride` is a PreparedRide."""
    w = ride.weights
    r = ride.measured_power - power
    return float(np.sqrt(np.sum(w * r * r) / max(float(np.sum(w)), 1e-12)))


def energy_error_pct(ride: Any, power: np.ndarray) -> float:
    """(modeled − measured energy) / measured, in %, of `power` on a PreparedRide; NaN when it used none."""
    e_meas = ride.measured_energy_j
    if abs(e_meas) < 1e-9:
        return math.nan
    return 100.0 * (float(np.sum(ride.weights * power)) - e_meas) / e_meas


def weighted_sse(ride: Any, power: np.ndarray) -> float:
    """Time-weighted sum of squared residuals (W²·s): what the fits minimise and ΔBIC compares."""
    return float(np.sum(ride.weights * (ride.measured_power - power) ** 2))
