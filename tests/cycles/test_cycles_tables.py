"""The regulatory drive cycles shipped as package data, against the regulations' published figures.

Figures (duration, distance, top speed) as the regulations and their standard summaries give them:
WLTC class 1 (UN GTR No. 15): 1611 s, low 1 + medium 1 = 1022 s and 3.324 + 4.767 km, 11.43 km in
all, max 64.4 km/h. NEDC (UNECE R83): 4 x ECE-15 (195 s, 1.013 km) + EUDC (400 s, 6.955 km,
max 120 km/h) = 1180 s, 11.007 km. WMTC (UN GTR No. 2): parts of 600 s, 4.065 / 9.111 / 15.736 km,
max 60 / 94.9 / 125 km/h. UDDS (40 CFR 86 App. I): 1369 s, 7.45 mi = 11.99 km, max 56.7 mph.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from biro_core.cycles import CYCLE_NAMES, load_cycle

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "src" / "biro_core" / "data" / "cycles"
MPH = 1.609344 / 3.6  # m/s per mph


@pytest.fixture(autouse=True)
def _no_override(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("BIRO_CYCLES", raising=False)  # the shipped tables, whatever the caller's shell says


def _distance(name: str, t0: float = 0.0, t1: float = np.inf) -> float:
    c = load_cycle(name)
    keep = (c.t_s >= t0) & (c.t_s <= t1)
    return float(np.trapezoid(c.speed_mps[keep], c.t_s[keep]))


@pytest.mark.parametrize(("name", "duration_s", "distance_km", "vmax_kmh"), [
    ("wltc1", 1611.0, 11.43, 64.4),
    ("nedc", 1180.0, 11.007, 120.0),
    ("eudc", 400.0, 6.955, 120.0),
    ("wmtc", 1800.0, 4.065 + 9.111 + 15.736, 125.0),
    ("wmtc1", 600.0, 4.065, 60.0),
    ("udds", 1369.0, 7.45 * 1.609344, 56.7 * 3.6 * MPH),
])
def test_shipped_cycle_against_the_published_figures(name: str, duration_s: float, distance_km: float,
                                                      vmax_kmh: float) -> None:
    c = load_cycle(name)
    assert c.name == name and c.route is None and not c.notes
    assert c.duration_s == duration_s
    assert np.all(np.diff(c.t_s) == 1.0)  # 1 Hz, no holes
    assert c.distance_m / 1000.0 == pytest.approx(distance_km, rel=0.005)
    assert c.speed_mps.max() * 3.6 == pytest.approx(vmax_kmh, abs=0.5)
    assert c.speed_mps[0] == 0.0 and c.speed_mps[-1] == 0.0  # every cycle starts and ends at standstill


def test_cycle_parts_against_the_published_figures() -> None:
    # WLTC class 1: low 1 (0-589 s, 3.324 km) then medium 1 (589-1022 s, 4.767 km), then low 1 again
    assert _distance("wltc1", 0, 589) / 1000 == pytest.approx(3.324, rel=0.005)
    assert _distance("wltc1", 589, 1022) / 1000 == pytest.approx(4.767, rel=0.005)
    assert _distance("wltc1", 1022, 1611) == pytest.approx(_distance("wltc1", 0, 589), rel=1e-9)
    # WMTC parts 2 and 3
    assert _distance("wmtc", 600, 1200) / 1000 == pytest.approx(9.111, rel=0.005)
    assert _distance("wmtc", 1200, 1800) / 1000 == pytest.approx(15.736, rel=0.005)
    # NEDC: its urban part is ECE-15 four times (one source: the definition in cycles.py)
    nedc, ece = load_cycle("nedc"), load_cycle("ece15")
    for k in range(4):
        assert np.array_equal(nedc.speed_mps[k * 195 : k * 195 + 196], ece.speed_mps)
    assert np.array_equal(nedc.speed_mps[780:], load_cycle("eudc").speed_mps)


def test_every_shipped_table_names_its_regulation_and_source() -> None:
    files = sorted(SHIPPED.glob("*.csv"))
    assert [p.stem for p in files] == ["eudc", "udds", "wltc1", "wmtc"]
    for p in files:
        head = p.read_text(encoding="utf-8").splitlines()[:3]
        assert head[0].startswith("# ") and ("GTR" in head[0] or "R83" in head[0] or "CFR" in head[0]), p
        assert head[1].startswith("# source: github.com/") and ("Apache-2.0" in head[1] or "EUPL" in head[1]), p
        assert "scripts/convert_cycles.py" in head[2]
    assert set(CYCLE_NAMES) >= {"ece15", "nedc", "eudc", "wltc1", "wmtc", "wmtc1", "udds", "paper-route"}


def test_the_script_reproduces_the_shipped_tables(real_data: Callable[[str], Path], tmp_path: Path) -> None:
    src = real_data("drive_cycles")
    import runpy

    convert = runpy.run_path(str(ROOT / "scripts" / "convert_cycles.py"))["convert"]
    for p in convert(src, tmp_path):
        assert p.read_bytes() == (SHIPPED / p.name).read_bytes(), p.name
