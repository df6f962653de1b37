"""The online refinement fed sample by sample (what the predictor node wraps; no ROS inside).

`feed_ride` (behind `biro predict --ride`) sums a recorded ride into RESIDUAL_WINDOW_S windows with
trapezoid weights and applies them with `online.apply_window`. `LiveFeed` forms the same windows as
the samples come (each interval's weight split half to each end, as `numerics.sample_weights`), and
applies each one through the same `apply_window` once the next window starts. `estimate()` also counts
the window still open (when it holds half its length), on a copy of the filter's state, as `feed_ride`
counts a partial ride's last window. So a replay gives the CLI's checkpoints, up to the residual the
live model computes (the dynamics node's `/biro/energy`) against the offline one.

Its state (the filter, the open window, the ride's origin) is saved as JSON and restored only when
it is sane and belongs to this route, this profile and this history (`restore`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biro_core.errors import BiroInputError, printable
from biro_core.predict.hybrid import RESIDUAL_WINDOW_S, Estimate, Plan, Predictor
from biro_core.predict.online import SPEED_EVERY, FilterNoise, OnlineRefiner, apply_window, learned_load_w

ROAD_LOAD_EFFECTS = ("rolling", "aero", "road_load")  # their F·v is the road-load power (hybrid.ROAD_LOAD_FORCES)
MAX_STATE_AGE_S = 600.0
STATE_VERSION = 1
# what a sane filter state looks like: an extra load within ±20 kW, factors within (−1, +4)
STATE_BOUNDS = ((-20000.0, 20000.0), (-0.99, 4.0), (-0.99, 4.0))


@dataclass
class _Sample:
    t: float  # s since the ride's origin
    residual_w: float  # measured − modelled − learned load
    road_w: float
    d: float  # m since the ride's origin


class LiveFeed:
    """Push samples in time order (`push`); ask `estimate()` at any time."""

    def __init__(self, predictor: Predictor, plan: Plan, fingerprint: str = "", zero_at_first: bool = False,
                 noise: FilterNoise | None = None) -> None:
        """`zero_at_first`: count distance and energy from the first sample's (a new ride on counters that go
        on, e.g. a second replay in the same graph); else they are taken as counted from the ride's start.
        `noise`: the filter's (shared, so a runtime change reaches the next window); None = the defaults."""
        self.predictor, self.plan = predictor, plan
        self.zero_at_first = zero_at_first
        self.refiner = OnlineRefiner(predictor, plan, noise)
        self.fingerprint = fingerprint
        self.origin: tuple[float, float, float] | None = None  # bus time, distance, energy at zero
        self.prev: _Sample | None = None
        self.window = 0  # index of the open window
        self.sums = np.zeros(3)  # weight (s), Σ w·residual (J), Σ w·road power (J) of the open window
        self.edge_d: dict[int, float] = {0: 0.0}  # distance at the window edges (t = j·RESIDUAL_WINDOW_S)
        self.used_j = 0.0
        self.stamp_s = math.nan  # bus time of the newest sample
        self.rejected = 0  # samples refused (repeated or backwards stamp, not finite)

    # samples ---------------------------------------------------------------------------------------
    def push(self, t_s: float, residual_w: float, road_w: float, distance_m: float, used_j: float) -> bool:
        """One sample: bus time (s), measured − modelled battery power (W, positive drawn), road-load power
        F_road·v (W), the distance (m) and the measured battery energy (J) since the ride's start; False if
        refused."""
        if not all(math.isfinite(x) for x in (t_s, residual_w, road_w, distance_m)):
            self.rejected += 1
            return False
        if self.origin is None:
            # the time line starts here; distance and energy are the dynamics node's counters, which count from
            # the ride's start (and survive its restarts), so a first message lost to DDS matching costs nothing
            self.origin = ((t_s, distance_m, used_j if math.isfinite(used_j) else 0.0) if self.zero_at_first
                           else (t_s, 0.0, 0.0))
        t = t_s - self.origin[0]
        if self.prev is not None and t <= self.prev.t:
            self.rejected += 1
            return False
        s = _Sample(t, residual_w - float(learned_load_w(self.predictor, self.plan, t)), road_w,
                    max(0.0, distance_m - self.origin[1]))
        if self.prev is not None:
            p = self.prev
            half = 0.5 * (s.t - p.t)
            self.sums += half * np.array([1.0, p.residual_w, p.road_w])  # the right half of p's interval
            k = int(math.floor(s.t / RESIDUAL_WINDOW_S))
            for j in range(self.window + 1, k + 1):  # the edges passed between p and s
                te = j * RESIDUAL_WINDOW_S
                self.edge_d[j] = p.d + (s.d - p.d) * (te - p.t) / (s.t - p.t)
            while self.window < k:  # the open window is complete: into the filter
                self._apply(self.window, self.sums, self.edge_d[self.window + 1])
                self.window += 1
                self.sums = np.zeros(3)
            self.sums += half * np.array([1.0, s.residual_w, s.road_w])  # the left half of s's interval
        else:
            self.window = int(math.floor(s.t / RESIDUAL_WINDOW_S))
        self.prev = s
        self.stamp_s = t_s
        if math.isfinite(used_j):
            self.used_j = max(0.0, used_j - self.origin[2])
        for j in [j for j in self.edge_d if j < self.window - SPEED_EVERY]:
            del self.edge_d[j]  # only the last minute's edges are ever read
        return True

    def _apply(self, index: int, sums: np.ndarray, d_end: float) -> bool:
        start = self.edge_d.get(max(0, index + 1 - SPEED_EVERY), 0.0)
        return apply_window(self.refiner, index, float(sums[0]), float(sums[1]), float(sums[2]), start, d_end)

    # estimates -------------------------------------------------------------------------------------
    @property
    def t_now(self) -> float:
        return self.prev.t if self.prev is not None else 0.0

    @property
    def d_now(self) -> float:
        return self.prev.d if self.prev is not None else 0.0

    def estimate(self) -> Estimate:
        """The whole ride's energy now: the before-the-ride prediction until the first sample."""
        if self.prev is None:
            return self.plan.before
        kf = self.refiner.kf
        saved = (kf.x.copy(), kf.P.copy(), self.refiner.updates)
        try:  # the open window counts as feed_ride counts a partial ride's last one (its end clamped to now)
            self._apply(self.window, self.sums, self.d_now)
            return self.refiner.estimate(self.t_now, self.d_now, self.used_j)
        finally:
            kf.x, kf.P, self.refiner.updates = saved

    # persistence -----------------------------------------------------------------------------------
    def state(self) -> dict:
        kf = self.refiner.kf
        p = self.prev
        return {"version": STATE_VERSION, "fingerprint": self.fingerprint, "origin": self.origin,
                "stamp_s": self.stamp_s, "x": kf.x[:, 0].tolist(), "P": kf.P.tolist(),
                "updates": self.refiner.updates, "window": self.window, "sums": self.sums.tolist(),
                "edge_d": {str(k): v for k, v in self.edge_d.items()}, "used_j": self.used_j,
                "prev": None if p is None else [p.t, p.residual_w, p.road_w, p.d]}

    def save(self, path: str | Path) -> None:
        """Atomically write the state: a crash mid-write leaves the previous file."""
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.state()), encoding="utf-8")
        os.replace(tmp, path)

    def try_save(self, path: str | Path) -> str | None:
        """`save`, creating the folder; None when saved, else what went wrong (a full or read-only disk)."""
        try:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            self.save(path)
        except OSError as exc:
            return f"cannot save state to {printable(path, 200)}: {printable(exc.strerror or exc)}"
        return None

    def restore(self, path: str | Path, now_s: float | None = None, max_age_s: float = MAX_STATE_AGE_S) -> str:
        """Resume from a saved state if it is sane and ours; returns what was done (for /diagnostics)."""
        path = Path(path)
        if not path.exists():
            return "no saved state"
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            x = np.array(data["x"], dtype=float)
            cov = np.array(data["P"], dtype=float)
            origin = tuple(float(v) for v in data["origin"])
            stamp, window, updates = float(data["stamp_s"]), int(data["window"]), int(data["updates"])
            sums = np.array(data["sums"], dtype=float)
            edge_d = {int(k): float(v) for k, v in data["edge_d"].items()}
            prev = _Sample(*(float(v) for v in data["prev"]))
            used = float(data["used_j"])
        except (ValueError, TypeError, KeyError, IndexError) as exc:
            return f"saved state {printable(path, 200)} unreadable ({printable(exc, 120)}); starting fresh"
        problems = []
        if data.get("version") != STATE_VERSION or data.get("fingerprint") != self.fingerprint:
            problems.append("made for another route, profile or history")
        if x.shape != (3,) or cov.shape != (3, 3) or sums.shape != (3,) or len(origin) != 3:
            problems.append("wrong shapes")
        else:
            numbers = np.concatenate([x, cov.ravel(), sums, [stamp, used, prev.t, prev.d, *origin]])
            if not np.all(np.isfinite(numbers)):
                problems.append("values not finite")
            elif not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-9) or np.linalg.eigvalsh(cov).min() <= 0.0:
                problems.append("covariance not symmetric positive definite")
            elif any(not lo < v < hi for v, (lo, hi) in zip(x, STATE_BOUNDS, strict=True)):
                problems.append(f"states {np.round(x, 3).tolist()} outside their bounds")
            elif not (0.0 <= prev.d <= 1.5 * self.plan.route.length_m and used >= 0.0 and window >= 0):
                problems.append("distance or energy not plausible for this route")
        if not problems and now_s is not None:
            age = now_s - stamp
            if age <= 0:
                problems.append(f"it ends {-age:.0f} s after the first sample (another ride, or the clock went back)")
            elif age > max_age_s:
                problems.append(f"it is {age:.0f} s old (limit {max_age_s:.0f} s)")
        if problems:
            return "saved state rejected: " + "; ".join(problems)
        kf = self.refiner.kf
        kf.x, kf.P, self.refiner.updates = x.reshape(3, 1), cov, updates
        self.origin, self.stamp_s, self.window, self.sums = origin, stamp, window, sums  # type: ignore[assignment]
        self.edge_d, self.prev, self.used_j = edge_d, prev, used
        return (f"resumed from {printable(path, 200)}: {prev.d:.0f} m driven, {used / 3600:.1f} Wh used, "
                f"{updates} filter updates")


def road_power_w(effect_names: list[str], effect_power_w: list[float]) -> float:
    """The road-load power F_road·v (W) from an effect breakdown (the dynamics node's /biro/energy)."""
    return float(sum(p for n, p in zip(effect_names, effect_power_w, strict=False) if n in ROAD_LOAD_EFFECTS))


def history_paths(entries: list[str]) -> list[Path]:
    """Past rides from files and folders: a folder that is itself a ride (a rosbag2 bag: metadata.yaml or
    .mcap inside) counts once, any other folder gives the rides directly inside it (sorted); a missing
    entry is an input error naming it."""
    from biro_core.readers import find_reader

    def is_bag(p: Path) -> bool:
        return p.is_dir() and ((p / "metadata.yaml").is_file() or any(p.glob("*.mcap")))

    out: list[Path] = []
    for entry in entries:
        p = Path(entry).expanduser()
        if not p.exists():
            raise BiroInputError(f"history {printable(entry, 200)}: no such file or folder")
        if p.is_dir() and not is_bag(p):
            out.extend(c for c in sorted(p.iterdir()) if not c.name.startswith(".")
                       and (is_bag(c) or c.is_file() and find_reader(c) is not None))
        else:
            out.append(p)
    return out


def fingerprint(route_path: str | Path, profile: str, history: list[Path]) -> str:
    """What a saved state belongs to: the route's bytes, the profile name, the history's files (name, size)."""
    h = hashlib.sha256(Path(route_path).read_bytes())
    h.update(profile.encode())
    for p in history:
        try:
            h.update(f"{p.resolve()}:{p.stat().st_size}".encode())
        except OSError:
            h.update(str(p).encode())
    return h.hexdigest()[:16]


__all__ = ["LiveFeed", "road_power_w", "history_paths", "fingerprint", "ROAD_LOAD_EFFECTS"]
