"""Small numerical helpers shared by every module: integration weights, derivatives of measured signals."""

from __future__ import annotations

import numpy as np


def cumulative_trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """∫y dt from t[0] to each t[i] (same length as y, starting at 0)."""
    y = np.asarray(y, dtype=float)
    t = np.asarray(t, dtype=float)
    out = np.zeros_like(y)
    if y.size > 1:
        out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def integrate(y: np.ndarray, t: np.ndarray) -> float:
    """∫y dt over the whole record, trapezoidal; NaN samples count as 0 (callers report them)."""
    y = np.nan_to_num(np.asarray(y, dtype=float))
    t = np.asarray(t, dtype=float)
    if y.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def sample_weights(t: np.ndarray) -> np.ndarray:
    """Trapezoid weights w so that Σ w·y = ∫y dt; used to weigh irregularly sampled residuals."""
    t = np.asarray(t, dtype=float)
    w = np.zeros_like(t)
    if t.size > 1:
        dt = np.diff(t)
        w[:-1] += 0.5 * dt
        w[1:] += 0.5 * dt
    return w


def smooth_derivative(
    t: np.ndarray, y: np.ndarray, window_s: float = 2.0, order: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed signal and its time derivative (local polynomial fit over ±window/2, any sampling).

    A plain difference of a quantized, noisy CAN speed turns 0.01 km/h steps into large
    acceleration spikes; a local least-squares fit keeps the physics and drops the noise. A 4th
    order fit over 2 s was best on simulated rides with the Biro's sensor noise (power RMSE 36 W
    against 44 W for the best quadratic), because it keeps the corners of the acceleration.
    Returns (y_smooth, dy/dt).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = t.size
    if n < 3 or window_s <= 0:
        return y.copy(), np.gradient(y, t) if n > 1 else np.zeros_like(y)
    dt_med = float(np.median(np.diff(t))) if n > 1 else 1.0
    if not dt_med > 0.0:  # most samples share their time stamp: no rate can be told from them
        return y.copy(), np.full_like(y, np.nan)
    half = max(1, int(round(0.5 * window_s / max(dt_med, 1e-6))))
    if half < 2 and np.allclose(np.diff(t), dt_med, rtol=1e-3):
        return y.copy(), np.gradient(y, t)
    # regular sampling: Savitzky-Golay (a local polynomial of degree `order` over 2·half+1 samples);
    # irregular sampling is resampled to the median step first (below)
    from scipy.signal import savgol_filter

    regular = np.allclose(np.diff(t), dt_med, rtol=1e-3, atol=1e-6)
    if regular:
        win = 2 * half + 1
        if win > n:
            win = n if n % 2 == 1 else n - 1
        if win <= order:
            return y.copy(), np.gradient(y, t)
        ys = savgol_filter(y, win, order, mode="interp")
        dy = savgol_filter(y, win, order, deriv=1, delta=dt_med, mode="interp")
        return ys, dy
    # irregular sampling: resample to the median step, filter, interpolate back
    tr = np.arange(t[0], t[-1] + 0.5 * dt_med, dt_med)
    yr = np.interp(tr, t, y)
    ys_r, dy_r = smooth_derivative(tr, yr, window_s, order)
    return np.interp(t, tr, ys_r), np.interp(t, tr, dy_r)


def hold_last(t_src: np.ndarray, v_src: np.ndarray, t_out: np.ndarray, max_age: float,
              lookahead: float = 0.0) -> np.ndarray:
    """Sample-and-hold onto `t_out`: the latest value stamped at or before t_out + `lookahead`, NaN
    where there is none or it is older than `max_age` (same time unit throughout).

    Why one function: a decoded CAN log and a recorded bag are both a set of irregular streams put on
    one time grid, and they must hold a stale signal for the same time and drop it the same way.
    `lookahead` lets a frame stamped a little after a grid point (the same bus cycle) count for it.
    """
    t_out = np.asarray(t_out)
    out = np.full(t_out.shape, np.nan)
    if np.size(t_src) == 0:
        return out
    idx = np.searchsorted(t_src, t_out + lookahead, side="right") - 1
    ok = idx >= 0
    out[ok] = v_src[idx[ok]]
    age = np.where(ok, t_out - t_src[np.maximum(idx, 0)], np.inf)
    out[age > max_age] = np.nan
    return out
