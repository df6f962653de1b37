"""scripts/setup.sh installs missing build tools with apt-get (checked with a fake apt-get)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _fake_bin(tmp: Path, keep: list[str]) -> Path:
    """A PATH with only the named real tools, plus an apt-get that records its arguments."""
    b = tmp / "bin"
    b.mkdir()
    for tool in keep:
        # python3 may be a pyenv shim needing pyenv on PATH: link the interpreter itself
        real = str(Path(sys.executable).resolve()) if tool == "python3" else shutil.which(tool)
        if real:
            (b / tool).symlink_to(real)
    apt = b / "apt-get"
    apt.write_text(f"#!/bin/sh\necho \"$@\" >> {tmp / 'apt.log'}\n")
    apt.chmod(0o755)
    return b


def test_missing_cmake_and_gxx_are_apt_installed(tmp_path: Path) -> None:
    fake = _fake_bin(tmp_path, ["python3", "dirname", "id", "make", "sh", "bash", "env"])
    env = {**os.environ, "PATH": str(fake), "SETUP_TOOLS_ONLY": "1", "VENV": str(tmp_path / "venv")}
    r = subprocess.run(["bash", str(ROOT / "scripts" / "setup.sh")], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    calls = (tmp_path / "apt.log").read_text().splitlines()
    assert calls[0].startswith("update")
    install = calls[1].split()
    assert install[:3] == ["install", "-y", "-q"] and {"cmake", "g++"} <= set(install)
    assert "make" not in install


def test_nothing_installed_when_tools_exist(tmp_path: Path) -> None:
    if not all(shutil.which(t) for t in ("cmake", "g++", "make")):
        import pytest

        pytest.skip("this machine lacks a build tool")
    fake = _fake_bin(tmp_path, ["python3", "dirname", "id", "make", "sh", "bash", "env", "cmake", "g++"])
    env = {**os.environ, "PATH": str(fake), "SETUP_TOOLS_ONLY": "1", "VENV": str(ROOT / ".venv")}
    r = subprocess.run(["bash", str(ROOT / "scripts" / "setup.sh")], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "apt.log").exists(), (tmp_path / "apt.log").read_text()
