"""The loads the route cannot show: cabin heating or cooling, the 12 V network, what the model misses.

Learned from the history as the *unseen power*: measured battery power minus the physics model's
power without any logged auxiliary load (W, positive = drawn). A cold car heats its cabin hardest in
the first minutes, so the basis is the ambient temperature's distance from a comfort band, alone and
decaying with the time since the start (time constant TAU_S):

    load = a0 + a1·c + a2·c·exp(−t/τ) + a3·h + a4·h·exp(−t/τ),  c = max(0, T_COLD − T)/10 K, h = max(0, T − T_HOT)/10 K

a small ridge regression (a physical form with five numbers; the trees and KNN are for the speed).
Without a temperature only a0 is learned.
"""

from __future__ import annotations

import numpy as np

from biro_core.numerics import integrate

TAU_S = 600.0
T_COLD_C = 16.0
T_HOT_C = 24.0
WINDOW_S = 60.0  # the unseen power is averaged over windows this long before it is learned
RIDGE = 1e-3


def basis(temp_c: np.ndarray | float | None, t_s: np.ndarray) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)
    if temp_c is None:
        temp = np.full(t.shape, np.nan)
    else:
        temp = np.broadcast_to(np.asarray(temp_c, dtype=float), t.shape)
    c = np.nan_to_num(np.maximum(0.0, T_COLD_C - temp) / 10.0)
    h = np.nan_to_num(np.maximum(0.0, temp - T_HOT_C) / 10.0)
    e = np.exp(-np.maximum(t, 0.0) / TAU_S)
    return np.column_stack([np.ones_like(t), c, c * e, h, h * e])


def windows(t_s: np.ndarray, values: np.ndarray, width_s: float = WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
    """(window mid-times, window means) of a signal over consecutive windows of `width_s` (time-weighted)."""
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if t.size < 2:
        return np.zeros(0), np.zeros(0)
    k = np.floor((t - t[0]) / width_s).astype(int)
    w = np.gradient(t)
    n = int(k[-1]) + 1
    sw = np.bincount(k, w, n)
    ok = sw > 0.5 * width_s  # a last, short window is left out
    mean = np.bincount(k, w * v, n)[ok] / sw[ok]
    mid = t[0] + (np.arange(n)[ok] + 0.5) * width_s
    return mid, mean


class LoadModel:
    """Unseen power against ambient temperature and time since the start."""

    def __init__(self) -> None:
        self.coef = np.zeros(5)

    def fit(self, temps: list[float | None], times: list[np.ndarray], loads: list[np.ndarray]) -> LoadModel:
        rows = [basis(temp, t) for temp, t in zip(temps, times, strict=True) if t.size]
        ys = [y for y, t in zip(loads, times, strict=True) if t.size]
        if not rows:
            return self
        a, y = np.vstack(rows), np.concatenate(ys)
        used = np.ptp(a, axis=0) > 1e-9
        used[0] = True
        reg = RIDGE * np.eye(int(used.sum())) * len(y)
        reg[0, 0] = 0.0
        aa = a[:, used]
        self.coef = np.zeros(5)
        self.coef[used] = np.linalg.solve(aa.T @ aa + reg, aa.T @ y)
        return self

    def power_w(self, temp_c: float | None, t_s: np.ndarray) -> np.ndarray:
        return basis(temp_c, t_s) @ self.coef

    def energy_j(self, temp_c: float | None, t0_s: float, t1_s: float) -> float:
        """∫ load dt from t0 to t1 (s since the start)."""
        if t1_s <= t0_s:
            return 0.0
        t = np.linspace(t0_s, t1_s, max(3, int((t1_s - t0_s) / 20.0) + 1))
        return integrate(self.power_w(temp_c, t), t)
