"""Small matplotlib helpers shared by the HTML report and `biro breakdown` (Agg, no global state).

Figures are built on `matplotlib.figure.Figure` with an Agg canvas, never through `pyplot`, so a
report written from a node or a test does not touch the process-wide backend or leak figures.
Long rides are reduced before plotting (≤ `MAX_POINTS` per line) so a 1 h ride at 10 Hz is drawn
in well under a second and its PNGs stay small; the reduction is by bin means (a power trace keeps
its energy) and, for scatter clouds, by an even stride.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

MAX_POINTS = 2500  # per plotted line
MAX_SCATTER = 3000  # per scatter cloud
DPI = 80

COLORS = {
    "measured": "#1f3b73",
    "modeled": "#d9731a",
    "after": "#2a9d4a",
    "candidate": "#8e44ad",
    "residual": "#b03030",
    "bins": "#111111",
}


def new_figure(width_in: float = 11.0, height_in: float = 3.2, rows: int = 1, cols: int = 1) -> tuple[Figure, list]:
    """A figure with an Agg canvas and its axes as a flat list."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    # fixed margins (in inches, converted to fractions): constrained layout would double the draw time
    fig.subplots_adjust(
        left=0.75 / width_in,
        right=1 - 0.2 / width_in,
        bottom=0.55 / height_in,
        top=1 - 0.35 / height_in,
        wspace=0.28,
        hspace=0.45 * rows / max(rows, 1) + 0.1,
    )
    return fig, [ax for row in axes for ax in row]


def png_bytes(fig: Figure) -> bytes:
    """Render the figure as PNG (small: 80 dpi, no metadata)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def bin_mean_trace(x: np.ndarray, *ys: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, ...]:
    """Reduce (x, y...) to ≤ max_points by averaging consecutive samples (a line keeps its mean).

    x must be ordered (time or distance). Returns the reduced x and each reduced y."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n <= max_points:
        return (x, *(np.asarray(y, dtype=float) for y in ys))
    k = int(np.ceil(n / max_points))
    m = n // k * k
    out = [_block_mean(x, k, m)]
    for y in ys:
        out.append(_block_mean(np.asarray(y, dtype=float), k, m))
    return tuple(out)


def _block_mean(a: np.ndarray, k: int, m: int) -> np.ndarray:
    head = np.nanmean(a[:m].reshape(-1, k), axis=1)
    if m < a.size:
        head = np.append(head, np.nanmean(a[m:]))
    return head


def stride(n: int, max_points: int = MAX_SCATTER) -> np.ndarray:
    """Indices of an even subsample of n samples (all of them when n ≤ max_points)."""
    if n <= max_points:
        return np.arange(n)
    return np.linspace(0, n - 1, max_points).astype(int)


def binned_means(
    x: np.ndarray, y: np.ndarray, weights: np.ndarray | None = None, bins: int = 12, min_share: float = 0.005
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted mean of y in equal-width bins of x: (bin centres, means, time share per bin).

    Bins holding less than `min_share` of the weight are dropped (a mean of three samples says
    nothing); NaN in x or y is ignored."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    w = np.ones_like(x) if weights is None else np.asarray(weights, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(w)
    x, y, w = x[ok], y[ok], w[ok]
    if x.size == 0 or np.ptp(x) <= 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    edges = np.linspace(x.min(), x.max(), bins + 1)
    k = np.clip(np.digitize(x, edges) - 1, 0, bins - 1)
    ws = np.bincount(k, weights=w, minlength=bins)
    sy = np.bincount(k, weights=w * y, minlength=bins)
    share = ws / max(ws.sum(), 1e-12)
    keep = share >= min_share
    centres = 0.5 * (edges[:-1] + edges[1:])
    means = np.divide(sy, ws, out=np.full(bins, np.nan), where=ws > 0)
    return centres[keep], means[keep], share[keep]


def stacked_bars(ax, labels: Sequence[str], parts: dict[str, Sequence[float]], colors: dict[str, str] | None = None):
    """Bars of signed parts stacked per label: positives upwards from 0, negatives downwards."""
    pos = np.zeros(len(labels))
    neg = np.zeros(len(labels))
    xs = np.arange(len(labels))
    cmap = _palette(len(parts))
    for i, (name, vals) in enumerate(parts.items()):
        v = np.asarray(vals, dtype=float)
        base = np.where(v >= 0, pos, neg)
        ax.bar(xs, v, bottom=base, label=name, color=(colors or {}).get(name, cmap[i]), width=0.6)
        pos = pos + np.maximum(v, 0)
        neg = neg + np.minimum(v, 0)
    ax.set_xticks(xs, labels)
    ax.axhline(0.0, color="#444", lw=0.8)


def _palette(n: int) -> list:
    base = [
        "#4e79a7",
        "#f28e2b",
        "#59a14f",
        "#e15759",
        "#76b7b2",
        "#edc948",
        "#b07aa1",
        "#ff9da7",
        "#9c755f",
        "#bab0ac",
        "#1b9e77",
        "#7570b3",
        "#d95f02",
    ]
    return [base[i % len(base)] for i in range(n)]
