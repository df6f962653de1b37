"""Where a ride is not one continuous recording: splices and gaps.

The diagnosis keeps them out of its worst stretches and the report marks them, because around
a seam the residual says nothing about the model: the acceleration (a 2 s fit of the speed) and
the slope are derived across the jump, and energy is integrated across the hole.

- **splice**: the importer joined two recordings, so the speed steps faster than a car can
  accelerate (`biro_core.importers.SPLICE_ACCEL_MPS2`). The importer writes the times in the
  metadata key `splices_t_s` (comma-separated t_s of the first sample after each step; contract
  §1 keeps unknown keys), so they travel with the CSV.
- **gap**: a step of t_s longer than GAP_MIN_S and GAP_FACTOR times the median step (a logger
  that stopped, rows dropped as unusable). Found from t_s in any ride; the importer also lists
  them in `gaps_t_s` ("start-end" pairs) for a reader of the file.
- **fill**: at least FILL_MIN_S over which speed, pack voltage and pack current all lie on
  straight lines, sample after sample, while the current moves by more than FILL_MIN_SPAN_A: a
  hole in the log filled by linear interpolation, not a measurement (TUM TripB02 39.3–199.2 s
  between its two splices; no other TUM trip has one longer than 10 s). Found from the columns in
  any ride; the importer lists them in `fills_t_s`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

SPLICES_KEY = "splices_t_s"
GAPS_KEY = "gaps_t_s"
FILLS_KEY = "fills_t_s"
GAP_MIN_S = 1.0  # a step of t_s at least this long ...
GAP_FACTOR = 5.0  # ... and this many times the median step is a gap
FILL_MIN_S = 20.0
FILL_MIN_SPAN_A = 1.0
# largest |second difference| per sample still "a straight line" (a few steps of the logs' rounding)
FILL_TOLERANCE = {"battery_current_a": 0.03, "battery_voltage_v": 0.03, "speed_mps": 0.01}
MARGIN_S = 5.0  # a window within this of a seam is not ranked among the worst stretches
STRETCH_S = 30.0  # length of a worst stretch
STRETCH_COUNT = 5


@dataclass(frozen=True)
class Seam:
    """One splice (t_start_s == t_end_s: the first sample after the jump) or gap (no samples
    strictly between t_start_s and t_end_s). Times are the ride's own t_s, seconds."""

    kind: str  # "splice" | "gap" | "fill"
    t_start_s: float
    t_end_s: float

    def as_dict(self) -> dict[str, float | str]:
        return {"kind": self.kind, "t_start_s": round(self.t_start_s, 1), "t_end_s": round(self.t_end_s, 1)}

    def __str__(self) -> str:
        if self.kind == "splice":
            return f"splice at t={self.t_start_s:.1f} s"
        gap = self.t_end_s - self.t_start_s
        if self.kind == "fill":
            return f"fill t={self.t_start_s:.1f}–{self.t_end_s:.1f} s ({gap:.1f} s on straight lines, interpolated)"
        return f"gap t={self.t_start_s:.1f}–{self.t_end_s:.1f} s ({gap:.1f} s without samples)"


def find_gaps(t_s: np.ndarray) -> list[Seam]:
    """The steps of t_s longer than GAP_MIN_S and GAP_FACTOR × the median step."""
    t = np.asarray(t_s, dtype=float)
    if t.size < 3:
        return []
    dt = np.diff(t)
    limit = max(GAP_MIN_S, GAP_FACTOR * float(np.median(dt)))
    return [Seam("gap", float(t[i]), float(t[i + 1])) for i in np.flatnonzero(dt > limit)]


def find_fills(columns: Mapping[str, np.ndarray]) -> list[Seam]:
    """Stretches of at least FILL_MIN_S where speed, voltage and current are all linear in the sample
    index (|second difference| within FILL_TOLERANCE) and the current changes by > FILL_MIN_SPAN_A."""
    if "t_s" not in columns or any(c not in columns for c in FILL_TOLERANCE):
        return []
    t = np.asarray(columns["t_s"], dtype=float)
    if t.size < 3:
        return []
    straight = np.ones(t.size - 2, dtype=bool)
    for name, tol in FILL_TOLERANCE.items():
        with np.errstate(invalid="ignore"):
            straight &= np.abs(np.diff(np.asarray(columns[name], dtype=float), 2)) <= tol
    edges = np.diff(np.concatenate(([0], straight.astype(np.int8), [0])))
    current = np.asarray(columns["battery_current_a"], dtype=float)
    out = []
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        # second differences a..b-1 straight: samples a..b+1 on one line
        if t[b + 1] - t[a] >= FILL_MIN_S and abs(current[b + 1] - current[a]) > FILL_MIN_SPAN_A:
            out.append(Seam("fill", float(t[a]), float(t[b + 1])))
    return out


def splices_from_meta(meta: Mapping[str, str]) -> list[Seam]:
    """The importer's splices (metadata `splices_t_s`); entries that are not numbers are ignored
    (the key is informational: a hand-edited header must not stop a diagnosis)."""
    out = []
    for part in str(meta.get(SPLICES_KEY, "")).split(","):
        try:
            value = float(part)
        except ValueError:
            continue
        if math.isfinite(value):
            out.append(Seam("splice", value, value))
    return out


def ride_seams(
    t_s: np.ndarray, meta: Mapping[str, str], columns: Mapping[str, np.ndarray] | None = None
) -> list[Seam]:
    """Splices (from the metadata), gaps (from t_s) and fills (from `columns`, the telemetry's), those
    within the time span of t_s, by time."""
    t = np.asarray(t_s, dtype=float)
    if t.size == 0:
        return []
    lo, hi = float(t[0]), float(t[-1])
    found = [s for s in splices_from_meta(meta) + find_fills(columns or {}) if s.t_end_s >= lo and s.t_start_s <= hi]
    found += find_gaps(t)
    return sorted(found, key=lambda s: (s.t_start_s, s.kind))


def near_seam(t_start: np.ndarray, t_end: np.ndarray, seams: Sequence[Seam], margin_s: float = MARGIN_S) -> np.ndarray:
    """For intervals [t_start, t_end]: True where one comes within margin_s of a seam."""
    a = np.asarray(t_start, dtype=float)
    b = np.asarray(t_end, dtype=float)
    out = np.zeros(a.shape, dtype=bool)
    for s in seams:
        out |= (a <= s.t_end_s + margin_s) & (b >= s.t_start_s - margin_s)
    return out


def worst_stretches(
    t_s: np.ndarray,
    weights: np.ndarray,
    residual: np.ndarray,
    seams: Sequence[Seam] = (),
    length_s: float = STRETCH_S,
    count: int = STRETCH_COUNT,
) -> list[dict[str, float]]:
    """The `count` windows of `length_s` (from the ride's start) with the largest |mean residual|,
    weighted by sample duration; windows within MARGIN_S of a seam are left out."""
    t = np.asarray(t_s, dtype=float)
    w = np.asarray(weights, dtype=float)
    r = np.asarray(residual, dtype=float)
    if t.size == 0:
        return []
    idx = np.floor((t - t[0]) / length_s).astype(int)
    nwin = int(idx.max()) + 1
    sums = np.bincount(idx, weights=w * r, minlength=nwin)
    wsum = np.bincount(idx, weights=w, minlength=nwin)
    mean = np.divide(sums, wsum, out=np.zeros(nwin), where=wsum > 0)
    start = t[0] + length_s * np.arange(nwin)
    usable = (wsum > 0) & ~near_seam(start, start + length_s, seams)
    order = [k for k in np.argsort(-np.abs(mean), kind="stable") if usable[k]][:count]
    return [
        {
            "t_start_s": round(float(start[k]), 1),
            "t_end_s": round(float(start[k] + length_s), 1),
            "mean_residual_w": round(float(mean[k]), 1),
        }
        for k in order
    ]
