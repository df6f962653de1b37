"""`biro predict --plot`: predicted against measured energy over the ride (the interval narrowing) and the
planned speed profile against the driven one (Agg figure, no pyplot: see biro_core.plots)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from biro_core.errors import BiroInputError, printable
from biro_core.plots import COLORS
from biro_core.predict.hybrid import Estimate, Plan


def plot_prediction(path: str | Path, plan: Plan, online: list[Estimate], measured_wh: float | None,
                    driven: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Energy estimates against the share of the route (left), planned speed along the route (right);
    `driven` = (distance m, speed m/s) of the ride when given."""
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2)
    ests = [plan.before, *online]
    f = np.array([e.fraction for e in ests])
    mid = np.array([e.energy_j for e in ests]) / 3600.0
    lo = np.array([e.p05_j for e in ests]) / 3600.0
    hi = np.array([e.p95_j for e in ests]) / 3600.0
    ax.fill_between(f * 100, lo, hi, color=COLORS["modeled"], alpha=0.25, label="p05–p95")
    ax.plot(f * 100, mid, "o-", color=COLORS["modeled"], label="predicted total")
    if measured_wh is not None:
        ax.axhline(measured_wh, color=COLORS["measured"], label="measured total")
    ax.set_xlabel("share of the route driven (%)")
    ax.set_ylabel("battery energy of the ride (Wh)")
    ax.legend(fontsize=8)
    d = plan.drive.distance / 1000.0
    bx.plot(d, plan.drive.speed * 3.6, color=COLORS["modeled"], label="planned (learned pace)")
    if driven is not None:
        bx.plot(driven[0] / 1000.0, driven[1] * 3.6, color=COLORS["measured"], lw=0.6, label="driven")
    bx.set_xlabel("distance (km)")
    bx.set_ylabel("speed (km/h)")
    bx.legend(fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(str(path), dpi=80)
    except OSError as exc:
        raise BiroInputError(f"cannot write {printable(path, 200)}: {printable(exc.strerror or exc)}") from None
