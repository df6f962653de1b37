"""`biro --version` names the installed package; `biro effects` lists the catalog as the code and profiles define it."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

from biro_core import effects as catalog_module
from biro_core.cli import main

ROOT = Path(__file__).resolve().parents[2]
PROFILES = ROOT / "src" / "biro_core" / "profiles"


def test_version_is_the_packages(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    expected = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out.strip() == f"biro {expected}"


def test_version_from_the_real_process():
    cmd = [sys.executable, "-m", "biro_core.cli", "--version"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("biro ") and out.stderr == ""


def _json(capsys, *argv) -> dict:
    assert main(["effects", "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("profile", ["biro", "bmw_i3"])
def test_effects_json_is_the_catalog_and_the_profile(capsys, profile):
    data = _json(capsys, "--profile", profile)
    raw = yaml.safe_load((PROFILES / f"{profile}.yaml").read_text(encoding="utf-8"))
    assert data["default_model"] == raw["model"]
    assert [e["name"] for e in data["effects"]] == list(catalog_module.CATALOG)
    for e in data["effects"]:
        cls = catalog_module.CATALOG[e["name"]]
        assert e["in_default_model"] == (e["name"] in raw["model"])
        assert e["summary"] == cls.summary and e["summary"]
        assert [p["name"] for p in e["params"]] == [p.name for p in cls.params]
        for p, prm in zip(e["params"], cls.params):
            assert (p["unit"], p["default"], p["lower"], p["upper"], p["fit"]) == (
                prm.unit, prm.default, prm.lower, prm.upper, prm.fit)
            assert p["lower"] <= p["default"] <= p["upper"]
            given = (raw.get("effects") or {}).get(e["name"], {}) or {}
            assert p["profile_value"] == pytest.approx(float(given.get(p["name"], prm.default)))


def test_effects_text_lists_every_effect_and_parameter(capsys):
    assert main(["effects"]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    marked = {ln[2:].split(":")[0] for ln in lines if ln.startswith("* ")}
    assert marked == set(yaml.safe_load((PROFILES / "biro.yaml").read_text(encoding="utf-8"))["model"])
    for name, cls in catalog_module.CATALOG.items():
        head = next(i for i, ln in enumerate(lines) if ln[2:].startswith(f"{name}: "))
        block = lines[head + 1: next((i for i in range(head + 1, len(lines)) if not lines[i]), len(lines))]
        for prm in cls.params:
            row = next(ln for ln in block if ln.strip().startswith(prm.name + " "))
            assert prm.unit in row and f"[{prm.lower:g}, {prm.upper:g}]" in row


def test_effects_unknown_profile_is_one_line_exit_2(capsys):
    assert main(["effects", "--profile", "no-such-profile"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
