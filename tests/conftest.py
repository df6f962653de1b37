"""Shared test set-up: every test session gets its own isolated ROS 2 network.

Set at import time (before any test imports rclpy or starts a subprocess, which inherit them):
ROS_DOMAIN_ID from a lock taken at start (the first free of /tmp/biro-ros-domain-<id>.lock,
id 1..101, held with flock until this process ends: two runs on one machine, or two xdist
workers, never share a domain, which the old `1 + pid % 101` could not promise), DDS discovery on
localhost only, and ROS_LOG_DIR in a temp folder named after that domain, so parallel test runs
of several engineers on this machine never see each other and nothing is written under ~/.ros.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

DOMAIN_IDS = range(1, 102)  # Fast DDS: 0..232 on Linux; 0 is left to people and the car
DOMAIN_LOCK = "/tmp/biro-ros-domain-{}.lock"


def claim_domain(ids: range = DOMAIN_IDS, pattern: str = DOMAIN_LOCK) -> tuple[int, object]:
    """The first domain id whose lock file no live process holds, and the open, locked file (keep
    it open: the kernel releases the lock when this process ends, however it ends)."""
    for domain in ids:
        lock = open(pattern.format(domain), "a")  # noqa: SIM115 - held open for the whole session
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return domain, lock
    raise RuntimeError(f"every ROS domain {ids.start}..{ids.stop - 1} is locked by another test run")


ROS_DOMAIN_ID, _DOMAIN_LOCK_FILE = claim_domain()
os.environ["ROS_DOMAIN_ID"] = str(ROS_DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
_LOG_DIR = tempfile.mkdtemp(prefix=f"biro-test-roslog-d{ROS_DOMAIN_ID}-")
os.environ["ROS_LOG_DIR"] = _LOG_DIR

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    shutil.rmtree(_LOG_DIR, ignore_errors=True)


def _rclpy_available() -> bool:
    try:
        import rclpy  # noqa: F401
    except Exception:
        return False
    return True


@pytest.fixture
def ros_context() -> Iterator[object]:
    """A fresh, initialised rclpy Context for one test (shut down afterwards, even on failure)."""
    if not _rclpy_available():
        pytest.skip("rclpy is not importable: run `make setup`")
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    ctx = Context()
    rclpy.init(args=[], context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield ctx
    finally:
        if ctx.ok():
            ctx.try_shutdown()


@pytest.fixture
def spin_until(ros_context: object):
    """spin_until(executor, predicate, timeout_s): spin until predicate() or fail after timeout."""
    import time

    def _spin(executor, predicate, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"condition not met within {timeout_s} s")
            executor.spin_once(timeout_sec=0.05)

    return _spin


@pytest.fixture
def no_thread_leak() -> Iterator[None]:
    """Fail a test that leaves extra non-daemon threads running."""
    before = {t.ident for t in threading.enumerate()}
    yield
    extra = [t for t in threading.enumerate() if t.ident not in before and t.is_alive() and not t.daemon]
    assert not extra, f"threads left running: {[t.name for t in extra]}"


def real_data_dir() -> Path | None:
    """../shared/data beside the project root, or $BIRO_REAL_DATA; None when neither exists."""
    env = os.environ.get("BIRO_REAL_DATA")
    if env and Path(env).is_dir():
        return Path(env)
    p = PROJECT_ROOT.parent / "shared" / "data"
    return p if p.is_dir() else None


REAL_DATA_HINT = "set BIRO_REAL_DATA to the shared data folder (or provide ../shared/data beside the project)"


@pytest.fixture
def real_data() -> Callable[[str], Path]:
    """real_data("dem/N49E011.hgt.zip") -> the path inside the real-data folder; the test skips,
    naming BIRO_REAL_DATA, when the folder or that file is missing (a fresh clone has neither)."""

    def _need(relative: str = "") -> Path:
        base = real_data_dir()
        if base is None:
            pytest.skip(f"real data not found: {REAL_DATA_HINT}")
        path = base / relative
        if not path.exists():
            pytest.skip(f"real data {relative} not found in {base}: {REAL_DATA_HINT}")
        return path

    return _need



# --- process hygiene --------------------------------------------------------------------------
# A process a test started and left running (a node that lost its SIGINT, a launcher not reaped)
# keeps talking in this run's ROS domain: its /diagnostics, topics and services reach later tests,
# which then fail for no fault of theirs (a whole-suite run lost five tests so). Each test's
# descendants of the pytest process are compared before its set-up and after its teardown; one still
# alive that the test started is named, killed and fails the test at teardown. Processes started while
# a fixture of broader scope (module, session, ...) was set up are that fixture's to keep and stop,
# and so are their descendants (a shared graph's nodes, restarted ones too).

LEAK_GRACE_S = 5.0  # a process told to stop just before the test ended may take this long to go


def _proc_table() -> dict[int, tuple[int, str, str]]:
    """pid -> (parent pid, state letter, command line) of every process visible in /proc."""
    table = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            rest = stat[stat.rindex(")") + 2:].split()  # the command name may hold spaces and ')'
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except (OSError, ValueError):
            continue
        table[int(d.name)] = (int(rest[1]), rest[0], cmd or stat[stat.index("(") + 1:stat.rindex(")")])
    return table


def _live_descendants(root: int) -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of the live (not zombie) descendants of `root`."""
    table = _proc_table()
    children: dict[int, list[int]] = {}
    for pid, (ppid, _state, _cmd) in table.items():
        children.setdefault(ppid, []).append(pid)
    out, todo = {}, list(children.get(root, []))
    while todo:
        pid = todo.pop()
        ppid, state, cmd = table[pid]
        if state not in ("Z", "X"):
            out[pid] = (ppid, cmd)
        todo.extend(children.get(pid, []))
    return out


_BROAD_FIXTURE_PIDS: set[int] = set()  # started while a fixture of broader scope than a test was set up
_PIDS_BEFORE_TEST: dict[str, set[int]] = {}


@pytest.hookimpl(wrapper=True)
def pytest_fixture_setup(fixturedef: pytest.FixtureDef, request: pytest.FixtureRequest):
    if fixturedef.scope == "function":
        return (yield)
    before = set(_live_descendants(os.getpid()))
    try:
        return (yield)
    finally:
        _BROAD_FIXTURE_PIDS.update(set(_live_descendants(os.getpid())) - before)


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_setup(item: pytest.Item):
    _PIDS_BEFORE_TEST[item.nodeid] = set(_live_descendants(os.getpid()))
    return (yield)


def _leaked(before: set[int]) -> dict[int, tuple[int, str]]:
    live = _live_descendants(os.getpid())
    exempt = set(_BROAD_FIXTURE_PIDS)
    changed = True
    while changed:  # a broad fixture's process's descendants are that fixture's too
        changed = False
        for pid, (ppid, _cmd) in live.items():
            if pid not in exempt and ppid in exempt:
                exempt.add(pid)
                changed = True
    return {pid: v for pid, v in live.items() if pid not in before and pid not in exempt}


@pytest.hookimpl(wrapper=True, trylast=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None):
    try:
        return (yield)
    finally:
        _kill_leaked(item, _PIDS_BEFORE_TEST.pop(item.nodeid, set()))


def _kill_leaked(item: pytest.Item, before: set[int]) -> None:
    import signal
    import time

    left = _leaked(before)
    deadline = time.monotonic() + LEAK_GRACE_S
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = _leaked(before)
    if not left:
        return
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    _BROAD_FIXTURE_PIDS.difference_update(left)
    names = "; ".join(f"pid {pid}: {cmd[:200]}" for pid, (_ppid, cmd) in sorted(left.items()))
    pytest.fail(f"{item.nodeid} left {len(left)} process(es) running, killed now (they would talk in ROS "
                f"domain {ROS_DOMAIN_ID} to later tests): {names}", pytrace=False)
