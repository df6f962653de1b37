"""The reference as the controller sees it: speed over time, the band, the stops and the distance.

A cycle gives the target speed over time (m/s ≥ 0) and maybe a route (slope along the distance,
positive uphill). The eco mode may leave the speed by ±band wherever the cycle moves; where it stands
the car stands (a stop), at the distance the cycle has covered by then.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from biro_core.cycles import Cycle
from biro_core.numerics import cumulative_trapezoid

if TYPE_CHECKING:
    from biro_core.mpc.physics import MpcPhysics

KMH = 1.0 / 3.6
STOP_SPEED_MPS = 1e-3  # the cycle "stands" below this


@dataclass
class Reference:
    """The cycle on a fine time grid (speed, distance) and its route's slope along the distance."""

    cycle: Cycle
    band_mps: float = 3.0 * KMH
    grid_dt: float = 0.05

    def __post_init__(self) -> None:
        c = self.cycle
        self.t = np.arange(0.0, float(c.t_s[-1]) + 0.5 * self.grid_dt, self.grid_dt)
        self.v = np.interp(self.t, c.t_s, c.speed_mps)
        self.d = cumulative_trapezoid(self.v, self.t)
        self.t_end = float(self.t[-1])
        route = c.route
        if route is not None:
            self._route_d = np.asarray(route.distance_m, dtype=float)
            self._route_s = np.asarray(route.slope_at(self._route_d), dtype=float)
        else:
            self._route_d = None

    def speed(self, t: np.ndarray | float) -> np.ndarray:
        return np.interp(t, self.t, self.v)  # beyond the end: its last speed (a stop, or a cut cycle)

    def distance(self, t: np.ndarray | float) -> np.ndarray:
        """Distance covered by t; beyond the end at the last speed (as `speed`), so a cut cycle goes on."""
        return np.interp(t, self.t, self.d) + self.v[-1] * np.maximum(np.asarray(t, dtype=float) - self.t_end, 0.0)

    def slope(self, d: np.ndarray | float) -> np.ndarray:
        """Rise over run at travelled distance d (0 without a route)."""
        if self._route_d is None:
            return np.zeros_like(np.asarray(d, dtype=float))
        return np.interp(d, self._route_d, self._route_s)

    def standing(self, t: np.ndarray | float) -> np.ndarray:
        """True where the cycle stands (a stop, the start, the end)."""
        return self.speed(t) <= STOP_SPEED_MPS

    def band(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) speed bounds of the eco mode at times t: ±band while the cycle moves, 0 at a stop."""
        v = self.speed(t)
        stand = self.standing(t)
        lo = np.where(stand, 0.0, np.maximum(0.0, v - self.band_mps))
        hi = np.where(stand, 0.0, v + self.band_mps)
        return lo, hi

    def stops(self, min_s: float = 1.0) -> list[tuple[float, float, float]]:
        """The cycle's stops as (start, end, distance): stretches standing at least `min_s`, the first
        and last included (the start at 0 m, the end at the cycle's distance)."""
        stand = self.standing(self.t).astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], stand, [0]])))
        out = []
        for a, b in zip(edges[::2], edges[1::2]):
            t0, t1 = float(self.t[a]), float(self.t[b - 1])
            if t1 - t0 >= min_s or b == len(self.t):
                out.append((t0, t1, float(self.d[a])))
        return out


DISTANCE_TAU_S = 5.0  # tracking closes a distance gap to the reference in about this time
DISTANCE_CAP_MPS = 1.0  # and never asks for more than this above or below the cycle's speed for it


def tracked_speed(ref: Reference, t: np.ndarray, t0: float, d0: float) -> np.ndarray:
    """The speed a tracking controller aims at, at times t, for a car at distance d0 at t0: the reference's, plus
    the gap to the reference's distance closed in DISTANCE_TAU_S wherever it moves (where it stands, 0).

    Why: speed alone does not keep the distance. A plant the model does not know (+150 kg on the EUDC) follows
    the speed within 0.3 km/h RMSE and still drifts 1.8 m, so it stopped 1.8 m past the cycle's last stop."""
    v = ref.speed(t)
    gap = float(ref.distance(t0)) - d0  # positive: the car is behind
    fix = float(np.clip(gap / DISTANCE_TAU_S, -DISTANCE_CAP_MPS, DISTANCE_CAP_MPS))
    return np.where(v > STOP_SPEED_MPS, np.maximum(v + fix, 0.0), v)


def reachable(ref: Reference, physics: MpcPhysics) -> Reference:
    """The reference capped by what the model's car can reach at full drive (its distance with it).

    A cycle may ask for more than the car has (the Biro tops out at 45 km/h and 4 kW). Aiming at the
    impossible makes an optimal controller run ahead of the cycle before the stretch it cannot follow,
    and makes the eco band and distance infeasible. The limits come from the profile, the resistances
    from the model; braking is never the limit (the brakes have ~0.9 g)."""
    lim, v, dt = physics.limits, ref.v, ref.grid_dt
    out = np.empty_like(v)
    out[0] = min(v[0], lim.top_speed_mps)
    for k in range(1, v.size):
        prev = out[k - 1]
        slope = float(ref.slope(ref.d[k - 1]))
        push = lim.drive_force_available(prev) - float(physics.resist(prev, slope))
        out[k] = min(v[k], max(prev + dt / physics.eff_mass * push, 0.0), lim.top_speed_mps)
    capped = copy.copy(ref)
    capped.v = out
    capped.d = cumulative_trapezoid(out, ref.t)
    return capped
