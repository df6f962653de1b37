"""run_node: a raising callback does not kill the node, finished/exit_code end it, close() runs,
a bad parameter is exit 2, SIGINT and SIGTERM stop a node process cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros


def _node_class():
    from rclpy.node import Node

    class Flaky(Node):
        closed = False

        def __init__(self, **kwargs) -> None:
            super().__init__("flaky", **kwargs)
            self.ticks = 0
            self.finished = False
            self.exit_code = 0
            self.create_timer(0.01, self._tick)

        def _tick(self) -> None:
            self.ticks += 1
            if self.ticks % 2:
                raise RuntimeError("every other tick fails")
            if self.ticks >= 10:
                self.finished, self.exit_code = True, 7

        def close(self) -> None:
            type(self).closed = True

    return Flaky


@pytest.mark.timeout(30)
def test_run_node_survives_callback_errors_and_ends_on_finished(no_thread_leak) -> None:
    from rclpy.context import Context

    from biro_ros.noderunner import run_node

    Flaky = _node_class()
    ctx = Context()
    t0 = time.monotonic()
    code = run_node(Flaky, [], context=ctx)
    assert code == 7 and Flaky.closed
    assert time.monotonic() - t0 < 10
    assert not ctx.ok()


@pytest.mark.timeout(30)
def test_bad_parameter_is_exit_2(no_thread_leak) -> None:
    from rclpy.context import Context

    from biro_bringup.testing_nodes import TestNode
    from biro_ros.noderunner import run_node

    assert run_node(TestNode, ["x", "--ros-args", "-p", "mode:=bogus"], context=Context()) == 2


@pytest.mark.timeout(60)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_node_process(tmp_path: Path, sig: signal.Signals) -> None:
    marker = tmp_path / "m"
    p = subprocess.Popen([sys.executable, "-m", "biro_bringup.testing_nodes", "--ros-args", "-p",
                          f"marker_dir:={marker}"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not list(marker.glob("*")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(marker.glob("*")), "node did not start"
    time.sleep(0.3)
    t0 = time.monotonic()
    os.kill(p.pid, sig)
    _, err = p.communicate(timeout=10)
    assert p.returncode == 0, err
    assert time.monotonic() - t0 < 3.0
    assert "Traceback" not in err and "RCLError" not in err, err


def _standby(tmp_path: Path, preload: list[str], **env: str) -> tuple[subprocess.Popen, Path, Path]:
    """A testing node started as a warm standby (BIRO_STANDBY=1) with a module list to preload."""
    from biro_ros.noderunner import PRELOAD_ENV, STANDBY_ENV, block_stop_signals

    marker, listing = tmp_path / "m", tmp_path / "node.modules"
    listing.write_text("\n".join(preload) + "\n")
    p = subprocess.Popen([sys.executable, "-m", "biro_bringup.testing_nodes", "--ros-args", "-p",
                          f"marker_dir:={marker}"],
                         env={**os.environ, STANDBY_ENV: "1", PRELOAD_ENV: str(listing), **env},
                         stdin=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=block_stop_signals)
    return p, marker, listing


def _stop_cleanly(p: subprocess.Popen) -> None:
    """SIGINT the node built from a standby and check it stopped cleanly: exit 0, no traceback."""
    os.kill(p.pid, signal.SIGINT)
    p.stdin.close()
    p.wait(timeout=10)
    err = p.stderr.read()
    assert p.returncode == 0, err
    assert "Traceback" not in err, err


def _loaded(pid: int, module_file: str) -> bool:
    return module_file in Path(f"/proc/{pid}/maps").read_text()


@pytest.mark.timeout(60)
def test_a_warm_standby_preloads_waits_and_becomes_the_node_on_go(tmp_path: Path) -> None:
    """Before "go" a standby has imported what its kind had loaded (here the decimal C extension, which
    the testing node itself never imports) but built no node (no marker); "go" makes it the node, and
    the node then lists its modules for the next standby, the preloaded one included."""
    p, marker, listing = _standby(tmp_path, ["_decimal", "no_such_module_anywhere"])
    try:
        deadline = time.monotonic() + 30
        while not _loaded(p.pid, "_decimal") and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _loaded(p.pid, "_decimal"), "the standby did not preload the listed module"
        time.sleep(0.5)
        assert not list(marker.glob("*")) and p.poll() is None  # waiting, no node built
        p.stdin.write("go\n")
        p.stdin.flush()
        while not list(marker.glob("*")) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert [m.suffix for m in marker.glob("*")] == [f".{p.pid}"], "go did not build the node"
        while "rclpy" not in listing.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        names = listing.read_text().split()
        assert "_decimal" in names and "rclpy" in names
        _stop_cleanly(p)
    finally:
        if p.poll() is None:
            p.kill()


@pytest.mark.timeout(90)
def test_a_standby_told_to_go_while_preloading_becomes_the_node_without_the_rest_of_its_list(
        tmp_path: Path) -> None:
    """A node killed again soon after a hand-over finds its next standby still importing: "go" must
    make it the node at once (its own imports load what it needs), not after the whole list. The list
    here is 20 modules taking 1 s each to import (a sleep: the same on a loaded machine); "go" comes
    once the second has started; the node must be built before the list's last module is imported,
    and the standby must import no module of the list after it."""
    pkg = tmp_path / "slowmods"
    pkg.mkdir()
    done = tmp_path / "imported"
    done.mkdir()
    names = [f"biro_slow_{k:02d}" for k in range(20)]
    for n in names:
        (pkg / f"{n}.py").write_text(f"import pathlib, time\npathlib.Path({str(done / n)!r}).touch()\n"
                                     "time.sleep(1.0)\n")
    p, marker, _listing = _standby(tmp_path, names, PYTHONPATH=os.pathsep.join(
        [str(pkg), *filter(None, [os.environ.get("PYTHONPATH")])]))
    try:
        deadline = time.monotonic() + 60
        while not (done / names[1]).exists() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.05)
        assert (done / names[1]).exists(), "the standby did not start preloading"
        p.stdin.write("go\n")
        p.stdin.flush()
        while not list(marker.glob("*")) and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.05)
        imported_when_built = sorted(x.name for x in done.iterdir())
        assert [m.suffix for m in marker.glob("*")] == [f".{p.pid}"], "go did not build the node"
        assert names[-1] not in imported_when_built, f"it preloaded the whole list first: {imported_when_built}"
        time.sleep(1.5)
        assert sorted(x.name for x in done.iterdir()) == imported_when_built, "it went on preloading as the node"
        _stop_cleanly(p)
    finally:
        if p.poll() is None:
            p.kill()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("how", ["eof", "sigterm"])
def test_a_standby_not_needed_exits_0_without_building_the_node(tmp_path: Path, how: str) -> None:
    p, marker, _listing = _standby(tmp_path, ["json"])
    try:
        time.sleep(1.0)  # typically still importing: an end at any moment is a clean one
        if how == "eof":
            p.stdin.close()
        else:
            os.kill(p.pid, signal.SIGTERM)
        p.wait(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
        p.stdin.close()
    err = p.stderr.read()
    assert p.returncode == 0, err
    assert not list(marker.glob("*")), "a standby told to end built the node"
    assert "Traceback" not in err, err
