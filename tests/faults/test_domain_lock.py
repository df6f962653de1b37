"""Test isolation (issue 13 item 7): a run's ROS domain comes from a lock, not from its pid."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest


@pytest.fixture
def conftest(request):
    """tests/conftest.py as pytest loaded it (a plain `import conftest` may find another folder's,
    and importing it a second time would take a second domain)."""
    return next(m for m in request.config.pluginmanager.get_plugins()
                if hasattr(m, "claim_domain") and hasattr(m, "DOMAIN_LOCK"))


def test_two_runs_get_different_domains_and_a_dead_runs_domain_is_free_again(tmp_path: Path, conftest) -> None:
    pattern = str(tmp_path / "domain-{}.lock")
    ids = range(1, 4)
    first, lock = conftest.claim_domain(ids, pattern)
    # another process (another test run) holding the next id: found busy, whatever its pid is
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import fcntl, sys
        f = open({pattern!r}.format(2), "a"); fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        print("held", flush=True); sys.stdin.read()
    """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        second, lock2 = conftest.claim_domain(ids, pattern)
        assert (first, second) == (1, 3)
        try:
            conftest.claim_domain(ids, pattern)
            raise AssertionError("a fourth claim on three ids must fail")
        except RuntimeError as exc:
            assert "locked by another test run" in str(exc)
    finally:
        holder.stdin.close()
        holder.wait(timeout=10)
    third, lock3 = conftest.claim_domain(ids, pattern)  # the holder ended: its lock went with it
    assert third == 2
    for f in (lock, lock2, lock3):
        f.close()


def test_this_session_holds_its_domain_lock(conftest) -> None:
    import fcntl
    import os

    assert os.environ["ROS_DOMAIN_ID"] == str(conftest.ROS_DOMAIN_ID)
    with open(conftest.DOMAIN_LOCK.format(conftest.ROS_DOMAIN_ID), "a") as other:
        try:
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
            raise AssertionError("the session's domain lock is not held")
        except BlockingIOError:
            pass
    assert f"d{conftest.ROS_DOMAIN_ID}-" in os.environ["ROS_LOG_DIR"]
