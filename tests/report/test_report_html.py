"""The HTML report: self-contained, showing the numbers the ride itself gives (not the code's own)."""

from __future__ import annotations

import base64
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from biro_core import plots
from biro_core.report import render_report, write_report
from biro_core.telemetry import read_telemetry

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class Page(HTMLParser):
    """Collects what the checks need: image sources, external references, tables by id, text."""

    def __init__(self) -> None:
        super().__init__()
        self.imgs: list[str] = []
        self.refs: list[str] = []
        self.ids: set[str] = set()
        self.scripts = 0
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        if tag == "script":
            self.scripts += 1
        for key in ("href", "src"):
            if key in a and tag != "img":
                self.refs.append(a[key])
        if tag == "link":
            self.refs.append(a.get("href", ""))

    def handle_data(self, data):
        self.text.append(data)


def parse(html: str) -> Page:
    p = Page()
    p.feed(html)
    return p


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG_MAGIC, "not a PNG"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def biro(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "biro_core.cli", *map(str, args)], capture_output=True, text=True, timeout=120
    )


def measured_energy_wh(csv: Path) -> float:
    """V·I integrated from the CSV itself (independent of the ride preparation)."""
    tel = read_telemetry(csv)
    c = tel.columns
    return float(np.trapezoid(c["battery_voltage_v"] * c["battery_current_a"], c["t_s"])) / 3600.0


def test_cli_report_is_self_contained_and_shows_the_hidden_load(
    hidden_aux_csv: Path, hidden_aux_w: float, tmp_path: Path
) -> None:
    out = tmp_path / "r.html"
    res = biro("diagnose", hidden_aux_csv, "--add", "aux_load", "--report", out)
    assert res.returncode == 0, res.stderr
    html = out.read_text(encoding="utf-8")
    page = parse(html)
    # one file: no scripts, no external references, every image an embedded PNG
    assert page.scripts == 0
    assert not page.refs, page.refs
    assert not re.search(r"https?://", html)
    assert len(page.imgs) >= 6
    for src in page.imgs:
        assert src.startswith("data:image/png;base64,")
        w, h = png_size(base64.b64decode(src.split(",", 1)[1], validate=True))
        assert w > 300 and h > 100
    for section in ("headline", "candidates", "energy-by-effect", "before-after", "residual", "notes"):
        assert section in page.ids
    text = re.sub(r"\s+", " ", "".join(page.text))
    # the headline's measured energy is the ride's own V·I integral
    e = measured_energy_wh(hidden_aux_csv)
    assert f"{e:.1f} Wh" in text
    # the fitted load is the one hidden in the virtual car (within 5 %), and it closes the energy gap
    added = re.search(r"<table id='added'>.*?</table>", html, re.S).group(0)
    m = re.search(r"power_w = ([0-9.]+) W", added)
    assert m and float(m.group(1)) == pytest.approx(hidden_aux_w, rel=0.05)
    before_after = re.search(r"([+-][0-9.]+) % → ([+-][0-9.]+) %", added)
    assert before_after
    assert float(before_after.group(1)) < -5.0  # the default model misses ~150 W of ~1.2 kW mean
    assert abs(float(before_after.group(2))) < 1.0


def test_report_without_add_names_the_missing_effect(diag_plain, tmp_path: Path) -> None:
    out = tmp_path / "plain.html"
    write_report(diag_plain, out)
    page = parse(out.read_text(encoding="utf-8"))
    assert "before-after" not in page.ids  # nothing was added
    text = re.sub(r"\s+", " ", "".join(page.text))
    assert "Missing effect: aux_load" in text
    # the candidates table lists every candidate the diagnosis ranked, best (aux_load) first
    rows = re.findall(r"<tr class='[a-z]*'><td class='num'>(\d+)</td><td><b>([a-z_]+)</b>", out.read_text())
    assert [r[1] for r in rows] == [c.effect for c in diag_plain.candidates]
    assert rows[0][1] == "aux_load"
    # the closed sum: its parts add up to its total, and the total is the headline's modeled energy
    html = out.read_text()
    table = re.search(r"<table id='closed-sum'>.*?</table>", html, re.S).group(0)
    parts = [float(x) for x in re.findall(r"<td class='num'>(-?[0-9.]+) Wh</td><td class='num'>", table)]
    total = float(re.search(r"= battery, terminals \(V·I\)</th><th class='num'>([0-9.]+) Wh", table).group(1))
    assert sum(parts) == pytest.approx(total, abs=0.01 * len(parts))
    modeled = float(re.search(r"modeled battery energy</th><td class='num'>([0-9.]+) Wh", html).group(1))
    assert total == pytest.approx(modeled, abs=0.1)


def test_missing_inputs_are_skipped_and_said(hidden_aux_csv: Path, tmp_path: Path) -> None:
    """A ride with only the required columns: no slope, SOC, temperature or heading plots, each said."""
    lines = hidden_aux_csv.read_text().splitlines()
    meta = [s for s in lines if s.startswith("#")]
    header = lines[len(meta)].split(",")
    keep = [header.index(c) for c in ("t_s", "speed_mps", "battery_voltage_v", "battery_current_a")]
    body = [",".join(row.split(",")[k] for k in keep) for row in lines[len(meta) + 1 :]]
    body[100] = "12.3,abc,48.0,3.0"  # a garbled row: reported with its line, the rest kept
    bare = tmp_path / "bare.csv"
    bare.write_text("\n".join(meta + [",".join(header[k] for k in keep)] + body) + "\n")
    out = tmp_path / "bare.html"
    res = biro("diagnose", bare, "--report", out)
    assert res.returncode == 0, res.stderr
    html = out.read_text(encoding="utf-8")
    text = re.sub(r"\s+", " ", "".join(parse(html).text))
    for said in (
        "slope (",
        "SOC (no soc_pct column)",
        "ambient temperature (no ambient_temp_c column)",
        "heading (no heading_deg column or GNSS track)",
    ):
        assert said in text, said
    assert "no ambient_temp_c" in text  # the ride's own note
    assert f"line {len(meta) + 1 + 101}" in text  # the garbled row, by its line number in the file
    assert "1 rows were reported and skipped" in text


def test_an_hour_at_10_hz_gives_a_report_under_2_mb(hidden_aux_csv: Path, diag_plain) -> None:
    """The paper-route ride laid end to end 7× (≈ 1 h, 35,000 samples at 10 Hz): figures are drawn
    from bin means, so the file stays under 2 MB. The candidates are the short ride's (the table's
    size does not depend on the ride's length); everything plotted is the long ride's."""
    from biro_core.diagnose import Diagnosis, failures, terminal_power
    from biro_core.model import Model
    from biro_core.ride import prepare_ride
    from biro_core.telemetry import telemetry_from_columns

    tel = read_telemetry(hidden_aux_csv)
    cols = {}
    period = float(tel.columns["t_s"][-1]) + 0.1
    for name, col in tel.columns.items():
        reps = [col + k * period if name == "t_s" else col for k in range(7)]
        cols[name] = np.concatenate(reps)
    long = telemetry_from_columns(cols, tel.meta, source="hour.csv")
    model = Model("biro")
    ride = prepare_ride(long, model.profile)
    assert ride.duration_s > 3500 and ride.inputs.t_s.size > 35_000
    power = terminal_power(model, ride.inputs)
    d = Diagnosis(
        model, ride, power, 0.0, 0.0, diag_plain.candidates, [], power, 100.0, ride.notes, failures(ride, power)
    )
    html = render_report(d)
    assert len(html.encode()) < 2_000_000
    imgs = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", html)
    assert len(imgs) >= 5
    assert all(png_size(base64.b64decode(b))[0] > 300 for b in imgs)


def test_bin_mean_trace_keeps_the_energy() -> None:
    t = np.arange(36_000) * 0.1
    p = 1000.0 + 800.0 * np.sin(t / 7.0) + 50.0 * np.sign(np.sin(t * 3.1))
    x, y = plots.bin_mean_trace(t, p)
    assert x.size <= plots.MAX_POINTS + 1
    assert np.mean(y) == pytest.approx(np.mean(p), rel=1e-9)  # 36,000 divides into equal bins
    # the reduced trace still follows the slow signal (bins of 1.5 s against a 44 s period)
    assert np.max(np.abs(y - (1000.0 + 800.0 * np.sin(x / 7.0)))) < 60.0


def test_binned_means_recover_a_known_line() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(0.0, 12.0, 20_000)
    y = 3.0 * x - 5.0 + rng.normal(0.0, 2.0, x.size)
    c, m, share = plots.binned_means(x, y, bins=12)
    assert c.size == 12 and share.sum() == pytest.approx(1.0)
    assert np.max(np.abs(m - (3.0 * c - 5.0))) < 0.2


def test_unwritable_report_path_exits_2_with_one_line(hidden_aux_csv: Path, tmp_path: Path) -> None:
    res = biro("diagnose", hidden_aux_csv, "--report", tmp_path / "no" / "such" / "r.html")
    assert res.returncode == 2
    assert "--report" in res.stderr and "does not exist" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_a_short_standing_ride_still_gives_a_report(hidden_aux_csv: Path, tmp_path: Path) -> None:
    """150 s with the speed logged as 0 throughout: no distance, no slope; the report still renders,
    says why, and its measured energy is still the file's own V·I integral."""
    lines = hidden_aux_csv.read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if not s.startswith("#"))
    header = lines[k].split(",")
    iv = header.index("speed_mps")
    rows = []
    for row in lines[k + 1 : k + 1 + 1500]:
        c = row.split(",")
        c[iv] = "0.000"
        rows.append(",".join(c))
    parked = tmp_path / "parked.csv"
    parked.write_text("\n".join(lines[: k + 1] + rows) + "\n")
    out = tmp_path / "parked.html"
    res = biro("diagnose", parked, "--report", out)
    assert res.returncode == 0, res.stderr
    text = re.sub(r"\s+", " ", "".join(parse(out.read_text(encoding="utf-8")).text))
    assert "too short to tell effects apart" in text
    assert re.search(r"consumption, measured\s*n/a", text)
    assert f"{measured_energy_wh(parked):.1f} Wh" in text
    assert "grade cannot be judged" in text


def test_text_from_the_ride_is_escaped(diag_plain) -> None:
    """A ride's file name and notes are data, not markup: they cannot inject a script."""
    import copy

    d = copy.copy(diag_plain)
    d.ride = copy.copy(diag_plain.ride)
    d.ride.telemetry = copy.copy(diag_plain.ride.telemetry)
    d.ride.telemetry.source = "<script>alert(1)</script>.csv"
    d.notes = [*diag_plain.notes, "a note with <b>markup</b> & an ampersand"]
    html = render_report(d)
    assert "<script" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;.csv" in html
    assert "a note with &lt;b&gt;markup&lt;/b&gt; &amp; an ampersand" in html
