"""Route geometry along travelled distance, and the paper's test route recreated.

A `Route` maps travelled distance d [m] to elevation [m], heading [rad, 0 = north, clockwise]
and position (lat/lon, degrees). `slope_at(d)` is rise over run along the direction of travel,
**positive uphill**, taken from the elevation smoothed over a short window, because the
derivative of a raw profile (DEM steps, GNSS noise) is far noisier than the road.

The paper route (Hrbáč et al., paper §2.2, §3.1, Figs. 3, 7, 9) is rebuilt from what the paper
states: 2.44 km out and back from the FEI garage (49.8388478 N, 18.1391908 E), U-turn at 1220 m,
30 km/h zone, three traffic lights, nine pedestrian crossings, one speed bump, 19 m of total
climb, symmetric about 1220 m. What the paper does not give (the street layout, where each
light/crossing is, the exact profile) is a stated assumption, documented in docs/telemetry.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from biro_core.errors import BiroInputError
from biro_core.geo import from_local_m

SLOPE_WINDOW_M = 20.0  # elevation smoothing window for slope_at (full width)


class RoutePoint(NamedTuple):
    """Route state at travelled distance d (arrays or floats, like d)."""

    elevation_m: np.ndarray
    heading_rad: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray


@dataclass
class Route:
    """Geometry along travelled distance; all arrays the same length, distance increasing.

    heading_rad: 0 = north, clockwise, in [0, 2π). Interpolation goes through the unwrapped
    heading, so a turn across north does not sweep through south.
    """

    distance_m: np.ndarray
    elevation_m: np.ndarray
    heading_rad: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    name: str = ""
    slope_window_m: float = SLOPE_WINDOW_M
    _heading_unwrapped: np.ndarray = field(init=False, repr=False)
    _slope: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("distance_m", "elevation_m", "heading_rad", "lat_deg", "lon_deg"):
            arrays[name] = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
        n = arrays["distance_m"].size
        label = f"route {self.name!r}" if self.name else "route"
        for name, arr in arrays.items():
            if arr.size != n:
                raise BiroInputError(f"{label}: {name} has {arr.size} points, distance_m has {n}")
        if n < 2:
            raise BiroInputError(f"{label}: needs at least 2 points, has {n}")
        d = arrays["distance_m"]
        if not np.all(np.isfinite(d)) or np.any(np.diff(d) <= 0):
            k = int(np.flatnonzero(~(np.diff(d) > 0))[0]) + 1 if np.all(np.isfinite(d)) else 0
            raise BiroInputError(f"{label}: distance_m must be finite and increasing (point {k})")
        for name in ("elevation_m", "heading_rad"):
            if not np.all(np.isfinite(arrays[name])):
                raise BiroInputError(f"{label}: {name} has non-finite values")
        for name, arr in arrays.items():
            setattr(self, name, arr)
        self.heading_rad = np.mod(self.heading_rad, 2.0 * math.pi)
        self._heading_unwrapped = np.unwrap(self.heading_rad)
        self._slope = _smoothed_slope(d, self.elevation_m, self.slope_window_m)

    @property
    def length_m(self) -> float:
        return float(self.distance_m[-1] - self.distance_m[0])

    def at(self, d: float | np.ndarray) -> RoutePoint:
        """Elevation, heading, lat, lon at distance d, linearly interpolated; d clipped to the route."""
        dd = np.clip(np.asarray(d, dtype=np.float64), self.distance_m[0], self.distance_m[-1])
        x = self.distance_m
        heading = np.mod(np.interp(dd, x, self._heading_unwrapped), 2.0 * math.pi)
        return RoutePoint(
            np.interp(dd, x, self.elevation_m),
            heading,
            np.interp(dd, x, self.lat_deg),
            np.interp(dd, x, self.lon_deg),
        )

    def slope_at(self, d: float | np.ndarray) -> np.ndarray:
        """Rise over run along travel (positive uphill) at d, from the smoothed elevation."""
        dd = np.clip(np.asarray(d, dtype=np.float64), self.distance_m[0], self.distance_m[-1])
        return np.interp(dd, self.distance_m, self._slope)


def _smoothed_slope(d: np.ndarray, z: np.ndarray, window_m: float) -> np.ndarray:
    """d(elevation)/d(distance): least-squares line through the elevation within `window_m`.

    That is the derivative of the locally smoothed profile; unlike differencing, it averages
    out DEM steps and sensor noise, and unlike a plain moving average it stays exact for a
    constant grade and keeps smoothing at the ends (the window becomes one-sided there).
    Computed on a 1 m grid (or the route's finer spacing) with cumulative sums: O(n).
    """
    length = float(d[-1] - d[0])
    step = max(min(1.0, float(np.min(np.diff(d)))), length / 200_000.0)
    n = max(2, int(round(length / step)) + 1)
    grid = np.linspace(d[0], d[-1], n)
    step = float(grid[1] - grid[0])
    zg = np.interp(grid, d, z)
    zg = zg - zg.mean()  # smaller sums, less cancellation
    h = max(1, int(round(0.5 * window_m / step)))
    idx = np.arange(n)
    lo = np.maximum(idx - h, 0)
    hi = np.minimum(idx + h, n - 1)
    if hi[0] - lo[0] < 1:
        return np.interp(d, grid, np.gradient(zg, grid))
    k = idx.astype(np.float64)
    cz = np.concatenate(([0.0], np.cumsum(zg)))
    ckz = np.concatenate(([0.0], np.cumsum(k * zg)))
    m = (hi - lo + 1).astype(np.float64)
    s_k = 0.5 * (lo + hi) * m  # sum of indices lo..hi
    s_kk = (hi * (hi + 1) * (2 * hi + 1) - (lo - 1) * lo * (2 * lo - 1)) / 6.0
    s_z = cz[hi + 1] - cz[lo]
    s_kz = ckz[hi + 1] - ckz[lo]
    slope_g = (s_kz - s_k * s_z / m) / (s_kk - s_k * s_k / m) / step
    return np.interp(d, grid, slope_g)


def latlon_from_track(
    distance_m: np.ndarray, heading_rad: np.ndarray, lat0_deg: float, lon0_deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate heading along distance to lat/lon (local flat-earth approximation).

    North = d·cos ψ, east = d·sin ψ (ψ clockwise from north); good to millimetres over a few km.
    """
    dd = np.diff(distance_m)
    psi_mid = 0.5 * (heading_rad[1:] + heading_rad[:-1])
    north = np.concatenate(([0.0], np.cumsum(dd * np.cos(psi_mid))))
    east = np.concatenate(([0.0], np.cumsum(dd * np.sin(psi_mid))))
    return from_local_m(east, north, lat0_deg, lon0_deg)


def flat_route(length_m: float, heading_rad: float = 0.0, elevation_m: float = 0.0,
               lat0_deg: float = math.nan, lon0_deg: float = math.nan, name: str = "flat") -> Route:
    """A straight level road; lat/lon NaN unless a start is given."""
    d = np.array([0.0, max(float(length_m), 1.0)])
    psi = np.full(2, heading_rad)
    if math.isnan(lat0_deg) or math.isnan(lon0_deg):
        lat = lon = np.full(2, math.nan)
    else:
        lat, lon = latlon_from_track(d, psi, lat0_deg, lon0_deg)
    return Route(d, np.full(2, elevation_m), psi, lat, lon, name=name)


# ---------------------------------------------------------------------------------------------
# The paper's test route (paper §2.2, §3.1). Positions are travelled distance on the way out.

PAPER_START_LAT = 49.8388478
PAPER_START_LON = 18.1391908
PAPER_LENGTH_M = 2440.0
PAPER_UTURN_M = 1220.0
PAPER_START_ELEVATION_M = 250.0  # assumption: Ostrava-Poruba campus lies at ~245-260 m a.s.l.

# Outbound elevation changes (start, end, change in metres), joined by cosine blends so the
# slope is continuous. Sum of |change| = 19 m: the return reverses the outbound profile, so
# the outbound descents are the return's climbs and the total climb of the round trip is 19 m.
PAPER_ELEVATION_SEGMENTS: tuple[tuple[float, float, float], ...] = (
    (0.0, 60.0, 1.0),  # garage ramp up to street level
    (120.0, 420.0, 6.5),  # gentle climb along the campus road
    (480.0, 640.0, -2.5),  # dip to the first main street
    (700.0, 1000.0, 6.0),  # climb towards the U-turn area
    (1040.0, 1200.0, -3.0),  # down to the turning point
)

# Outbound headings: (distance where the turn is centred, new heading in degrees). Turns take
# ~16 m of road (a city corner). Start: leaving the garage to the east.
PAPER_START_HEADING_DEG = 90.0
PAPER_TURNS: tuple[tuple[float, float], ...] = (
    (60.0, 0.0),  # out of the garage yard, left onto the campus road (north)
    (440.0, 300.0),  # light 1 intersection: bear north-west
    (690.0, 20.0),  # light 2 intersection: right, north-north-east
    (1010.0, 75.0),  # light 3 intersection: right, east-north-east
)
PAPER_TURN_LENGTH_M = 16.0
PAPER_UTURN_LENGTH_M = 16.0


@dataclass(frozen=True)
class PaperEvents:
    """Where the paper route's speed-relevant features lie (outbound distance, m)."""

    traffic_lights_m: tuple[float, ...] = (440.0, 690.0, 1010.0)
    crossings_m: tuple[float, ...] = (150.0, 300.0, 470.0, 560.0, 720.0, 850.0, 960.0, 1080.0, 1160.0)
    speed_bump_m: float = 610.0
    garage_yard_m: float = 60.0  # driven at walking pace


PAPER_EVENTS = PaperEvents()


def _outbound_elevation(d: np.ndarray) -> np.ndarray:
    z = np.full_like(d, PAPER_START_ELEVATION_M)
    for a, b, dz in PAPER_ELEVATION_SEGMENTS:
        u = np.clip((d - a) / (b - a), 0.0, 1.0)
        z += dz * 0.5 * (1.0 - np.cos(math.pi * u))
    return z


def _outbound_heading_deg(d: np.ndarray) -> np.ndarray:
    """Unwrapped heading: each turn blends linearly to the new heading by the shortest way."""
    psi = np.full_like(d, PAPER_START_HEADING_DEG)
    current = PAPER_START_HEADING_DEG
    for centre, new in PAPER_TURNS:
        delta = (new - current + 180.0) % 360.0 - 180.0
        u = np.clip((d - (centre - PAPER_TURN_LENGTH_M / 2)) / PAPER_TURN_LENGTH_M, 0.0, 1.0)
        psi += delta * u
        current += delta
    return psi


def paper_route(step_m: float = 1.0) -> Route:
    """The paper's 2.44 km out-and-back test route on a `step_m` grid, symmetric about 1220 m.

    The return leg runs the outbound path backwards (same positions, heading + 180°), so its
    elevation at d equals the outbound elevation at 2440 − d and its slope is the negative.
    The U-turn turns the heading clockwise through 180° over ~16 m around 1220 m.
    """
    n = int(round(PAPER_LENGTH_M / step_m)) + 1
    d = np.linspace(0.0, PAPER_LENGTH_M, n)
    mirror = np.minimum(d, PAPER_LENGTH_M - d)  # outbound distance of the same road point
    elevation = _outbound_elevation(mirror)
    out_heading = _outbound_heading_deg(np.minimum(d, PAPER_UTURN_M))
    back_heading = _outbound_heading_deg(mirror) + 180.0
    # the U-turn: blend from the outbound heading (at 1220 − L/2) to the return heading
    u = np.clip((d - (PAPER_UTURN_M - PAPER_UTURN_LENGTH_M / 2)) / PAPER_UTURN_LENGTH_M, 0.0, 1.0)
    heading_deg = np.where(d <= PAPER_UTURN_M, out_heading, back_heading)
    # the U-turn: clockwise through 180° over PAPER_UTURN_LENGTH_M (the outbound heading is
    # constant there, so both ends of the blend meet the legs)
    h_end = float(_outbound_heading_deg(np.array([PAPER_UTURN_M]))[0])
    u = (d - (PAPER_UTURN_M - PAPER_UTURN_LENGTH_M / 2)) / PAPER_UTURN_LENGTH_M
    in_turn = (u > 0.0) & (u < 1.0)
    heading_deg = np.where(in_turn, h_end + 180.0 * u, heading_deg)
    heading = np.radians(heading_deg)
    # positions: integrate the outbound leg, then the return retraces it
    d_out = d[d <= PAPER_UTURN_M]
    lat_o, lon_o = latlon_from_track(
        d_out, np.radians(_outbound_heading_deg(d_out)), PAPER_START_LAT, PAPER_START_LON
    )
    lat = np.interp(mirror, d_out, lat_o)
    lon = np.interp(mirror, d_out, lon_o)
    return Route(d, elevation, heading, lat, lon, name="paper-route")


def total_climb_m(elevation_m: np.ndarray) -> float:
    """Sum of the elevation gains along a profile (m)."""
    dz = np.diff(np.asarray(elevation_m, dtype=np.float64))
    return float(np.sum(dz[dz > 0]))
