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
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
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



# --- one launched graph for several tests ----------------------------------------------------------
# Starting the whole graph (a dozen node processes, each importing rclpy) and replaying a ride costs
# ~30-50 s on this 2-core machine; the tests that only read what a plain replay published share one.


FOXGLOVE_TOPICS = ("/biro/energy", "/biro/advice", "/biro/range")


@dataclass(frozen=True)
class FoxgloveSession:
    """What a client speaking the Foxglove protocol got from the view while the graph ran."""

    server_name: str  # serverInfo's name
    channels: dict[str, dict]  # FOXGLOVE_TOPICS -> its advertised channel (schemaName, schema, ...)
    messages: dict[str, list[tuple[int, bytes]]]  # topic -> (log time ns, CDR payload) of each messageData


@dataclass(frozen=True)
class GraphRun:
    """What `biro launch --replay LOG --rate 5 --route ROUTE --record DIR --view --params PARAMS` left behind."""

    csv: Path  # the simulated ride (biro simulate --csv): the ride's own truth
    log: Path  # the same ride as a candump log (--can): what the graph replayed
    route: Path  # the route taken from the ride itself, stop lines where it stood
    bag: Path  # the one bag the recorder wrote
    output: str  # the launcher's stdout + stderr
    rate: float
    ride_s: float  # the ride's bus seconds
    foxglove: FoxgloveSession | BaseException | None  # None: the client never finished; an error: why it failed


GRAPH_RATE = 5.0  # advice at 5 Hz of bus time needs the mpc node to keep up: 5x leaves room on a loaded CPU


async def _foxglove_watch(port: int, deadline: float, stopped: Callable[[], bool]) -> FoxgloveSession:
    """Connect as the Foxglove app does (serverInfo, advertise, one subscribe for FOXGLOVE_TOPICS, binary
    messageData: opcode 1, uint32 subscription id, uint64 log time, CDR payload) until three messages of
    each arrived, the server closed, or `deadline` (monotonic) passed; no connection before `stopped()`
    or the deadline raises."""
    import asyncio
    import json
    import struct
    import time

    import websockets

    ws = None
    while ws is None:
        try:  # the SDK's server speaks the v1 protocol under the subprotocol name foxglove.sdk.v1
            ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                          subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"])
        except OSError:
            if time.monotonic() > deadline or stopped():
                raise
            await asyncio.sleep(0.2)
    channels: dict[str, dict] = {}
    got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in FOXGLOVE_TOPICS}
    by_sub: dict[int, str] = {}
    info = ""
    async with ws:
        while time.monotonic() < deadline and not all(len(got[t]) >= 3 for t in FOXGLOVE_TOPICS):
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:  # the replay ended and the graph stopped
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    info = msg["name"]
                elif msg["op"] == "advertise":
                    for c in msg["channels"]:
                        if c["topic"] in FOXGLOVE_TOPICS and c["topic"] not in channels:
                            channels[c["topic"]] = c
                    if len(channels) == len(FOXGLOVE_TOPICS) and not by_sub:  # one subscribe, for the three
                        by_sub = {i: t for i, t in enumerate(FOXGLOVE_TOPICS, start=1)}
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": i, "channelId": channels[t]["id"]} for i, t in by_sub.items()]}))
            elif frame[0] == 1:
                sub, log_ns = struct.unpack_from("<IQ", frame, 1)
                if sub in by_sub:
                    got[by_sub[sub]].append((log_ns, bytes(frame[13:])))
    return FoxgloveSession(info, channels, got)


@pytest.fixture(scope="session")
def ece15_graph(tmp_path_factory: pytest.TempPathFactory) -> GraphRun:
    """ECE-15 (seed 3) simulated, its route from the ride (routefile.route_from_ride, stops=True), replayed
    once through the whole graph with the mpc and predictor (--route) and the live view (--view, on a free
    port, a Foxglove client watching it meanwhile), recorded; the dynamics node saves its state in this
    run's own folder. Shared by tests/e2e/test_e2e_graph.py (energies against the offline evaluation),
    tests/bringup/test_bringup_route_advice.py (advice and range) and tests/view/test_view_foxglove.py."""
    import asyncio
    import socket
    import threading
    import time

    import yaml

    from biro_core.cli import main
    from biro_core.readers import load_ride
    from biro_core.routefile import route_from_ride, write_route

    if not _rclpy_available():
        pytest.skip("rclpy is not importable: run `make setup`")
    tmp = tmp_path_factory.mktemp("ece15_graph")
    csv, log, route = tmp / "ride.csv", tmp / "ride.log", tmp / "route.csv"
    assert main(["simulate", "--cycle", "ece15", "--seed", "3", "--csv", str(csv), "--can", str(log)]) == 0
    write_route(route, route_from_ride(load_ride(csv), stops=True))
    with socket.socket() as sock:  # parallel test runs must not share the view's 8765
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    params = tmp / "params.yaml"
    params.write_text(yaml.safe_dump({"dynamics": {"ros__parameters": {"state_file": str(tmp / "dyn_state.json")}},
                                      "view": {"ros__parameters": {"port": port}}}))
    proc = subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate",
                             f"{GRAPH_RATE:g}", "--route", str(route), "--record", str(tmp / "rides"), "--view",
                             "--params", str(params)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    session: list[FoxgloveSession | BaseException] = []

    def watch() -> None:
        try:
            ended = lambda: proc.poll() is not None  # noqa: E731
            session.append(asyncio.run(_foxglove_watch(port, time.monotonic() + 300.0, ended)))
        except BaseException as e:  # noqa: BLE001 - handed to the tests that read it
            session.append(e)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        output, _ = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    watcher.join(timeout=30)
    assert proc.returncode == 0, output[-3000:]
    bags = sorted(p.parent for p in (tmp / "rides").glob("*/metadata.yaml"))
    assert len(bags) == 1, bags
    return GraphRun(csv, log, route, bags[0], output, GRAPH_RATE, float(load_ride(csv).columns["t_s"][-1]),
                    session[0] if session else None)  # checked by the view's test, not by the others

# --- process hygiene --------------------------------------------------------------------------
# A process a test started and left running (a node that lost its SIGINT, a launcher not reaped)
# keeps talking in this run's ROS domain: its /diagnostics, topics and services reach later tests,
# which then fail for no fault of theirs (a whole-suite run lost five tests so). Each test's
# descendants of the pytest process are compared before its set-up and after its teardown; one still
# alive that the test started is named, killed and fails the test at teardown. Processes started while
# a fixture of broader scope (module, session, ...) was set up are that fixture's to keep and stop,
# and so are their descendants (a shared graph's nodes, restarted ones too).

LEAK_GRACE_S = 5.0  # a process told to stop just before the test ended may take this long to go
# multiprocessing's own processes are not a test's leak: its resource tracker is one per process that first
# needs it, meant to live as long as pytest, and a worker pool's processes (Dask's local cluster of a module
# fixture: its nannies run inside pytest, so a worker they restart during a test is a child of pytest started
# in that test) are their pool's to stop. Neither joins a ROS domain.
MULTIPROCESSING_MARKERS = ("multiprocessing.resource_tracker", "multiprocessing.spawn import spawn_main")


def _children(pid: int) -> list[int]:
    """The direct children of `pid`, from /proc/PID/task/TID/children (one small read per thread: a
    scan of every /proc entry costs ~16 ms on a loaded machine, twice per test)."""
    out: list[int] = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            out.extend(int(c) for c in Path(f"/proc/{pid}/task/{tid}/children").read_text().split())
        except (OSError, ValueError):
            continue
    return out


def _state(pid: int) -> str:
    """The process's state letter ('Z' for a zombie), '' when it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat[stat.rindex(")") + 2:].split(maxsplit=1)[0]  # the command name may hold spaces and ')'


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return "?"


def _live_descendants(root: int) -> dict[int, int]:
    """pid -> parent pid of the live (not zombie) descendants of `root`."""
    out, todo = {}, [(c, root) for c in _children(root)]
    while todo:
        pid, ppid = todo.pop()
        if _state(pid) not in ("", "Z", "X"):
            out[pid] = ppid
        todo.extend((c, pid) for c in _children(pid))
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


def _leaked(before: set[int]) -> dict[int, int]:
    live = _live_descendants(os.getpid())
    exempt = set(_BROAD_FIXTURE_PIDS)
    changed = True
    while changed:  # a broad fixture's process's descendants are that fixture's too
        changed = False
        for pid, ppid in live.items():
            if pid not in exempt and ppid in exempt:
                exempt.add(pid)
                changed = True
    return {pid: v for pid, v in live.items() if pid not in before and pid not in exempt
            and not any(marker in _cmdline(pid) for marker in MULTIPROCESSING_MARKERS)}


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
    names = "; ".join(f"pid {pid}: {_cmdline(pid)[:200]}" for pid in sorted(left))
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    _BROAD_FIXTURE_PIDS.difference_update(left)
    pytest.fail(f"{item.nodeid} left {len(left)} process(es) running, killed now (they would talk in ROS "
                f"domain {ROS_DOMAIN_ID} to later tests): {names}", pytrace=False)
