"""The report of a real ride: a TUM BMW i3 trip (CC BY 4.0, Steinstraeter et al., TUM 2020).

Reads ../shared/data beside the project root or $BIRO_REAL_DATA; skips naming the variable when
neither exists. The measured energy the report shows is checked against the raw file itself,
parsed here independently of `biro import` (';'-separated, latin-1, current negative = discharge).
"""

from __future__ import annotations

import gzip
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

TRIP = "TripA04.csv.gz"  # the smallest summer trip


def real_data() -> Path | None:
    env = os.environ.get("BIRO_REAL_DATA")
    if env and Path(env).is_dir():
        return Path(env)
    p = Path(__file__).resolve().parents[2].parent / "shared" / "data"
    return p if p.is_dir() else None


@pytest.fixture(scope="module")
def trip() -> Path:
    root = real_data()
    if root is None or not (root / "bmw_i3_tum" / TRIP).exists():
        pytest.skip("real data not found: set BIRO_REAL_DATA to the shared data folder (needs bmw_i3_tum/)")
    return root / "bmw_i3_tum" / TRIP


def raw_energy_wh(path: Path) -> float:
    text = gzip.open(path, "rb").read().decode("latin-1")
    header = text.splitlines()[0].split(";")
    cols = {name.split("[")[0].strip(): i for i, name in enumerate(header)}
    data = np.genfromtxt(io.StringIO(text), delimiter=";", skip_header=1)
    t = data[:, cols["Time"]]
    p = data[:, cols["Battery Voltage"]] * -data[:, cols["Battery Current"]]  # the log: negative = discharge
    return float(np.trapezoid(p, t)) / 3600.0


def biro(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "biro_core.cli", *map(str, args)], capture_output=True, text=True, timeout=300
    )


@pytest.mark.realdata
def test_report_of_a_real_bmw_i3_trip(trip: Path, tmp_path: Path) -> None:
    csv, html = tmp_path / "a04.csv", tmp_path / "a04.html"
    res = biro("import", trip, "--preset", "tum-bmw-i3", "--csv", csv)
    assert res.returncode == 0, res.stderr
    res = biro("diagnose", csv, "--report", html)
    assert res.returncode == 0, res.stderr
    page = html.read_text(encoding="utf-8")
    assert len(page.encode()) < 2_000_000
    assert "<script" not in page and not re.search(r"https?://", page)
    imgs = re.findall(r"src='data:image/png;base64,", page)
    assert len(imgs) >= 5
    m = re.search(r"measured battery energy</th><td class='num'>([0-9.]+) Wh", page)
    assert m, "no measured energy in the headline"
    assert float(m.group(1)) == pytest.approx(raw_energy_wh(trip), rel=0.005)
    assert "id='candidates'" in page
