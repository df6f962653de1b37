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
