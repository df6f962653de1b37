"""Startup is safe against a signal at any moment (issue 13 item 7).

A node process is started the way the launcher starts it (stop signals blocked until run_node
handles them: noderunner.block_stop_signals) and gets SIGINT at several moments of its start-up,
from "at once" (still in the interpreter's imports) to "up in the ROS graph". Each time it must
stop cleanly: exit 0, no traceback. Without the blocked mask the early ones end in a
KeyboardInterrupt traceback or a kill (the first case below shows that this test can tell).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from biro_ros.noderunner import block_stop_signals

pytestmark = pytest.mark.ros

NODE = "biro_dynamics.node"
DELAYS_S = (0.0, 0.02, 0.05, 0.1, 0.2, 0.4)


def _start(tmp_path, preexec=block_stop_signals) -> subprocess.Popen:
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "roslog"))  # domain id and LOCALHOST from conftest
    return subprocess.Popen([sys.executable, "-m", NODE, "--ros-args", "-r", f"__node:=sig_{os.getpid()}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=preexec)


def _stop(proc: subprocess.Popen, timeout_s: float = 60.0) -> tuple[int | None, str]:
    """SIGINT, then wait for the exit (however long a loaded machine takes). A process still running
    after `timeout_s` has lost the signal: it is killed, so it cannot stay in the test's ROS domain and
    talk to later tests, and its return code is None."""
    proc.send_signal(signal.SIGINT)
    try:
        _out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _out, err = proc.communicate()
        return None, err
    return proc.returncode, err


def test_without_the_blocked_mask_an_early_sigint_is_a_traceback(tmp_path) -> None:
    """The failure this guards against, shown once: SIGINT during the imports of a plain start is
    never a clean stop. It is killed before Python's handler exists, ends in a KeyboardInterrupt
    traceback, or is lost: Python's handler only sets a flag, and the ROS wheels' bootstrapper
    re-executes the interpreter (execve) before the flag is acted on, so the node starts and runs on
    (seen once in a whole-suite run: the node was still up ten minutes later)."""
    proc = _start(tmp_path, preexec=None)
    time.sleep(0.05)
    code, err = _stop(proc, timeout_s=20.0)
    assert code != 0, err[-500:]  # None: the signal was lost and the node ran on (killed by _stop)


@pytest.mark.parametrize("delay_s", DELAYS_S)
def test_sigint_during_startup_is_a_clean_stop(tmp_path, delay_s) -> None:
    proc = _start(tmp_path)
    time.sleep(delay_s)  # the moment of the fault, not a wait for anything
    code, err = _stop(proc)
    assert code == 0 and "Traceback" not in err, err[-1500:]


def test_sigint_once_up_in_the_graph_is_a_clean_stop(tmp_path, ros_context) -> None:
    import rclpy

    observer = rclpy.create_node("sig_observer", context=ros_context)
    proc = _start(tmp_path)
    name = f"sig_{os.getpid()}"
    try:
        deadline = time.monotonic() + 60
        while name not in observer.get_node_names():  # readiness: the node is in the ROS graph
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "node never showed up in the ROS graph"
            time.sleep(0.05)
        code, err = _stop(proc)
    finally:
        observer.destroy_node()
        if proc.poll() is None:
            proc.kill()
    assert code == 0 and "Traceback" not in err, err[-1500:]
