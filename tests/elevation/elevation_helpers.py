"""Helpers for the elevation tests: where the real data is, synthetic tile writers.

(Not named conftest.py: tests/conftest.py already owns that module name.)
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def real_data_dir() -> Path | None:
    """$BIRO_REAL_DATA, else ../shared/data relative to the project root, else None."""
    env = os.environ.get("BIRO_REAL_DATA")
    for cand in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "data"]:
        if cand.is_dir():
            return cand
    return None


def plane(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float) -> np.ndarray:
    """A tilted plane in degrees: bilinear interpolation reproduces it exactly."""
    return 300.0 + 400.0 * (lat - lat0) - 250.0 * (lon - lon0)


def write_hgt(
    folder: Path,
    lat0: int,
    lon0: int,
    n: int = 1201,
    zipped: bool = False,
    voids: list[tuple[slice, slice]] | None = None,
    grid: np.ndarray | None = None,
) -> Path:
    """An SRTM tile of the plane (rounded to int16 as SRTM is), optional void blocks."""
    if grid is None:
        i = np.arange(n)
        lat = lat0 + 1.0 - i / (n - 1)
        lon = lon0 + i / (n - 1)
        grid = np.rint(plane(lat[:, None], lon[None, :], 49.0, 11.0) * 1.0)
    g = grid.astype(">i2")
    for sl in voids or []:
        g[sl] = -32768
    name = f"N{lat0:02d}E{lon0:03d}.hgt"
    if zipped:
        p = folder / (name + ".zip")
        with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(name, g.tobytes())
    else:
        p = folder / name
        p.write_bytes(g.tobytes())
    return p
