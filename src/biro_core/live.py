"""The energy model run incrementally on live signals (what the dynamics node wraps; no ROS inside).

It computes, for each motor-rate sample, the same numbers as the offline evaluation of the recorded
ride (`biro_core.ride.prepare_ride` + `biro_core.diagnose.terminal_power`): acceleration by the same
local 4th-order fit over 2 s — so estimates come out one half-window (1 s) late — the same held
inputs (slope, heading, temperature, pressure, SOC), the same pipeline (`Model.point`), and
trapezoidal energy counters. State (SOC, energy counters, distance) can be saved and restored, so a
restarted node resumes instead of starting from zero; restored values are sanity-checked the way
openpilot's paramsd checks its learned values.
"""

from __future__ import annotations

import json
import math
import os
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from biro_core.atmosphere import air_density
from biro_core.effects import G, RideState
from biro_core.model import Model
from biro_core.ops import SCALAR
from biro_core.ride import SPEED_WINDOW_S

POLY_ORDER = 4  # as biro_core.numerics.smooth_derivative, called by prepare_ride
_BUFFER_START = 512  # samples of the array buffers at first (a 2 s window at 50 Hz is ~100)


@dataclass
class LiveSample:
    """One sample at the motor rate with the latest value of every slower signal (NaN = unknown)."""

    t: float  # s, bus time
    speed: float  # m/s ≥ 0
    voltage: float = math.nan  # V, battery terminal
    current: float = math.nan  # A, positive discharging
    soc: float = math.nan  # fraction, as the car reports it
    slope: float = 0.0  # rise/run, positive uphill
    slope_std: float = math.nan
    heading: float = math.nan  # rad, 0 = north, clockwise
    ambient_temp_k: float = math.nan
    pressure_pa: float = math.nan


@dataclass
class Estimate:
    t: float
    speed: float
    accel: float
    measured_power_w: float
    modeled_power_w: float
    measured_energy_j: float
    modeled_energy_j: float
    modeled_soc: float
    measured_soc: float
    distance_m: float
    over_demand: bool
    effect_power_w: dict[str, float]
    effect_energy_j: dict[str, float]
    grade_power_std_w: float  # the grade power's uncertainty from the slope's std

    @property
    def residual_power_w(self) -> float:
        return self.measured_power_w - self.modeled_power_w


@dataclass
class Counters:
    """What survives a restart."""

    t_last: float = math.nan
    modeled_soc: float = math.nan
    measured_energy_j: float = 0.0
    modeled_energy_j: float = 0.0
    distance_m: float = 0.0
    effect_energy_j: dict[str, float] = field(default_factory=dict)


class LiveEstimator:
    """Feed `push(sample)` in time order; it returns the estimates whose smoothing window is complete."""

    def __init__(self, model: Model, crew_mass_kg: float | None = None, soc0: float | None = None,
                 window_s: float = SPEED_WINDOW_S) -> None:
        self.model = model
        self.crew_mass_kg = model.profile.vehicle["crew_mass_kg"] if crew_mass_kg is None else crew_mass_kg
        self.battery = model.battery()
        self.window_s = window_s
        self.buf: deque[LiveSample] = deque()
        self._t: deque[float] = deque()  # times of buf, for the Python-level scans
        # times and speeds of buf in numpy arrays too ([_i0, _i1) of a buffer that is compacted when it
        # fills): the smoothing fit takes views of them instead of converting the deques at every sample
        self._tb = np.empty(_BUFFER_START)
        self._vb = np.empty(_BUFFER_START)
        self._i0 = self._i1 = 0
        self._coeff_cache: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] = {}
        self.counters = Counters(modeled_soc=math.nan if soc0 is None else soc0)
        self._prev: tuple[float, float, float, dict[str, float], float, float] | None = None
        self._started = False
        self._last_t = -math.inf
        self._rho_default = model.profile.vehicle["air_density_kg_m3"]
        self._state = RideState(speed=0.0, accel=0.0, slope=0.0)

    # ------------------------------------------------------------------------------------------
    def push(self, s: LiveSample) -> list[Estimate]:
        if self.buf and s.t <= self.buf[-1].t:
            return []  # a repeated or backwards stamp: the caller reports it; the sample is not used
        self.buf.append(s)
        self._t.append(s.t)
        self._append_array(s.t, s.speed)
        half = 0.5 * self.window_s
        eps = 1e-6
        out: list[Estimate] = []
        ts = self._t
        if ts[-1] - ts[0] < 2 * half - eps:
            return out
        if not self._started:
            # the leading samples come from the first full window (the offline filter's edge handling)
            self._started = True
            for k, tk in enumerate(ts):
                if tk + half > ts[-1] + eps:
                    break
                out.append(self._estimate(k, edge=tk < ts[0] + half - eps))
                self._last_t = tk
        else:
            for k, tk in enumerate(ts):
                if tk <= self._last_t:
                    continue
                if tk + half > ts[-1] + eps:
                    break  # its window is not complete yet
                out.append(self._estimate(k))
                self._last_t = tk
        while len(self.buf) > 1 and self.buf[0].t < self._last_t - half - eps:
            self.buf.popleft()
            self._t.popleft()
            self._i0 += 1
        return out

    def _append_array(self, t: float, v: float) -> None:
        """Append to the array buffers; when full, move the live part to the front (or grow)."""
        if self._i1 == self._tb.size:
            n = self._i1 - self._i0
            cap = self._tb.size if 2 * n <= self._tb.size else 2 * self._tb.size
            tb, vb = np.empty(cap), np.empty(cap)
            tb[:n], vb[:n] = self._tb[self._i0:self._i1], self._vb[self._i0:self._i1]
            self._tb, self._vb, self._i0, self._i1 = tb, vb, 0, n
        self._tb[self._i1] = t
        self._vb[self._i1] = v
        self._i1 += 1

    def _fit(self, k: int) -> tuple[float, float]:
        """Smoothed speed and acceleration at buffer index k: least-squares polynomial on the window.

        On regular sampling this is a dot product with Savitzky-Golay coefficients (the very filter
        the offline evaluation runs); on irregular sampling a polynomial fit on the actual times.
        The window is the samples with |t - t_k| <= half (+1 µs): t is increasing, so it is one
        slice, found by bisection and settled with that very test (50 times a second: no masks)."""
        t = self._tb[self._i0:self._i1]
        v = self._vb[self._i0:self._i1]
        lim = 0.5 * self.window_s + 1e-6
        tc = float(t[k])
        n = t.size
        lo = int(t.searchsorted(tc - lim))
        while lo > 0 and abs(float(t[lo - 1]) - tc) <= lim:
            lo -= 1
        while lo < k and not abs(float(t[lo]) - tc) <= lim:
            lo += 1
        hi = max(int(t.searchsorted(tc + lim, "right")), k + 1)
        while hi < n and abs(float(t[hi]) - tc) <= lim:
            hi += 1
        while hi > k + 1 and not abs(float(t[hi - 1]) - tc) <= lim:
            hi -= 1
        m = hi - lo
        if m <= POLY_ORDER:
            return float(v[k]), 0.0
        x = t[lo:hi] - tc
        dts = x[1:] - x[:-1]
        dt = float(np.add.reduce(dts)) / (m - 1)  # what dts.mean() computes, without its Python layers
        if m % 2 == 1 and lo + m // 2 == k and (np.abs(dts - dt) <= 1e-3 * dt).all():
            c0, c1 = self._coeffs(m, dt)
            w = v[lo:hi]
            return float(c0 @ w), float(c1 @ w)
        coef = np.polynomial.polynomial.polyfit(x, v[lo:hi], POLY_ORDER)
        return float(coef[0]), float(coef[1])

    def _coeffs(self, m: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        key = (m, round(dt, 6))  # µs: nanosecond jitter of the stamps must not defeat the cache
        if key not in self._coeff_cache:
            from scipy.signal import savgol_coeffs

            self._coeff_cache[key] = (savgol_coeffs(m, POLY_ORDER, use="dot"),
                                      savgol_coeffs(m, POLY_ORDER, deriv=1, delta=dt, use="dot"))
        return self._coeff_cache[key]

    def _estimate(self, k: int, edge: bool = False) -> Estimate:
        s = self.buf[k]
        if edge:
            # the first window, evaluated at sample k (savgol 'interp' mode offline: a polynomial fit
            # over the first full window, evaluated at each of its points)
            t = self._tb[self._i0:self._i1]
            v = self._vb[self._i0:self._i1]
            first = t <= t[0] + self.window_s + 1e-6
            t, v = t[first], v[first]
            coef = np.polynomial.polynomial.polyfit(t - t[0], v, POLY_ORDER)
            speed = float(np.polynomial.polynomial.polyval(s.t - t[0], coef))
            accel = float(np.polynomial.polynomial.polyval(s.t - t[0], np.polynomial.polynomial.polyder(coef)))
        else:
            speed, accel = self._fit(k)
        speed = max(speed, 0.0)
        c = self.counters
        if not math.isfinite(c.modeled_soc):
            c.modeled_soc = s.soc if math.isfinite(s.soc) else 0.8
        st = self._state
        st.speed, st.accel, st.slope = speed, accel, s.slope
        st.heading = s.heading if math.isfinite(s.heading) else None
        st.ambient_temp_k = s.ambient_temp_k if math.isfinite(s.ambient_temp_k) else None
        st.air_density = (float(air_density(s.pressure_pa, s.ambient_temp_k))
                          if math.isfinite(s.pressure_pa) and math.isfinite(s.ambient_temp_k) else self._rho_default)
        st.soc = s.soc if math.isfinite(s.soc) else c.modeled_soc
        pt = self.model.point(st, self.crew_mass_kg, SCALAR)
        modeled = float(pt.terminal_power)
        measured = s.voltage * s.current if math.isfinite(s.voltage) and math.isfinite(s.current) else math.nan
        bat = self.battery.solve_one(modeled, c.modeled_soc)
        effect_power = {n: float(p) for n, p in pt.power_by_effect(speed, bat.loss_w).items()}
        p_ideal = float(bat.ideal_power_w)
        grade_std = 0.0
        if "grade" in pt.forces and math.isfinite(s.slope_std):
            grade_std = float(pt.mass_kg) * G * s.slope_std * speed  # |d(m g sin α v)/dα| · σ
        if self._prev is not None:
            t0, p_meas0, p_mod0, eff0, v0, pid0 = self._prev
            dt = s.t - t0
            if dt > 0:
                if math.isfinite(measured) and math.isfinite(p_meas0):
                    c.measured_energy_j += 0.5 * (measured + p_meas0) * dt
                c.modeled_energy_j += 0.5 * (modeled + p_mod0) * dt
                c.distance_m += 0.5 * (speed + v0) * dt
                for n, p in effect_power.items():
                    c.effect_energy_j[n] = c.effect_energy_j.get(n, 0.0) + 0.5 * (p + eff0.get(n, p)) * dt
                c.modeled_soc -= 0.5 * (p_ideal + pid0) * dt / self.battery.energy_j
        c.t_last = s.t
        self._prev = (s.t, measured, modeled, effect_power, speed, p_ideal)
        return Estimate(
            t=s.t, speed=speed, accel=accel, measured_power_w=measured, modeled_power_w=modeled,
            measured_energy_j=c.measured_energy_j, modeled_energy_j=c.modeled_energy_j, modeled_soc=c.modeled_soc,
            measured_soc=s.soc, distance_m=c.distance_m, over_demand=bool(bat.over_demand),
            effect_power_w=effect_power, effect_energy_j=dict(c.effect_energy_j), grade_power_std_w=grade_std,
        )

    # persistence ------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Atomically write the counters (JSON): a crash mid-write leaves the previous file."""
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(asdict(self.counters)), encoding="utf-8")
        os.replace(tmp, path)

    def restore(self, path: str | Path, now_t: float | None = None, max_age_s: float = 600.0) -> str:
        """Resume from saved counters if they are sane; returns what was done (for /diagnostics)."""
        path = Path(path)
        if not path.exists():
            return "no saved state"
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            saved = Counters(**data)
        except (ValueError, TypeError) as exc:
            return f"saved state {path} unreadable ({exc}); starting fresh"
        problems = []
        if not (0.0 <= saved.modeled_soc <= 1.0):
            problems.append(f"SOC {saved.modeled_soc!r} outside 0..1")
        for name in ("measured_energy_j", "modeled_energy_j", "distance_m"):
            if not math.isfinite(getattr(saved, name)) or abs(getattr(saved, name)) > 1e10:
                problems.append(f"{name} {getattr(saved, name)!r} not plausible")
        if now_t is not None and math.isfinite(saved.t_last):
            age = now_t - saved.t_last
            if age < 0:
                problems.append(f"it ends {-age:.0f} s after the first sample (another ride, or the clock went back)")
            elif age > max_age_s:
                problems.append(f"it is {age:.0f} s old (limit {max_age_s:.0f} s)")
        if problems:
            return "saved state rejected: " + "; ".join(problems)
        self.counters = saved
        return (f"resumed from {path}: SOC {100 * saved.modeled_soc:.1f} %, "
                f"{saved.modeled_energy_j / 3600:.1f} Wh modeled")
