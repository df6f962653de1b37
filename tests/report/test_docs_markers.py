"""The docs' generated parts: every marker pairs up and names a step of scripts/make_docs.py, and the
README's quick start is the contract's two commands (contract §0)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def make_docs():
    spec = importlib.util.spec_from_file_location("make_docs", ROOT / "scripts" / "make_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("rel", make_docs().DOC_FILES)
def test_markers_pair_up_and_name_a_step(rel: str) -> None:
    md = make_docs()
    text = (ROOT / rel).read_text(encoding="utf-8")
    begins = re.findall(r"<!-- docs:begin (\S+) -->", text)
    ends = re.findall(r"<!-- docs:end (\S+) -->", text)
    assert begins == ends, f"{rel}: begin/end markers do not pair up"
    opened = re.findall(r"<!--v:([\w.-]+)-->", text)
    assert len(opened) == text.count("<!--/v-->"), f"{rel}: a value marker is not closed"
    for name in begins + opened:
        assert name.split("-", 1)[0] in md.STEPS, f"{rel}: marker {name} belongs to no step of make_docs"
    assert not re.search(r"<!--v:[\w.-]+-->[^<\n]*\n", text), f"{rel}: a value runs over a line end"


def test_every_figure_the_docs_show_is_made_by_make_docs() -> None:
    """A picture under docs/img that no step writes would drift: each one a doc links is named in the script."""
    script = (ROOT / "scripts" / "make_docs.py").read_text(encoding="utf-8")
    linked = set()
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        linked |= set(re.findall(r"\]\(img/([\w.-]+\.png)\)", md.read_text(encoding="utf-8")))
    assert linked, "no figure linked at all"
    made_elsewhere = {"real-winter.png"}  # bench/study_real_data.py writes it; make_docs runs that
    for name in sorted(linked - made_elsewhere):
        written = f'"{name}"' in script
        assert written, f"{name}: no make_docs step writes it"
    study = (ROOT / "bench" / "study_real_data.py").read_text(encoding="utf-8")
    assert "real-winter.png" in study and "study_real_data.py" in script


def test_readme_quick_start_is_make_demo_and_make_test() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Quick start", 1)[1]
    block = re.search(r"```\n(.*?)```", section, re.S).group(1)
    commands = [line.split("#", 1)[0].strip() for line in block.splitlines() if line.strip()]
    assert commands == ["make demo", "make test"]
