"""Fault injection on the running graph (issue 13 item 1): `kill -9` nodes at random moments of a
replayed ride and account for everything. Prints the fault table (and `--md` writes it as Markdown).

    .venv/bin/python bench/fault_table.py            # the full matrix, ~4 replays at 5x, ~4 min
    .venv/bin/python bench/fault_table.py --quick    # what CI runs (tests/faults/test_kill_nodes.py)

One replay (`biro launch --replay ride.log --rate R --record DIR`) per scenario; an observer node
in this process follows /clock (ride time) and each node's output stream, and kills the planned
nodes when the ride clock reaches their (seeded, random) moment. For every kill:

- restarted in N s: from the kill to the node's output flowing again (wall time): the first
  /biro/energy, /biro/elevation or /biro/advice message, or for the recorder its new bag, after
  the kill. The launcher's restart policy (backoff) plus the node's start-up.
- state restored: the dynamics node's SOC and energy counters come back only when the saved
  state passes its sanity check (biro_core.live.LiveEstimator.restore): the table quotes the
  node's own line, "resumed from ..." or "saved state rejected: <why>". One scenario corrupts the
  saved state while the node is down to show the rejection.
- bag readable: every bag of the run opens with `biro export` (rows) and is read to its end.
- gap Wh: the battery energy (V*I from the log's own BMS frames, biro_can_bridge.telemetry) of
  the ride stretch the node missed. For the dynamics node the stretch runs from the ride time of
  the state it restores (its state file at the kill: what it counted after its last save died
  with it) to its first estimate after the restart; the run then checks the accounting: final
  measured energy + the gaps = the ride's total up to the last estimate (nothing silently lost,
  nothing counted twice), to within 1 s of driving per restart (an estimate's half-window) and 1 %.
  For the recorder the stretch is
  the ride time between its two bags; the energy in the bags + the gaps = the total.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MODULES = {"can_bridge": "biro_can_bridge.node", "elevation": "biro_elevation.node",
           "dynamics": "biro_dynamics.node", "recorder": "biro_bringup.recorder", "mpc": "biro_mpc.node",
           "predictor": "biro_predictor.node"}
STREAMS = {"elevation": "/biro/elevation", "dynamics": "/biro/energy", "mpc": "/biro/advice",
           "predictor": "/biro/range", "can_bridge": "/biro/motor"}
ROUTE_NODES = ("mpc", "predictor")  # run only with --route: a scenario killing one replays with the ride's route
RESTART_AIM_S = 3.0
KILL_SLACK_S = 0.5  # ride s: a sample stamped this much before the ride clock at a kill may reach the restarted node
SAVE_PERIOD_S = 0.2  # the dynamics node's state_save_period_s in these runs (wall time)


@dataclass
class Fault:
    """Kill `nodes` (at once) when the ride clock is `at_s` seconds into the ride."""

    at_s: float
    nodes: tuple[str, ...]
    corrupt_state: bool = False  # dynamics: make its saved SOC insane while it is down


@dataclass
class Row:
    fault: str
    node: str
    at_s: float
    restarted_s: float = math.nan
    state: str = ""
    bag_readable: str = ""
    gap_wh: float = math.nan
    note: str = ""
    counted_early_wh: float = 0.0  # dynamics: counted after its restore before its first estimate the observer saw
    counted_before_kill_wh: float = 0.0  # dynamics: counted beyond what was driven after the kill (must be 0)


@dataclass
class DynGap:
    """What a restarted dynamics node did not count (bus times s, energies Wh)."""

    start: float  # the ride time of the state it restored (the ride's start if rejected)
    end: float  # where its counting resumed: the counted energy, walked back on the log's power from `seen`
    seen: float  # the stamp of its first estimate with measured power that the observer received
    wh: float  # the log's energy over start..seen less what the node counted over it
    counted_before_seen_wh: float  # what the node counted between its restore and `seen`
    counted_before_kill_wh: float  # how much of that exceeds what a counter started after the kill can hold (0: honest)
    blind_s: float  # from its first estimate seen after the restart to `seen` (estimates without battery data)


@dataclass
class Run:
    rows: list[Row] = field(default_factory=list)
    launcher_rc: int | None = None
    total_wh: float = math.nan
    measured_wh: float = math.nan
    accounted_wh: float = math.nan  # measured + dynamics gaps
    bag_wh: float = math.nan
    bag_accounted_wh: float = math.nan  # energy in the bags + recorder gaps
    bag_total_wh: float = math.nan  # the log's energy over the stretch the bags cover
    tolerance_wh: float = math.nan
    output: str = ""
    energy: list = field(default_factory=list)  # (stamp s, measured J, arrival monotonic s) per estimate
    bags: list[Path] = field(default_factory=list)


def make_ride_log(folder: Path, duration_s: float = 100.0, seed: int = 3) -> Path:
    """A simulated ride that keeps moving (6..14 m/s, no long stop: one bag per recorder life) as a
    candump log, through `biro simulate --can`."""
    log = folder / f"ride_{duration_s:g}s.log"
    if not log.exists():
        t = np.arange(0.0, duration_s + 1e-9, 1.0)
        v = 10.0 + 4.0 * np.sin(t / 7.0) * np.minimum(1.0, t / 10.0)
        v[0] = 0.0
        cycle = folder / "cycle.csv"
        cycle.write_text("t_s,speed_mps\n" + "".join(f"{a:g},{b:.3f}\n" for a, b in zip(t, v)))
        r = subprocess.run([sys.executable, "-m", "biro_core.cli", "simulate", "--cycle", str(cycle), "--seed",
                            str(seed), "--csv", str(log.with_suffix(".csv")), "--can", str(log)],
                           capture_output=True, text=True, timeout=120)
        if r.returncode:
            raise RuntimeError(r.stderr)
    return log


def make_route(log: Path) -> Path:
    """The ride's own route (routefile.route_from_ride on the simulated ride's CSV), for the mpc and
    predictor nodes (they run only with --route)."""
    from biro_core.readers import load_ride
    from biro_core.routefile import route_from_ride, write_route

    route = log.with_name(log.stem + "_route.csv")
    if not route.exists():
        write_route(route, route_from_ride(load_ride(log.with_suffix(".csv"))))
    return route


def battery_series(log: Path) -> tuple[np.ndarray, np.ndarray]:
    """(bus time s, battery power W, positive discharging) from the log's BMS frames."""
    from biro_can_bridge.telemetry import read_log_telemetry

    tel = read_log_telemetry(log)
    c = tel.columns
    t0 = float(tel.meta.get("start_epoch_s", "nan")) if "start_epoch_s" in tel.meta else math.nan
    if not math.isfinite(t0):
        from datetime import datetime

        t0 = datetime.fromisoformat(tel.meta["start_utc"].replace("Z", "+00:00")).timestamp()
    return c["t_s"] + t0, c["battery_voltage_v"] * c["battery_current_a"]


def energy_wh(t: np.ndarray, p: np.ndarray, t_from: float = -math.inf, t_to: float = math.inf) -> float:
    """∫ p dt over [t_from, t_to] (trapezoid on the samples inside, ends interpolated), in Wh."""
    if not t_to > t_from:
        return 0.0
    inside = (t > t_from) & (t < t_to)
    tt, pp = t[inside], p[inside]
    ends_t = [x for x in (t_from, t_to) if t[0] <= x <= t[-1]]
    if ends_t:
        tt = np.concatenate([tt, ends_t])
        pp = np.concatenate([pp, np.interp(ends_t, t, p)])
        order = np.argsort(tt)
        tt, pp = tt[order], pp[order]
    return float(np.trapezoid(pp, tt)) / 3600.0 if len(tt) > 1 else 0.0


def dynamics_gap(energy: list, t_kill: float, saved: dict | None, ride_start: float, kill_bus: float,
                 t_bus: np.ndarray, p_bus: np.ndarray) -> DynGap | None:
    """The energy a dynamics node restarted at wall time `t_kill` did not count, from the estimates
    seen (stamp s, measured J, arrival monotonic s, measured W) and the state it restored (`saved`,
    None: rejected, its counters restart at zero from the ride's start).

    The observer's first estimate after the restart is not the node's first: a restarted node is a
    new DDS participant, and what it publishes before this process's reader has matched its new
    writer reaches nobody here (the whole-suite run of 2026-12-24, load ~2: 3.7 Wh counted twice). So
    the gap is not taken up to the first estimate seen, which counted the stretch between twice; it is
    the log's energy from the restored state's time to that estimate LESS what the node's counter
    shows it counted meanwhile (its measured energy there minus the restored one). Where its counting
    resumed is that count walked back on the log's power. A node cannot have counted what was driven
    before its kill: anything counted beyond the most a counter started after the kill can hold is
    reported (`counted_before_kill_wh`: counted twice, or made up by integrating back to the restored time)."""
    after = [e for e in energy if e[2] > t_kill + 0.2]
    new = [e for e in after if math.isfinite(e[3])] or after
    if not new:
        return None
    seen, m1 = float(new[0][0]), float(new[0][1]) / 3600.0
    start = float(saved["t_last"]) if saved else ride_start
    m0 = float(saved.get("measured_energy_j", 0.0)) / 3600.0 if saved else 0.0
    counted = m1 - m0
    since_kill = _most_countable_wh(t_bus, p_bus, kill_bus - KILL_SLACK_S, seen)
    return DynGap(start=start, end=_walk_back(t_bus, p_bus, start, seen, counted), seen=seen,
                  wh=energy_wh(t_bus, p_bus, start, seen) - counted, counted_before_seen_wh=counted,
                  counted_before_kill_wh=max(0.0, counted - since_kill), blind_s=seen - float(after[0][0]))


def _tails(t: np.ndarray, p: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """(x, the log's energy over x..hi in Wh) on the battery samples between lo and hi, both ends included."""
    xs = np.concatenate([[lo], t[(t > lo) & (t < hi)], [hi]])
    ps = np.interp(xs, t, p)
    return xs, np.concatenate([np.cumsum((0.5 * (ps[1:] + ps[:-1]) * np.diff(xs))[::-1])[::-1], [0.0]]) / 3600.0


def _walk_back(t: np.ndarray, p: np.ndarray, lo: float, hi: float, wh: float) -> float:
    """The latest time x in [lo, hi] with the log's energy over x..hi equal to `wh` (lo if none)."""
    if wh <= 0.0 or not hi > lo:
        return hi
    xs, tail = _tails(t, p, lo, hi)
    for i in range(len(xs) - 2, -1, -1):  # tail[i]: energy over xs[i]..hi
        if tail[i] >= wh:
            f = (wh - tail[i + 1]) / (tail[i] - tail[i + 1]) if tail[i] > tail[i + 1] else 1.0
            return float(xs[i + 1] - f * (xs[i + 1] - xs[i]))
    return float(lo)


def _most_countable_wh(t: np.ndarray, p: np.ndarray, lo: float, hi: float) -> float:
    """The most energy a counter starting anywhere in [lo, hi] can have counted by hi (regeneration
    right after a kill makes a later start count more than one at the kill)."""
    return float(_tails(t, p, lo, hi)[1].max()) if hi > lo else 0.0


def _children(pid: int) -> dict[int, str]:
    """The launcher's child processes: pid -> command line."""
    import psutil

    out = {}
    for c in psutil.Process(pid).children():
        try:
            out[c.pid] = " ".join(c.cmdline())
        except psutil.Error:
            continue
    return out


def _node_pid(launcher: int, node: str, output: list[str] | None = None) -> int | None:
    """The pid of the node's process: the launcher's last "started/restarted NODE (pid P" line when
    it is still its child (a warm standby runs the same command line, so the command alone would
    not tell them apart), else the child running the node's module."""
    children = _children(launcher)
    for line in reversed(list(output or [])):
        m = re.search(rf"\] (?:re)?started {node} \(pid (\d+)", line)
        if m:
            pid = int(m.group(1))
            if pid in children:
                return pid
            break
    for pid, cmd in children.items():
        if f" -m {MODULES[node]} " in f" {cmd} ":
            return pid
    return None


class Observer:
    """An rclpy node of this process: ride clock, and when each node's output last arrived."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        from biro_interfaces.msg import ElevationEstimate, EnergyEstimate, MotorState

        self.ctx = Context()
        rclpy.init(args=[], context=self.ctx, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("fault_observer", context=self.ctx)
        self.ride_t = math.nan  # last /clock, s
        self.arrivals: dict[str, list[float]] = {n: [] for n in STREAMS}
        self.energy: list[tuple[float, float, float, float]] = []  # (stamp s, measured J, arrival, measured W)
        self.motor: list[tuple[float, float]] = []  # (arrival, stamp s) of every /biro/motor (the bridge's output)
        self.deaf_until = {n: -math.inf for n in STREAMS}  # a node's output dropped until then (a late-matching reader)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        types = {"/biro/energy": EnergyEstimate, "/biro/elevation": ElevationEstimate, "/biro/motor": MotorState}
        try:
            from biro_interfaces.msg import Advice, Range

            types["/biro/advice"], types["/biro/range"] = Advice, Range
        except ImportError:
            pass
        for node, topic in STREAMS.items():
            if topic in types:
                self.node.create_subscription(types[topic], topic, lambda m, n=node: self._on(n, m), qos)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _on_clock(self, m) -> None:
        self.ride_t = m.clock.sec + 1e-9 * m.clock.nanosec

    def _on(self, node: str, m) -> None:
        if time.monotonic() < self.deaf_until[node]:
            return
        self.arrivals[node].append(time.monotonic())
        if node == "can_bridge":
            self.motor.append((self.arrivals[node][-1], m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec))
        if node == "dynamics":
            self.energy.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.measured_energy_j,
                                self.arrivals[node][-1], m.measured_power_w))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _bags(record: Path) -> list[Path]:
    return sorted(p.parent for p in record.glob("ride_*/metadata.yaml"))


def run_scenario(log: Path, faults: list[Fault], workdir: Path, rate: float = 5.0, name: str = "",
                 out=print, launch_section: str = "", deaf_s: float = 0.0) -> Run:
    """Replay `log` through the graph, inject `faults`, and fill the table rows. `launch_section`:
    a `biro_launch:` override of the graph YAML (e.g. the restart policy, to compare). `deaf_s`:
    after a dynamics kill, this process drops /biro/energy for that long (wall s), as when its
    reader matches the restarted node's new writer late (what made the whole-suite run of
    2026-12-24 count 3.7 Wh twice)."""
    workdir.mkdir(parents=True, exist_ok=True)
    record = workdir / "bags"
    state = workdir / "dyn_state.json"
    params = workdir / "params.yaml"
    params.write_text(f"dynamics:\n  ros__parameters:\n    state_file: {state}\n"
                      f"    state_save_period_s: {SAVE_PERIOD_S}\n"
                      "predictor:\n  ros__parameters:\n    state_save_period_s: 1.0\n"
                      + launch_section)  # restart policy: graph.yaml's unless launch_section says
    route = ["--route", str(make_route(log))] if any(n in ROUTE_NODES for f in faults for n in f.nodes) else []
    obs = Observer()
    run = Run()
    proc = subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate",
                             str(rate), "--record", str(record), "--params", str(params), *route],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    t_bus, p_bus = battery_series(log)
    ride0 = float(t_bus[0])
    # (fault, monotonic time of the kill, its epoch time, dynamics' saved state)
    kills: list[tuple[Fault, float, float, dict | None]] = []
    pending = sorted(faults, key=lambda f: f.at_s)
    bag_seen: dict[str, float] = {}  # bag folder -> when it first appeared (monotonic)
    try:
        deadline = time.monotonic() + 600
        while proc.poll() is None and time.monotonic() < deadline:
            obs.spin(0.05)
            for b in record.glob("ride_*"):
                bag_seen.setdefault(b.name, time.monotonic())
            if pending and math.isfinite(obs.ride_t) and obs.ride_t - ride0 >= pending[0].at_s:
                f = pending.pop(0)
                pids = {n: _node_pid(proc.pid, n, lines) for n in f.nodes}
                for n, pid in pids.items():
                    if pid is None:
                        raise RuntimeError(f"{n} is not running at {f.at_s} s (launcher children: "
                                           f"{_children(proc.pid)})")
                    os.kill(pid, signal.SIGKILL)
                saved = None
                if "dynamics" in f.nodes and state.exists():  # what the restarted node will restore
                    import json

                    try:
                        saved = json.loads(state.read_text())
                    except ValueError:
                        saved = None
                kills.append((f, time.monotonic(), time.time(), saved))
                if deaf_s > 0 and "dynamics" in f.nodes:
                    obs.deaf_until["dynamics"] = time.monotonic() + deaf_s
                out(f"  killed {'+'.join(f.nodes)} at ride {f.at_s:.1f} s")
                if f.corrupt_state and "dynamics" in f.nodes:
                    time.sleep(0.1)
                    state.write_text(state.read_text().replace('"modeled_soc": 0.', '"modeled_soc": 7.'))
        obs.spin(0.5)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
        reader.join(timeout=10)
        obs.close()
    run.launcher_rc = proc.returncode
    run.output = "".join(lines)
    run.energy = list(obs.energy)
    run.bags = _bags(record)
    readable = {b: _bag_readable(b) for b in run.bags}
    all_readable = all(ok for ok, _ in readable.values())
    restore_lines = {n: [ln for ln in run.output.splitlines() if f"[{n}]" in ln and (
        "resumed from" in ln or "saved state rejected" in ln or "no saved state" in ln)]
        for n in ("dynamics", "predictor")}
    bag_starts = _bag_first_stamps(run.bags)
    energy = list(obs.energy)  # in arrival order
    dyn_gaps: list[tuple[float, float]] = []
    rec_gaps: list[tuple[float, float]] = []
    n_dyn = n_pred = 0
    for f, t_kill, epoch_kill, saved in kills:
        label = name or "+".join(f.nodes)
        for n in f.nodes:
            row = Row(label, n, f.at_s)
            if n in STREAMS:
                after = [t for t in obs.arrivals[n] if t > t_kill + 0.2]
                row.restarted_s = after[0] - t_kill if after else math.nan
            elif n == "recorder":
                later = sorted(t for t in bag_seen.values() if t > t_kill)
                row.restarted_s = later[0] - t_kill if later else math.nan
            if n == "dynamics":
                n_dyn += 1
                # the first restore after the kill (its log line's stamp): a node killed again before its first
                # sample never restored, and the next one restores the same saved state
                row.state = next((ln for ln in restore_lines["dynamics"] if _log_epoch(ln) > epoch_kill),
                                 "(no restore line)")
                row.state = _short_state(row.state)
                restored = row.state.startswith("yes")
                g = dynamics_gap(energy, t_kill, saved if restored else None, float(t_bus[0]), ride0 + f.at_s,
                                 t_bus, p_bus)
                if g is not None:
                    dyn_gaps.append((g.start, g.end))
                    row.gap_wh = g.wh
                    row.counted_early_wh = g.counted_before_seen_wh
                    row.counted_before_kill_wh = g.counted_before_kill_wh
                    blind_text = f", {g.blind_s:.1f} s of it estimated without battery data" if g.blind_s > 0 else ""
                    seen_text = (f"; first estimate seen at {g.seen - ride0:.1f} s, the node had counted "
                                 f"{g.counted_before_seen_wh:.2f} Wh since its restore"
                                 if g.seen - g.end > 0.15 else "")
                    row.note = (f"not counted: ride {g.start - ride0:.1f}-{g.end - ride0:.1f} s (saved state to the "
                                f"first measured power counted after the restart{blind_text}{seen_text}; ride clock "
                                f"at the kill {f.at_s:.1f} s)")
                    if g.counted_before_kill_wh > 0.05 + 0.01 * abs(g.counted_before_seen_wh):
                        row.note += (f"; COUNTED {g.counted_before_kill_wh:.2f} Wh MORE than was driven after the "
                                     "kill (counted twice or made up)")
            elif n == "recorder":
                row.state = "previous bag repaired/closed" if all_readable else "previous bag unreadable"
                k = _bag_gap(run.bags, bag_starts, ride0 + f.at_s)
                if k is not None:
                    rec_gaps.append(k)
                    row.gap_wh = energy_wh(t_bus, p_bus, *k)
                    row.note = f"not recorded: ride {k[0] - ride0:.1f}-{k[1] - ride0:.1f} s"
            elif n == "elevation":
                row.state = "no persisted state (re-converges from the DEM / GNSS)"
                row.gap_wh = 0.0
                row.note = "energy counting goes on (slope held, then flat road assumed)"
            elif n == "can_bridge":
                # a resumed replay (biro_can_bridge.resume): the bus time it did not publish is the gap; the
                # estimates and the bag bridge it (trapezoid), so it is shown, not added to their accounting
                lines_b = [ln for ln in run.output.splitlines() if "[can_bridge]" in ln and (
                    "resumed the replay" in ln or "not used" in ln)]
                n_bridge = sum(1 for r in run.rows if r.node == "can_bridge")
                row.state = ("yes: " + lines_b[n_bridge].split("]: ", 1)[-1]) if len(lines_b) > n_bridge \
                    else "(no resume line)"
                before = [st for arr, st in obs.motor if arr <= t_kill]
                later = [st for arr, st in obs.motor if arr > t_kill + 0.2]
                if before and later:
                    row.gap_wh = energy_wh(t_bus, p_bus, max(before), min(later))
                    row.note = (f"not replayed: ride {max(before) - ride0:.1f}-{min(later) - ride0:.1f} s (no frame "
                                f"twice: {_dupes(obs.motor)} repeated /biro/motor stamps)")
            elif n == "predictor":
                n_pred += 1  # its learned state (the filter) after its own sanity check (predict.live.LiveFeed.restore)
                lines_p = restore_lines["predictor"]
                row.state = _short_state(lines_p[n_pred]) if len(lines_p) > n_pred else "(no restore line)"
                row.gap_wh = 0.0
                row.note = "energy counting goes on (the dynamics node's); range again from the restored filter"
            elif n == "mpc":
                row.state = "no persisted state (advice from the route and the live state)"
                row.gap_wh = 0.0
                row.note = "energy counting goes on; no advice while down"
            else:
                row.state = "no persisted state"
            row.bag_readable = "yes" if all_readable else "NO: " + "; ".join(
                f"{b.name}: {why}" for b, (ok, why) in readable.items() if not ok)
            run.rows.append(row)
    if energy:
        last_stamp = max(e[0] for e in energy)
        run.total_wh = energy_wh(t_bus, p_bus, t_bus[0], last_stamp)
        run.measured_wh = max(energy)[1] / 3600.0
        # the union of the gaps: a rejected state restarts the counters at zero, so its gap (from
        # the ride's start) covers every earlier one
        run.accounted_wh = run.measured_wh + sum(energy_wh(t_bus, p_bus, a, b) for a, b in union(dyn_gaps))
        # per restart up to one estimate's smoothing half-window (1 s of ride) counted before the
        # first estimate after it, plus the trapezoid ends: 1 % of the total
        p_max = float(np.nanmax(np.abs(p_bus)))
        run.tolerance_wh = n_dyn * p_max * 1.0 / 3600.0 + 0.01 * run.total_wh
    run.bag_wh = sum(_bag_energy_wh(b) for b in run.bags)
    if bag_starts:  # the ride stretch the bags cover, first to last battery message
        run.bag_total_wh = energy_wh(t_bus, p_bus, min(a for a, _b in bag_starts.values()),
                                     max(b for _a, b in bag_starts.values()))
    run.bag_accounted_wh = run.bag_wh + sum(energy_wh(t_bus, p_bus, a, b) for a, b in rec_gaps)
    return run


def _log_epoch(line: str) -> float:
    """The wall time (epoch s) of a ROS log line ("[INFO] [1798136463.790691704] [node]: ..."), else -inf."""
    m = re.search(r"\[(\d{9,}\.\d+)\]", line)
    return float(m.group(1)) if m else -math.inf


def _dupes(motor: list[tuple[float, float]]) -> int:
    """/biro/motor stamps seen more than once (a replay resumed twice over the same stretch would repeat them)."""
    stamps = [st for _arr, st in motor]
    return len(stamps) - len(set(stamps))


def _short_state(line: str) -> str:
    m = re.search(r"(resumed from \S+?: .*|saved state rejected: .*|no saved state.*)$", line.strip())
    text = m.group(1) if m else line.strip()
    text = re.sub(r"resumed from \S+", "yes: resumed", text)
    return text.replace("saved state rejected", "no: rejected")


def _bag_first_stamps(bags: list[Path]) -> dict[Path, tuple[float, float]]:
    """Per bag: (first, last) header stamp of /biro/battery, s."""
    out = {}
    for b in bags:
        try:
            from biro_bringup.bagio import read_messages

            st = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _t, _ty, _b, m in
                  read_messages(b, ["/biro/battery"])]
            if st:
                out[b] = (min(st), max(st))
        except Exception:  # an unreadable bag shows in bag_readable
            continue
    return out


def _bag_gap(bags, spans, ride_kill: float) -> tuple[float, float] | None:
    """The ride stretch between the bag the recorder was writing at the kill (the last one that
    starts before it) and the next bag."""
    ordered = [spans[b] for b in bags if b in spans]
    for (a0, a1), (b0, _b1) in zip(ordered, ordered[1:]):
        if a0 <= ride_kill < b0:
            return a1, b0
    return None


def union(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Overlapping (start, end) intervals merged."""
    out: list[list[float]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _bag_energy_wh(bag: Path) -> float:
    from biro_bringup.bagio import read_messages

    t, p = [], []
    try:
        for _t, _ty, _b, m in read_messages(bag, ["/biro/battery"]):
            t.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)
            p.append(m.voltage * -m.current)  # ROS: current negative when discharging
    except Exception:
        return math.nan
    if len(t) < 2:
        return 0.0
    order = np.argsort(t)
    return float(np.trapezoid(np.asarray(p)[order], np.asarray(t)[order])) / 3600.0


def _bag_readable(bag: Path) -> tuple[bool, str]:
    from biro_bringup.bagio import read_messages
    from biro_bringup.export import bag_to_telemetry

    try:
        n = sum(1 for _ in read_messages(bag))
        rows = len(bag_to_telemetry(bag))
    except Exception as exc:
        return False, f"{type(exc).__name__}: {exc}"
    return True, f"{n} messages, {rows} rows"


def format_table(rows: list[Row], md: bool = False) -> str:
    head = ["fault", "node", "at ride s", "restarted in s", "state restored (sanity check)", "bags readable",
            "gap Wh", "note"]
    body = [[r.fault, r.node, f"{r.at_s:.1f}",
             "-" if math.isnan(r.restarted_s) else f"{r.restarted_s:.2f}"
             + ("" if r.restarted_s <= RESTART_AIM_S else " (> 3 s aim)"),
             r.state, r.bag_readable, "-" if math.isnan(r.gap_wh) else f"{r.gap_wh:.2f}", r.note] for r in rows]
    if md:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(c.replace("|", "/") for c in row) + " |" for row in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:{w}}}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*r) for r in body])


def scenarios(rng: random.Random, duration_s: float, quick: bool) -> list[tuple[str, list[Fault]]]:
    """Random moments in the middle 70 % of the ride, a few seconds apart (a restart takes ~2 s)."""
    def moments(k: int, hi: float = 0.85) -> list[float]:
        lo, hi = 0.15 * duration_s, hi * duration_s
        step = (hi - lo) / k
        return [lo + i * step + rng.uniform(0.1, 0.6) * step for i in range(k)]

    if quick:  # done by 60 % of the ride: a node slow to restart on a loaded machine is back before the end
        m = moments(3, 0.6)
        return [("one by one, then two at once", [Fault(m[0], ("elevation",)), Fault(m[1], ("recorder",)),
                                                  Fault(m[2], ("dynamics", "elevation"))])]
    m1, m2, m3 = moments(4), moments(3), moments(2)
    return [
        ("each in turn", [Fault(m1[0], ("elevation",)), Fault(m1[1], ("dynamics",)), Fault(m1[2], ("recorder",)),
                          Fault(m1[3], ("dynamics",))]),
        ("two at once", [Fault(m2[0], ("dynamics", "recorder")), Fault(m2[1], ("elevation", "dynamics")),
                         Fault(m2[2], ("elevation", "recorder"))]),
        ("state corrupted while down", [Fault(m3[0], ("dynamics",), corrupt_state=True),
                                        Fault(m3[1], ("dynamics", "recorder"))]),
        ("with a route", [Fault(m2[0], ("predictor",)), Fault(m2[1], ("mpc",)), Fault(m2[2], ("mpc", "predictor"))]),
        ("the replay source", [Fault(m3[0], ("can_bridge",)), Fault(m3[1], ("can_bridge", "dynamics"))]),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only the CI scenario")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--rate", type=float, default=3.0)
    ap.add_argument("--duration", type=float, default=100.0, help="ride length, s")
    ap.add_argument("--only", help="one scenario: kill these nodes (comma-separated) at once, mid-ride")
    ap.add_argument("--repeat", type=int, default=1,
                    help="with --only: kill them this many times, from a quarter of the ride on ...")
    ap.add_argument("--every", type=float, default=18.0,
                    help="... this many ride seconds apart (18 s at --rate 3: a node killed again 6 s after its "
                    "restart, before the old 5 s standby delay plus its imports had prepared the next standby)")
    ap.add_argument("--restart", default="",
                    help="restart keys for the run, YAML flow mapping, e.g. '{standby_after_restart_s: 5}'")
    ap.add_argument("--scenario", help="only the scenarios of the matrix whose name contains this")
    ap.add_argument("--no-standby", action="store_true",
                    help="restart without the launcher's warm standbys (restart.standby false), to compare")
    ap.add_argument("--heartbeat", type=float, help="ros.heartbeat_period_s for the run (0: Fast DDS default 3 s)")
    ap.add_argument("--deaf", type=float, default=0.0,
                    help="after a dynamics kill, ignore /biro/energy for this long (wall s): a reader that "
                    "matches the restarted node late (reproduces the double count of the old accounting)")
    ap.add_argument("--md", type=Path, help="also write the table as Markdown to this file")
    ap.add_argument("--keep", type=Path, help="work in this folder and keep it (bags, launcher output)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import conftest  # noqa: F401 - a ROS domain of our own (flock), LOCALHOST, a temp log dir
    rng = random.Random(args.seed)
    rows: list[Row] = []
    checks: list[str] = []
    with tempfile.TemporaryDirectory(prefix="biro-faults-") as tmp_dir:
        tmp = str(args.keep) if args.keep else tmp_dir
        Path(tmp).mkdir(parents=True, exist_ok=True)
        log = make_ride_log(Path(tmp), args.duration)
        t_bus, _p = battery_series(log)
        plan = scenarios(rng, float(t_bus[-1] - t_bus[0]), args.quick)
        if args.scenario:
            plan = [(n, f) for n, f in plan if args.scenario in n]
        if args.only:
            dur = float(t_bus[-1] - t_bus[0])
            at = [0.5 * dur] if args.repeat <= 1 else [0.25 * dur + i * args.every for i in range(args.repeat)]
            plan = [(args.only if args.repeat <= 1 else f"{args.only} x{args.repeat}",
                     [Fault(a, tuple(args.only.split(","))) for a in at])]
        for i, (name, faults) in enumerate(plan):
            print(f"scenario {name!r}:", flush=True)
            work = Path(tmp) / f"s{i}"
            work.mkdir(exist_ok=True)
            section = ""
            restart = args.restart.strip().strip("{}").strip()
            if args.no_standby:
                restart = ", ".join(filter(None, ["standby: false", restart]))
            if restart or args.heartbeat is not None:
                section = "biro_launch:\n" + (f"  restart: {{{restart}}}\n" if restart else "") + (
                    f"  ros: {{heartbeat_period_s: {args.heartbeat}}}\n" if args.heartbeat is not None else "")
            run = run_scenario(log, faults, work, rate=args.rate, name=name, launch_section=section,
                               deaf_s=args.deaf)
            (work / "launch.out").write_text(run.output)
            (work / "energy.txt").write_text("".join(f"{a:.3f} {s:.3f} {e:.1f} {w:.1f}\n" for s, e, a, w in run.energy))
            rows += run.rows
            checks.append(f"{name}: launcher exit {run.launcher_rc}; measured {run.measured_wh:.2f} Wh + "
                          f"dynamics gaps = {run.accounted_wh:.2f} Wh vs ride total {run.total_wh:.2f} Wh "
                          f"(tolerance {run.tolerance_wh:.2f}); bags {run.bag_wh:.2f} Wh + recorder gaps = "
                          f"{run.bag_accounted_wh:.2f} Wh vs {run.bag_total_wh:.2f} Wh in the log over the bags' span")
    table = format_table(rows)
    print(table)
    print("\n".join(checks))
    if args.md:
        args.md.write_text(format_table(rows, md=True) + "\n\n" + "\n".join(f"- {c}" for c in checks) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
