"""The report rendered by a real headless browser (Debian's chromium): the page a user sees.

Skips when /usr/bin/chromium is absent (install: `apt-get install -y chromium`). Each browser run
is bounded to 60 s and uses its own throw-away profile; nothing goes to the network (file:// only,
background networking, component updates and sync off)."""

from __future__ import annotations

import base64
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from biro_core.report import write_report

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="/usr/bin/chromium is absent: `apt-get install -y chromium` to run the browser test"
)
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp / "chromium-profile"
    profile.mkdir(exist_ok=True)
    return subprocess.run(
        [str(CHROMIUM), *FLAGS, f"--user-data-dir={profile}", *args], capture_output=True, text=True, timeout=60
    )


@pytest.fixture(scope="module")
def report(diag_added, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("browser") / "report.html"
    write_report(diag_added, path)
    return path


def test_dom_has_headline_candidates_and_png_images(report: Path, diag_added, tmp_path: Path) -> None:
    res = chromium(tmp_path, "--dump-dom", report.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    dom = res.stdout
    assert re.search(r'<h1 id="headline">Diagnosis of aux150\.csv</h1>', dom)
    assert 'id="headline-table"' in dom and "measured battery energy" in dom
    table = re.search(r'<table id="candidates">(.*?)</table>', dom, re.S)
    assert table, "no candidates table in the rendered DOM"
    assert table.group(1).count("<tr") == 1 + len(diag_added.candidates)  # header + one row each
    for c in diag_added.candidates:
        assert f"<b>{c.effect}</b>" in table.group(1)
    srcs = re.findall(r'<img[^>]*src="([^"]*)"', dom)
    assert len(srcs) == report.read_text().count("<img ")
    for src in srcs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"


def test_screenshot_is_not_blank(report: Path, tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    shot = tmp_path / "shot.png"
    res = chromium(tmp_path, f"--screenshot={shot}", "--window-size=1200,3000", report.as_uri())
    assert res.returncode == 0 and shot.exists(), res.stderr[-2000:]
    img = mpimg.imread(shot)[:, :, :3]
    assert img.shape[:2] == (3000, 1200)
    rgb = (img.reshape(-1, 3) * 255).astype(np.uint32)
    colours = np.unique((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2])
    assert len(colours) > 50  # text, tables and plots, not a single-colour page
    ink = np.mean(np.any(img < 0.9, axis=2))
    assert 0.02 < ink < 0.6  # some of the page is drawn on, and it is not an all-dark error page
