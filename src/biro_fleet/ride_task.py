"""One ride of a fleet, as one task: content hash → diagnosis → the car's parameters on this ride → a row.

Plain Python (no Dask), so a test calls it directly and a worker runs it unchanged. The worker opens
the ride itself (any kind `biro diagnose` accepts, through `biro_core.readers`), so the client never
holds raw rides and a worker holds one ride at a time.

Tracked parameters (the per-car history, `biro_fleet.history`), each with its standard error:
- `c_r`: rolling resistance coefficient (the catalog's `rolling.c_r`);
- `aux_w`: constant electrical power beyond the profile's model, W (a heater, lights; ≈ 0 on a
  healthy car, and left unbounded so that noise scatters evenly around 0);
- `loss_scale`: factor on the profile's drive-train losses (`motor_losses` or `drive_map`; 1 = as
  the profile says);
- `r_i_ohm`: the pack's internal resistance, Ω, from the voltage (terminal power does not depend on
  R_i, eq. 6): V = a + b·q − R_i·I, q = ∫I dt the charge drawn (the open-circuit voltage falls
  linearly with it over a ride), I positive discharging.
The power parameters come from a Gauss-Newton fit of measured − modeled terminal power (two steps
from the profile's values; aux is exactly linear, C_r and the loss scale nearly so). Standard errors
are inflated by samples / effective samples (`biro_core.diagnose.effective_samples`), because the
residual is correlated in time.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np

from biro_core.atmosphere import ZERO_C_K
from biro_core.diagnose import diagnose, effective_samples
from biro_core.errors import BiroInputError, printable
from biro_core.model import Model
from biro_core.profile import load_profile
from biro_core.readers import load_ride
from biro_core.residuals import terminal_power
from biro_core.ride import PreparedRide, prepare_ride

ANALYSIS_VERSION = "1"  # bump when a row's meaning changes: cached rows of another version are recomputed
HASH_CHUNK = 1 << 20
TRACKED = ("c_r", "aux_w", "loss_scale", "r_i_ohm")
# the drive-loss parameters a loss scale multiplies, per drive-loss effect of the catalog
LOSS_PARAMS = {"motor_losses": ("c1_w_s_per_rad", "c2_w_per_nm2"), "drive_map": ("c0_w", "c1_w_s_per_rad",
                                                                                 "c2_w_per_nm2", "k_power")}


def content_hash(path: str | Path) -> str:
    """sha256 of the file's bytes (a directory ride, e.g. a rosbag2 folder: of its files, in name order)."""
    h = hashlib.sha256()
    p = Path(path)
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    for f in files:
        if p.is_dir():
            h.update(str(f.relative_to(p)).encode("utf-8", "surrogateescape") + b"\0")
        with f.open("rb") as fh:
            while chunk := fh.read(HASH_CHUNK):
                h.update(chunk)
    return h.hexdigest()


def _finite(x: Any) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def _loss_effect(model: Model) -> str | None:
    return next((n for n in LOSS_PARAMS if model.has(n)), None)


def _with_values(model: Model, c_r: float | None, aux_w: float, scale: float) -> Model:
    """The profile's model with C_r, an extra constant power and the drive losses scaled (values unchecked:
    the fit is a statistic, so aux may go slightly negative on a healthy car)."""
    m = model.with_effect("aux_load", {"power_w": 0.0}) if not model.has("aux_load") else model.copy()
    m.values["aux_load"]["power_w"] = model.values.get("aux_load", {}).get("power_w", 0.0) + aux_w
    if c_r is not None and m.has("rolling"):
        m.values["rolling"]["c_r"] = c_r
    loss = _loss_effect(model)
    if loss:
        for p in LOSS_PARAMS[loss]:
            m.values[loss][p] = model.values[loss][p] * scale
    return m


def fit_power_parameters(model: Model, ride: PreparedRide) -> dict[str, float | None]:
    """C_r, aux_w, loss_scale (and their standard errors) on one ride; energy per unit of each (J)."""
    names = ["aux_w"]
    x = {"aux_w": 0.0}
    if model.has("rolling"):
        names.insert(0, "c_r")
        x["c_r"] = model.values["rolling"]["c_r"]
    if _loss_effect(model):
        names.append("loss_scale")
        x["loss_scale"] = 1.0
    step = {"c_r": 1e-3, "aux_w": 10.0, "loss_scale": 0.05}
    w, meas, inp = ride.weights, ride.measured_power, ride.inputs
    sw = np.sqrt(w)

    def power(v: dict[str, float]) -> np.ndarray:
        return terminal_power(_with_values(model, v.get("c_r"), v["aux_w"], v.get("loss_scale", 1.0)), inp)

    for _ in range(2):  # Gauss-Newton from the profile's values: aux exactly linear, the others nearly
        p0 = power(x)
        jac = np.column_stack([(power({**x, n: x[n] + step[n]}) - p0) / step[n] for n in names])
        a = sw[:, None] * jac
        dx, *_ = np.linalg.lstsq(a, sw * (meas - p0), rcond=None)
        x = {n: x[n] + float(d) for n, d in zip(names, dx)}
    p1 = power(x)
    resid = meas - p1
    sigma2 = float(np.sum(w * resid**2) / max(float(np.sum(w)), 1e-9))  # W², per unit weight-time
    n_eff = effective_samples(ride, resid)
    a = sw[:, None] * jac
    try:
        # white noise of variance σ² per sample at weights w: Cov = (AᵀA)⁻¹·σ²·mean(w); correlated in time: ×n/n_eff
        cov = np.linalg.inv(a.T @ a) * sigma2 * float(np.sum(w)) / max(n_eff, 1.0)
    except np.linalg.LinAlgError:
        cov = np.full((len(names), len(names)), np.nan)
    out: dict[str, float | None] = {}
    for j, name in enumerate(names):
        out[name] = _finite(x[name])
        out[f"{name}_se"] = _finite(math.sqrt(cov[j, j])) if cov[j, j] >= 0 else None
        out[f"e_per_{name}"] = _finite(float(np.sum(w * jac[:, j])))  # J per unit of the parameter
    out["n_eff"] = _finite(n_eff)
    out["fit_rmse_power_w"] = _finite(math.sqrt(sigma2))
    return out


def fit_internal_resistance(ride: PreparedRide) -> dict[str, float | None]:
    """R_i (Ω) and its standard error from V = a + b·q − R_i·I (I positive discharging, q = ∫I dt)."""
    tel = ride.telemetry
    t = np.asarray(tel.columns["t_s"], dtype=float)
    v = np.asarray(tel.columns["battery_voltage_v"], dtype=float)
    i = np.asarray(tel.columns["battery_current_a"], dtype=float)
    ok = np.isfinite(t) & np.isfinite(v) & np.isfinite(i)
    t, v, i = t[ok], v[ok], i[ok]
    if t.size < 10 or float(np.std(i)) < 1.0:
        return {"r_i_ohm": None, "r_i_ohm_se": None}
    q = np.concatenate(([0.0], np.cumsum(0.5 * (i[1:] + i[:-1]) * np.diff(t))))
    a = np.column_stack([np.ones_like(i), q, -i])
    coef, *_ = np.linalg.lstsq(a, v, rcond=None)
    resid = v - a @ coef
    n_eff = effective_samples(ride, np.interp(ride.inputs.t_s, t, resid)) if t.size > 8 else float(t.size)
    sigma2 = float(np.mean(resid**2))
    try:
        cov = np.linalg.inv(a.T @ a) * sigma2 * t.size / max(n_eff, 1.0)
        se = math.sqrt(cov[2, 2])
    except (np.linalg.LinAlgError, ValueError):
        se = math.nan
    return {"r_i_ohm": _finite(coef[2]), "r_i_ohm_se": _finite(se)}


def _start_utc(text: str | None) -> str | None:
    """ISO 8601 as given (normalised when it parses), None when absent."""
    from datetime import UTC, datetime

    if not text:
        return None
    try:
        dt = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except ValueError:
        return text.strip()
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return dt.astimezone(UTC).isoformat()


def empty_row(path: str | Path, digest: str | None, error: str) -> dict[str, Any]:
    """The row of a ride that could not be analysed: who it is (from its folder and name) and why."""
    p = Path(path)
    return {
        "path": str(p), "content_hash": digest, "analysis_version": ANALYSIS_VERSION,
        "vehicle_id": p.parent.name or None, "ride_id": p.name, "start_utc": None, "profile": None,
        "distance_m": None, "duration_s": None, "energy_wh": None, "energy_error_pct": None,
        "rmse_power_w": None, "top_effect": None, "top_effect_params": None, "significant": None,
        "crew_mass_kg": None, "ambient_temp_c": None, "error": error,
    }


def analyse_ride(path: str | Path, profile: str | None = None, digest: str | None = None) -> dict[str, Any]:
    """Everything `biro fleet` keeps of one ride, as a JSON-ready dict; a ride that fails gets its reason in
    `error` (never raises for bad input). `digest`: its content hash when the caller has it already."""
    started, cpu_started = time.perf_counter(), time.process_time()
    row = empty_row(path, digest, "")
    try:
        row["content_hash"] = digest or content_hash(path)
        tel = load_ride(path)
        prof = load_profile(profile or tel.vehicle or "biro")
        meta = tel.meta
        row["vehicle_id"] = (meta.get("vehicle_id") or "").strip() or row["vehicle_id"]
        row["ride_id"] = (meta.get("ride_id") or "").strip() or Path(path).name
        row["start_utc"] = _start_utc(meta.get("start_utc"))
        row["profile"] = prof.name
        model = Model(prof)
        ride = prepare_ride(tel, prof)
        d = diagnose(ride, model)
        row["distance_m"] = _finite(ride.distance[-1] - ride.distance[0])
        row["duration_s"] = _finite(ride.duration_s)
        row["energy_wh"] = _finite(ride.measured_energy_j / 3600.0)
        row["energy_error_pct"] = _finite(d.energy_error_pct)
        row["rmse_power_w"] = _finite(d.rmse_power_w)
        top = d.candidates[0] if d.candidates else None
        if top is not None:
            row["top_effect"] = top.effect
            row["top_effect_params"] = json.dumps({k: round(v, 6) for k, v in top.params.items()})
            row["significant"] = bool(top.significant)
        else:
            row["significant"] = False
        row["crew_mass_kg"] = _finite(tel.crew_mass_kg)
        if ride.inputs.ambient_temp_k is not None:
            row["ambient_temp_c"] = _finite(float(np.mean(ride.inputs.ambient_temp_k)) - ZERO_C_K)
        row.update(fit_power_parameters(model, ride))
        row.update(fit_internal_resistance(ride))
        row["notes"] = "; ".join(d.notes[:3]) or None
        row["error"] = None
    except BiroInputError as exc:
        row["error"] = printable(" ".join(str(exc).split()), 400)
    except OSError as exc:  # gone or unreadable between listing and reading
        row["error"] = printable(f"{path}: cannot read ({exc.strerror or exc})", 400)
    except Exception as exc:  # noqa: BLE001 - one damaged ride must not stop a fleet; it is listed with why
        row["error"] = printable(f"internal error: {type(exc).__name__}: {exc}", 400)
        row["internal_error"] = True
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["compute_s"] = round(time.perf_counter() - started, 4)  # wall time in the task
    row["cpu_s"] = round(time.process_time() - cpu_started, 4)  # CPU time of it (the machine may be shared)
    return row
