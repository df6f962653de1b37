"""The whole graph, each node its own process: simulate --can -> biro launch --replay --record ->
bag -> biro export; the dynamics node's energies equal the offline evaluation of the same ride, the
measured energy integrated straight from the log's BMS frames (V·I, trapezoid; decoded here with
cantools, not the bridge's codec) and the contract's physics written again (tests/reference_physics.py);
that replay is the one tests/conftest.py's ece15_graph shares with the route-advice and Foxglove tests
(5x, with --route and --view: the mpc, predictor and view do not touch the energies). A dynamics node
killed with SIGKILL mid-replay (a replay of its own) is restarted and resumes its counters."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from biro_core.model import Model
from biro_core.residuals import terminal_power
from biro_core.ride import load_ride, prepare_ride

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def biro(*args, timeout=300, **kw):
    return subprocess.run([sys.executable, "-m", "biro_core.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, **kw)


def last_energy(bag: Path):
    from rosbags.highlevel import AnyReader

    last, n = None, 0
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/biro/energy"]
        for conn, _t, raw in reader.messages(connections=conns):
            last = reader.deserialize(raw, conn.msgtype)
            n += 1
    return last, n


def offline(csv: Path):
    tel = load_ride(csv)
    model = Model()
    ride = prepare_ride(tel, model.profile)
    return float(np.sum(ride.weights * terminal_power(model, ride.inputs))), ride.measured_energy_j


def frames_energy_j(log: Path) -> float:
    """∫ V·I dt over the log's BMS_PACK frames (id 0x130): the battery's own numbers, decoded with the DBC
    by cantools, trapezoid over the frames' bus time. Raw 'not available' values (65535 V, −32768 A) skipped."""
    import re

    import cantools

    import biro_can_bridge

    db = cantools.database.load_file(str(Path(biro_can_bridge.__file__).with_name("biro.dbc")))
    msg = db.get_message_by_frame_id(0x130)
    line_re = re.compile(r"\((\d+\.\d+)\)\s+\S+\s+130#([0-9A-Fa-f]+)")
    ts, power = [], []
    for line in log.read_text().splitlines():
        m = line_re.match(line)
        if not m:
            continue
        data = bytes.fromhex(m.group(2))
        raw = msg.decode(data, scaling=False, decode_choices=False)
        if raw["PackVoltage"] == 65535 or raw["PackCurrent"] == -32768:
            continue
        sig = msg.decode(data, decode_choices=False)
        ts.append(float(m.group(1)))
        power.append(sig["PackVoltage"] * sig["PackCurrent"])  # PackCurrent positive discharging (DBC comment)
    assert len(ts) > 100, "no BMS frames in the log"
    return float(np.trapezoid(power, ts))


def reference_energy_j(csv: Path) -> float:
    """The contract's physics written again, on the simulated ride's own speed (flat ECE-15): the battery
    energy an independent implementation expects, to compare with what the live node modeled."""
    import reference_physics as rp

    from biro_core.telemetry import read_telemetry

    c = read_telemetry(csv).columns
    t, v = c["t_s"], c["speed_mps"]
    assert np.ptp(c["elevation_m"]) < 0.5  # flat: no slope to estimate
    return rp.run(t, v, np.gradient(v, t), np.zeros_like(t), soc0=c["soc_pct"][0] / 100.0).energy_j


# The kill test replays at 4x (8x on the whole ride took as long at load 15: the start-up and the restart do
# not shrink with the rate). Its replay is most of its time, so it replays the ride's first KILL_RIDE_S only:
# the kill comes ~35 s into the ride, the restart ~10 s later, and the rest is enough ride after it for the total.
KILL_RATE = 4.0
KILL_RIDE_S = 120.0


def params_with_state(tmp: Path) -> Path:
    """A parameter file giving the dynamics node a state file of this test's own."""
    p = tmp / "params.yaml"
    p.write_text(f"dynamics:\n  ros__parameters:\n    state_file: {tmp / 'dyn_state.json'}\n"
                 "    state_save_period_s: 0.2\n")
    return p


@pytest.fixture(scope="module")
def ride_log(tmp_path_factory):
    """ECE-15 (seed 3) as a candump log, the ride tests/conftest.py's ece15_graph replays (simulated here
    again, in 3 s, so that the kill test alone does not launch the shared graph)."""
    tmp = tmp_path_factory.mktemp("e2e")
    res = biro("simulate", "--cycle", "ece15", "--seed", "3", "--csv", tmp / "ride.csv", "--can", tmp / "ride.log")
    assert res.returncode == 0, res.stderr
    return tmp / "ride.log"


@pytest.mark.timeout(400)
def test_replayed_graph_matches_offline_evaluation(ece15_graph, tmp_path):
    """The shared replay (5x, with --route and --record; tests/conftest.py: ece15_graph)."""
    bag = ece15_graph.bag
    out = tmp_path / "export.csv"
    res = biro("export", bag, "--csv", out)
    assert res.returncode == 0, res.stderr
    e_model, e_meas = offline(out)
    last, n = last_energy(bag)
    assert n >= 5  # published on a wall-clock timer: how many depends on the machine, not on the ride
    e_frames = frames_energy_j(ece15_graph.log)
    e_ref = reference_energy_j(ece15_graph.csv)
    print(f"\nlive: measured {last.measured_energy_j / 1e3:.2f} kJ, modeled {last.modeled_energy_j / 1e3:.2f} kJ; "
          f"BMS frames V·I {e_frames / 1e3:.2f} kJ; export measured {e_meas / 1e3:.2f} kJ, offline model "
          f"{e_model / 1e3:.2f} kJ; reference physics {e_ref / 1e3:.2f} kJ")
    assert last.measured_energy_j == pytest.approx(e_meas, rel=0.005)
    assert last.modeled_energy_j == pytest.approx(e_model, rel=0.005)
    # not the same code: the battery's own frames, and the contract's physics written again
    assert last.measured_energy_j == pytest.approx(e_frames, rel=0.005)
    assert last.modeled_energy_j == pytest.approx(e_ref, rel=0.005)  # measured 0.13 %; rolling x 1.05 is 3 %


def first_seconds(log: Path, seconds: float, out: Path) -> Path:
    """The first `seconds` of bus time of a candump log, as a log of its own."""
    lines = log.read_text().splitlines(keepends=True)
    t0 = float(lines[0][1:lines[0].index(")")])
    out.write_text("".join(ln for ln in lines if float(ln[1:ln.index(")")]) - t0 <= seconds))
    return out


def _children(pid: int) -> dict[int, str]:
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text().split()
            if int(stat[3]) == pid:
                out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
    return out


@pytest.mark.timeout(400)
def test_kill_9_of_dynamics_is_restarted_and_resumes(ride_log, tmp_path):
    params = params_with_state(tmp_path)
    ride_log = first_seconds(ride_log, KILL_RIDE_S, tmp_path / "ride_start.log")
    proc = subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(ride_log), "--rate",
                             f"{KILL_RATE:g}", "--record", str(tmp_path / "bags"), "--params", str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    state = tmp_path / "dyn_state.json"
    try:
        deadline = time.monotonic() + 120
        while not state.exists() and time.monotonic() < deadline:  # the node is estimating
            time.sleep(0.5)
        assert state.exists(), "the dynamics node never saved its state"
        time.sleep(8)
        dyn = [p for p, cmd in _children(proc.pid).items() if "biro_dynamics.node" in cmd]
        assert dyn, _children(proc.pid)
        os.kill(dyn[0], signal.SIGKILL)
        saved = json.loads(state.read_text())  # what the restarted node will restore (written by os.replace)
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
    assert proc.returncode == 0, out[-3000:]
    assert "restart" in out.lower() and "dynamics" in out
    bags = sorted(p.parent for p in (tmp_path / "bags").glob("**/metadata.yaml"))
    series = energy_series(bags[0])  # the bag is readable after the kill
    stamps = np.array([t for t, _m, _e in series])
    gap = int(np.argmax(np.diff(stamps)))  # the node was down between these two estimates (as the bag saw it)
    t_down, t_up = stamps[gap], stamps[gap + 1]
    assert t_up - t_down > 1.0, "no gap in the estimates: the kill did not happen"
    exported = tmp_path / "export.csv"
    assert biro("export", bags[0], "--csv", exported).returncode == 0
    tel = load_ride(exported)
    model = Model()
    ride = prepare_ride(tel, model.profile)
    start = datetime.fromisoformat(tel.meta["start_utc"]).timestamp()  # bus time of the export's t_s = 0
    t_bus = ride.inputs.t_s + start
    e_row = ride.weights * terminal_power(model, ride.inputs)  # the offline model's energy per row, J
    t_saved, e_saved = float(saved["t_last"]), float(saved["modeled_energy_j"])
    # the counters survived the kill: the node saved what it had published ...
    # (saved every 0.2 s: at most the last fraction of a second before the kill is lost, < 3 kJ at 4 kW)
    assert series[gap][1] > 10_000.0
    assert e_saved == pytest.approx(series[gap][1], abs=3_000.0)
    # ... and the restarted node went on from there. The first estimate the bag has after the restart is
    # not the node's first (a restarted node is a new DDS participant: what it published before the
    # recorder matched its new writer is not in the bag), so what it counted by then is the ride's energy
    # from where its counting resumed, somewhere between the restored time and that estimate, up to it:
    # a counter started from zero, or one counting a stretch twice, is outside
    counted = series[gap + 1][1] - e_saved
    between = (t_bus > t_saved) & (t_bus <= t_up)
    suffixes = np.concatenate([np.cumsum(e_row[between][::-1]), [0.0]])  # energy from each row on to t_up
    assert suffixes.min() - 3_000.0 <= counted <= suffixes.max() + 3_000.0, (counted, suffixes.min(),
                                                                              suffixes.max(), t_saved, t_up)
    # the ride's total is the offline total less what was driven while the node did not count
    expected = float(np.sum(e_row[t_bus <= t_saved])) + counted + float(np.sum(e_row[t_bus > t_up]))
    assert series[-1][1] == pytest.approx(expected, rel=0.03)


def energy_series(bag: Path):
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/biro/energy"]
        for conn, _t, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            out.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.modeled_energy_j, m.measured_energy_j))
    return out
