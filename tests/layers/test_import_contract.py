"""The import contract (pyproject.toml [tool.importlinter]) holds on the tree, and breaks on a wrong import.

`make lint` / `make test` run `lint-imports`; these tests show that it is not a check that always
passes: a copy of src/ with one core module importing biro_bringup, or with a cycle put back between
the CAN codec and the receiver, fails it, and the message names the offending import.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _lint(cwd: Path, src: Path) -> subprocess.CompletedProcess:
    """lint-imports with `src` first on the path, so the copy is analysed, not the installed tree."""
    assert LINT_IMPORTS.exists(), "lint-imports missing: `make setup` installs the test extra (import-linter)"
    env = {**os.environ, "PYTHONPATH": str(src)}
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=120)


def _copy_tree(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / "src", tmp_path / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path / "src"


def _append_import(module: Path, line: str) -> None:
    text = module.read_text(encoding="utf-8")
    anchor = "from __future__ import annotations\n"
    assert anchor in text
    module.write_text(text.replace(anchor, anchor + "\n" + line + "\n", 1), encoding="utf-8")


def test_the_tree_keeps_the_contract() -> None:
    res = _lint(ROOT, ROOT / "src")
    assert res.returncode == 0, res.stdout + res.stderr
    assert " 0 broken" in res.stdout and "BROKEN" not in res.stdout


def test_a_core_module_importing_bringup_breaks_it(tmp_path: Path) -> None:
    src = _copy_tree(tmp_path)
    _append_import(src / "biro_core" / "atmosphere.py", "import biro_bringup  # noqa: F401")
    res = _lint(tmp_path, src)
    assert res.returncode != 0
    out = res.stdout
    assert "BROKEN" in out
    assert "biro_core is not allowed to import biro_bringup" in out
    assert "biro_core.atmosphere -> biro_bringup" in out
    print(out[out.index("Broken contracts"):])  # the failing run, for the record (pytest -s)


@pytest.mark.parametrize("importer, line, cycle", [
    ("biro_can_bridge/codec.py", "from biro_can_bridge import receiver  # noqa: F401", "biro_can_bridge"),
    ("biro_core/residuals.py", "from biro_core import diagnose  # noqa: F401", "biro_core"),
])
def test_a_cycle_inside_a_package_breaks_it(tmp_path: Path, importer: str, line: str, cycle: str) -> None:
    src = _copy_tree(tmp_path)
    _append_import(src / importer, line)
    res = _lint(tmp_path, src)
    assert res.returncode != 0
    assert f"No cycles are allowed in {cycle}" in res.stdout, res.stdout


@pytest.mark.parametrize("importer, line, message", [
    # a node reaching up into the launcher layer (its glue is biro_ros, below it)
    ("biro_dynamics/node.py", "import biro_bringup.launcher  # noqa: F401",
     "biro_dynamics is not allowed to import biro_bringup"),
    # two node packages are independent of each other
    ("biro_elevation/fusion.py", "import biro_can_bridge.codec  # noqa: F401",
     "biro_elevation is not allowed to import biro_can_bridge"),
    # the shared node glue sits below every node package
    ("biro_ros/params.py", "import biro_dynamics.pairing  # noqa: F401",
     "biro_ros is not allowed to import biro_dynamics"),
])
def test_an_upward_or_sideways_import_breaks_the_layers(tmp_path: Path, importer: str, line: str, message: str) -> None:
    src = _copy_tree(tmp_path)
    _append_import(src / importer, line)
    res = _lint(tmp_path, src)
    assert res.returncode != 0
    assert message in res.stdout, res.stdout
