"""The fleet report rendered by a real headless browser (Debian's chromium): what the operator sees.

Skips when /usr/bin/chromium is absent (`apt-get install -y chromium`; .ci/run installs it). Each
browser run is bounded to 60 s with its own throw-away profile, file:// only, no network."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from biro_fleet.demo import read_truth

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="/usr/bin/chromium is absent: `apt-get install -y chromium` to run the browser test"
)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp / "chromium-profile"
    profile.mkdir(exist_ok=True)
    return subprocess.run([str(CHROMIUM), *FLAGS, f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=60)


def test_report_in_a_browser_names_every_planted_fault_and_ranks_the_faulty_cars_first(
        analysed_fleet, tmp_path: Path) -> None:
    report = analysed_fleet.second.out_dir / "report.html"
    truth = read_truth(analysed_fleet.rides_dir)
    res = chromium(tmp_path, "--dump-dom", report.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    dom = res.stdout
    n = len(truth["faults"])
    summary = re.search(r'<p id="truth-summary"[^>]*>(.*?)</p>', dom, re.S).group(1)
    assert f"{n} of {n} planted faults found" in summary and "0 false flag(s)" in summary
    ranking = re.search(r'<table id="ranking-table">(.*?)</table>', dom, re.S).group(1)
    cars = re.findall(r"<tr[^>]*><td class=\"num\">\d+</td><td>(car-\d+)</td>", ranking)
    assert len(cars) == analysed_fleet.cars and set(cars[:n]) == set(truth["faults"])
    effects = re.search(r'<table id="effects-table">(.*?)</table>', dom, re.S).group(1)
    for car in truth["faults"]:
        assert car in effects
    shot = tmp_path / "shot.png"
    res = chromium(tmp_path, f"--screenshot={shot}", "--window-size=1200,2600", report.as_uri())
    assert res.returncode == 0 and shot.exists(), res.stderr[-2000:]
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)[:, :, :3]
    rgb = (img.reshape(-1, 3) * 255).astype(np.uint32)
    assert len(np.unique((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2])) > 50  # text, tables and the plots
    assert 0.02 < np.mean(np.any(img < 0.9, axis=2)) < 0.6
