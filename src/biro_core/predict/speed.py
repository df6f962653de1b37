"""The empirical speed-profile model: how fast this car is driven along a route, learned from past rides.

A route is cut into SEGMENT_M segments; each gets features a planner knows before the ride (speed
limit, slope, where on the route, how long the route is, time of day) and, in the history, the
target: the segment's mean speed including standing (segment length / time spent in it). The
algorithm families the paper compares (Tables 3–4) are scikit-learn's: KNN, gradient-boosted trees
(HistGradientBoosting, the XGBoost family) and a linear baseline.

Without history the speed is a stated assumption (FALLBACK_*), and the prediction says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from biro_core.route import _smoothed_slope
from biro_core.routefile import RouteFile, held_value

SEGMENT_M = 100.0
SLOPE_WINDOW_M = 60.0
FAMILIES = ("knn", "gbt", "linear")
FALLBACK_SPEED_MPS = 11.0  # ~40 km/h mean incl. stops: a town trip, when neither limits nor history say more
FALLBACK_LIMIT_SHARE = 0.75  # mean speed incl. stops as a share of the limit, without history
MIN_SEGMENT_SPEED_MPS = 1.0
SMOOTH_SEGMENTS = 5
FEATURES = ("speed_limit_mps", "has_limit", "slope", "frac", "from_start_km", "to_end_km", "route_km",
            "hour_sin", "hour_cos")


@dataclass
class Segments:
    """A route on SEGMENT_M segments: edges (m), features (n × len(FEATURES))."""

    edges: np.ndarray
    features: np.ndarray

    @property
    def centers(self) -> np.ndarray:
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.edges)


def route_slope(route: RouteFile, d: np.ndarray) -> np.ndarray:
    """Slope (rise/run, positive uphill) at d from the route's elevation; 0 without one.

    The smoothed profile is computed once per route (a plan asks for it a dozen times)."""
    cached = getattr(route, "_slope_cache", None)
    if cached is None:
        z = route.elevation()
        du, first = np.unique(route.distance_m, return_index=True)
        if z is None or du.size < 3:
            cached = (np.array([0.0, 1.0]), np.zeros(2))
        else:
            cached = (du, np.clip(_smoothed_slope(du, z[first], SLOPE_WINDOW_M), -0.3, 0.3))
        route._slope_cache = cached  # type: ignore[attr-defined]
    return np.interp(d, cached[0], cached[1])


def start_hour(route: RouteFile) -> float | None:
    start = route.start_utc
    return None if start is None else start.hour + start.minute / 60.0


def segments(route: RouteFile) -> Segments:
    """Cut the route into segments and compute each one's features."""
    length = route.length_m
    n = max(1, int(math.ceil(length / SEGMENT_M - 1e-9)))
    edges = np.linspace(0.0, length, n + 1)
    centers = 0.5 * (edges[1:] + edges[:-1])
    limit_col = route.column("speed_limit_mps")
    # no column: no limit known (has_limit 0), not a limit of 0 m/s, which the fallback would plan as a crawl
    limit = np.full(n, np.nan) if limit_col is None else held_value(centers, route.distance_m, limit_col)
    has = np.isfinite(limit).astype(float)
    limit = np.nan_to_num(limit)
    fine = np.linspace(0.0, length, max(2, int(length / 5.0) + 1))
    slope_f = route_slope(route, fine)
    seg_of = np.clip(np.searchsorted(edges, fine, side="right") - 1, 0, n - 1)
    slope = np.bincount(seg_of, slope_f, n) / np.maximum(np.bincount(seg_of, None, n), 1)
    hour = start_hour(route)
    hs, hc = (0.0, 0.0) if hour is None else (math.sin(2 * math.pi * hour / 24), math.cos(2 * math.pi * hour / 24))
    km = length / 1000.0
    x = np.column_stack([
        limit, has, slope, centers / length, np.minimum(centers / 1000.0, 3.0),
        np.minimum((length - centers) / 1000.0, 3.0), np.full(n, math.log1p(km)), np.full(n, hs), np.full(n, hc),
    ])
    return Segments(edges=edges, features=x)


def segment_speeds(edges: np.ndarray, t_s: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
    """Mean speed (standing included) of a driven ride in each segment: length / time from entering to leaving."""
    idx = np.clip(np.searchsorted(distance_m, edges, side="left"), 0, distance_m.size - 1)
    dt = np.diff(t_s[idx])
    return np.diff(edges) / np.maximum(dt, 1e-3)


def make_regressor(family: str):
    """A scikit-learn regressor of one family, with scaling where the family needs it."""
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    if family == "knn":
        from sklearn.neighbors import KNeighborsRegressor

        return make_pipeline(StandardScaler(), KNeighborsRegressor(n_neighbors=25))
    if family == "gbt":
        from sklearn.ensemble import HistGradientBoostingRegressor

        return HistGradientBoostingRegressor(max_iter=150, learning_rate=0.08, max_leaf_nodes=15,
                                             min_samples_leaf=30, random_state=0)
    if family == "linear":
        from sklearn.linear_model import Ridge

        return make_pipeline(StandardScaler(), Ridge(alpha=1.0))
    raise ValueError(f"unknown model family {family!r}: expected one of {', '.join(FAMILIES)}")


class SpeedModel:
    """Segment mean speed from route features. The pace (s/m) is what is learned and averaged: the time of a
    ride is the sum of its segments' paces × length, so a mean of paces keeps the time right where a mean of
    speeds (or log-speeds) over a stop and a cruise would make the ride too fast."""

    def __init__(self, family: str = "knn") -> None:
        self.family = family
        self.regressor = None
        self.columns: list[int] = []

    def fit(self, x: np.ndarray, speed: np.ndarray) -> SpeedModel:
        ok = np.isfinite(speed) & (speed > 0)
        x, y = x[ok], 1.0 / np.maximum(speed[ok], MIN_SEGMENT_SPEED_MPS)
        # features constant over the whole history (e.g. no speed limits anywhere) carry nothing
        self.columns = [j for j in range(x.shape[1]) if np.ptp(x[:, j]) > 1e-9]
        if y.size < 20 or not self.columns:
            self.regressor = None
            self.mean_pace = float(np.mean(y)) if y.size else 1.0 / FALLBACK_SPEED_MPS
            return self
        self.regressor = make_regressor(self.family).fit(x[:, self.columns], y)
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Segment speeds of one route (rows in route order), smoothed over SMOOTH_SEGMENTS: a model that
        remembers where one past ride happened to stop would make the planned drive stop-and-go there,
        and the calibration's drive factor assumes a smooth plan."""
        if self.regressor is None:
            return np.full(x.shape[0], 1.0 / self.mean_pace)
        pace = self.regressor.predict(x[:, self.columns])
        if pace.size > SMOOTH_SEGMENTS:
            kernel = np.ones(SMOOTH_SEGMENTS) / SMOOTH_SEGMENTS
            pad = SMOOTH_SEGMENTS // 2
            pace = np.convolve(np.pad(pace, pad, mode="edge"), kernel, mode="valid")[: x.shape[0]]
        return 1.0 / np.clip(pace, 1.0 / 80.0, 1.0 / MIN_SEGMENT_SPEED_MPS)


def fallback_speeds(seg: Segments, top_speed_mps: float) -> np.ndarray:
    """Without history: a share of the speed limit where the route gives one, else a town mean speed."""
    limit, has = seg.features[:, 0], seg.features[:, 1] > 0
    v = np.where(has, FALLBACK_LIMIT_SHARE * limit, FALLBACK_SPEED_MPS)
    return np.clip(v, MIN_SEGMENT_SPEED_MPS, top_speed_mps)
