"""Synthetic coast-down runs written from the physics, independently of `biro_core.coastdown`.

    J·m·dv/dt = −( m·g·C_r·cos α + ½·ρ·C_a·A·v_air·|v_air| + m·g·sin α ),  v_air = v + w·cos(β − ψ)

integrated here by a classical RK4 at 1 ms (no closed form, no code of the fit), then sampled and
given white speed noise. Numbers are the Biro's of contract §2 / paper 3.2 (369 kg + 80 kg crew,
J 1.07, A 1.3 m², g 9.81), stated again here on purpose: the test is the independent truth."""

from __future__ import annotations

import math

import numpy as np

from biro_core.telemetry import telemetry_from_columns

MASS = 369.0 + 80.0
J = 1.07
AREA = 1.3
G = 9.81
RHO = 1.2


def truth_run(v0: float, v_end: float, dt: float, c_a: float = 0.46, c_r: float = 0.032, *, heading_deg: float = 0.0,
              wind_mps: float = 0.0, wind_from_deg: float = 0.0, slope_of_x=None, max_s: float = 400.0):
    """Noise-free (t, v, x) sampled every dt from v0 until the speed falls to v_end (or max_s)."""
    h = 1e-3
    psi, beta = math.radians(heading_deg), math.radians(wind_from_deg)
    u = wind_mps * math.cos(beta - psi)

    def acc(v: float, x: float) -> float:
        s = 0.0 if slope_of_x is None else slope_of_x(x)
        al = math.atan(s)
        va = v + u
        f = MASS * G * c_r * math.cos(al) + 0.5 * RHO * c_a * AREA * va * abs(va) + MASS * G * math.sin(al)
        return -f / (J * MASS)

    every = int(round(dt / h))
    ts, vs, xs = [0.0], [v0], [0.0]
    v, x, k = v0, 0.0, 0
    while v > v_end and k * h < max_s:
        k1v, k1x = acc(v, x), v
        k2v, k2x = acc(v + 0.5 * h * k1v, x + 0.5 * h * k1x), v + 0.5 * h * k1v
        k3v, k3x = acc(v + 0.5 * h * k2v, x + 0.5 * h * k2x), v + 0.5 * h * k2v
        k4v, k4x = acc(v + h * k3v, x + h * k3x), v + h * k3v
        v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        k += 1
        if k % every == 0:
            ts.append(k * h)
            vs.append(v)
            xs.append(x)
    return np.array(ts), np.array(vs), np.array(xs)


def telemetry(t, v, *, heading_deg: float | None = None, elevation=None, current=None, accel_pedal=None,
              aux_power_w=None, motor_torque_nm=None, source: str = "run.csv"):
    """A telemetry ride of a coast-down: 48 V, the standstill draw of 1.5 A (plus what `current` adds)."""
    n = t.size
    cols = {"t_s": t, "speed_mps": np.maximum(v, 0.0), "battery_voltage_v": np.full(n, 48.0),
            "battery_current_a": np.full(n, 1.5) if current is None else current}
    if heading_deg is not None:
        cols["heading_deg"] = np.full(n, heading_deg % 360.0)
    if elevation is not None:
        cols["elevation_m"] = elevation
    if accel_pedal is not None:
        cols["accel_pedal"] = accel_pedal
    if aux_power_w is not None:
        cols["aux_power_w"] = aux_power_w
    if motor_torque_nm is not None:
        cols["motor_torque_nm"] = motor_torque_nm  # an extra column: kept by the reader, used by the coast-down
    return telemetry_from_columns(cols, {"vehicle": "biro", "crew_mass_kg": "80"}, source=source)
