"""Paper Fig. 9 for our rides: the altitude profile of every source and of the fusion along distance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biro_core import plots
from biro_elevation.fusion import ElevationResult


def plot_profiles(
    columns: dict[str, np.ndarray],
    res: ElevationResult,
    dem=None,
    out_png: str | Path = "elevation.png",
    title: str = "",
    truth_altitude_m: np.ndarray | None = None,
    truth_slope: np.ndarray | None = None,
) -> Path:
    """Write a two-panel PNG: altitudes (m) and the fused slope (%) with ±1σ, against distance.

    The barometer is drawn with its *mean* fused offset removed (it measures differences only),
    so like the paper's BME280 curve it may sit a few metres off while keeping the shape.
    """
    d = np.asarray(res.distance_m) / 1000.0
    # a Figure with its own Agg canvas (biro_core.plots), never pyplot: no process-wide backend or figure list
    fig, (ax, bx) = plots.new_figure(10.0, 7.0, rows=2)
    bx.sharex(ax)
    ax.tick_params(labelbottom=False)
    fig.subplots_adjust(hspace=0.08)
    m = res.measurements
    if "gnss" in m:
        raw = np.asarray(m.get("gnss_all", m["gnss"]), float)
        refused = np.isfinite(raw) & ~np.isfinite(m["gnss"])
        ax.plot(d[refused], raw[refused], "x", ms=3, color="tab:red", alpha=0.5, label="GNSS (refused)")
        ax.plot(d, m["gnss"], ".", ms=2, color="tab:red", label="GNSS altitude")
    if "dem" in m:
        ax.plot(d, m["dem"], ".", ms=2, color="tab:green", label="DEM along GNSS track")
    if "profile" in m:
        f = np.isfinite(m["profile"])  # lines through the samples only (held rows are NaN)
        ax.plot(d[f], m["profile"][f], "-", lw=1, color="tab:purple", label="outside profile")
    if "barometer" in m and res.baro_offset_m is not None:
        off = float(np.nanmean(res.baro_offset_m))
        f = np.isfinite(m["barometer"])
        ax.plot(d[f], m["barometer"][f] - off, "-", lw=1, color="tab:blue", label="barometer (mean offset removed)")
    if truth_altitude_m is not None:
        ax.plot(d, truth_altitude_m, "--", lw=1, color="grey", label="truth")
    h, hs = np.asarray(res.altitude_m), np.asarray(res.altitude_std_m)
    ax.fill_between(d, h - 2 * hs, h + 2 * hs, color="k", alpha=0.15, lw=0, label="fusion ±2σ")
    ax.plot(d, h, "-", lw=1.5, color="k", label="fusion")
    finite = h[np.isfinite(h)]
    if finite.size:
        lo, hi = np.percentile(finite, [0, 100])
        pad = max(10.0, 0.15 * (hi - lo))
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_ylabel("altitude (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="best")
    ax.set_title(title or "elevation profile by source")
    s, ss = 100 * np.asarray(res.slope), 100 * np.asarray(res.slope_std)
    bx.fill_between(d, s - ss, s + ss, color="tab:orange", alpha=0.3, lw=0, label="±1σ")
    bx.plot(d, s, "-", lw=1, color="tab:orange", label="fused slope (uphill +)")
    if truth_slope is not None:
        bx.plot(d, 100 * np.asarray(truth_slope), "-", lw=0.6, color="k", alpha=0.7, label="truth")
    bx.set_ylabel("slope (%)")
    bx.set_xlabel("distance travelled (km)")
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8, loc="best")
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(plots.png_bytes(fig))
    return out
