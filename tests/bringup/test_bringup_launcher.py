"""The launcher: plan from the YAML, restart with limit and back-off, clean shutdown, no orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml

from biro_bringup.launcher import NodeSpec, load_graph, plan
from biro_core.errors import BiroInputError

TEST_NODE = "biro_bringup.testing_nodes"


def _graph(tmp_path: Path, nodes: list[dict], **sections) -> Path:
    g = {"restart": {"max_restarts": 2, "window_s": 60, "backoff_s": 0.2, "backoff_max_s": 1.0},
         "shutdown": {"drain_s": 0.5, "sigint_timeout_s": 3.0, "sigterm_timeout_s": 3.0}, "nodes": nodes}
    g.update(sections)
    p = tmp_path / "graph.yaml"
    p.write_text(yaml.safe_dump(g))
    return p


def _talker(name: str, marker: Path, **params) -> dict:
    return {"name": name, "module": TEST_NODE, "required": params.pop("required", True),
            "role": params.pop("role", ""), "parameters": {"marker_dir": str(marker), "topic": f"/test/{name}",
                                                           **params}}


def _pids(marker: Path, name: str) -> list[int]:
    return sorted(int(p.suffix[1:]) for p in marker.glob(f"{name}.*"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] != "Z"
    except OSError:
        return False


def _launch(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _launch_reading(args: list[str]) -> tuple[subprocess.Popen, list[str], threading.Thread]:
    """The launcher with its output collected line by line while it runs (for readiness waits)."""
    p = _launch(args)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(p.stdout.readline, "")), daemon=True)
    reader.start()
    return p, lines, reader


@contextmanager
def _launched(args: list[str]) -> Iterator[tuple[subprocess.Popen, list[str]]]:
    """The launcher running with its output collected; on leaving, SIGINT (a clean stop), a kill if the
    body failed or the stop hung, and the output reader joined, so `lines` is complete afterwards."""
    p, lines, reader = _launch_reading(args)
    try:
        yield p, lines
        p.send_signal(signal.SIGINT)
        p.wait(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
        reader.join(timeout=10)


def _wait_for(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


# ---- plan (pure) ------------------------------------------------------------------------------

def test_default_graph_plans_bridge_in_log_mode_and_recorder(tmp_path: Path) -> None:
    cfg = load_graph()
    assert cfg.discovery_range == "LOCALHOST"
    assert {n.name: n.ready for n in cfg.nodes}["recorder"] == "subscribed"
    log = tmp_path / "ride.log"
    log.write_text("(0.0) can0 100#00\n")
    specs = plan(cfg, replay=log, rate=7.5, record=tmp_path / "rec", available=lambda m: True, warn=lambda t: None)
    by = {s.name: s for s in specs}
    assert "bag_player" not in by
    assert by["can_bridge"].overrides == {"source": "log", "log_path": str(log.resolve()), "rate": 7.5,
                                          "start_delay_s": 3.0, "queue_depth": 5000, "use_sim_time": False}
    assert by["dynamics"].overrides["use_sim_time"] is True
    assert by["recorder"].overrides["output_dir"] == str((tmp_path / "rec").resolve())
    cmd = by["can_bridge"].command("py")
    assert cmd[:4] == ["py", "-m", "biro_can_bridge.node", "--ros-args"]
    assert "__node:=can_bridge" in cmd and "source:=log" in cmd and "rate:=7.5" in cmd


def test_bag_replay_uses_player_and_sim_time(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    specs = plan(load_graph(), replay=bag, rate=2.0, available=lambda m: True, warn=lambda t: None)
    by = {s.name: s for s in specs}
    assert "can_bridge" not in by and "recorder" not in by
    assert by["bag_player"].overrides["bag_path"] == str(bag.resolve()) and by["bag_player"].required
    assert by["bag_player"].overrides["use_sim_time"] is False
    assert by["dynamics"].overrides["use_sim_time"] is True


def test_the_mpc_node_runs_only_with_a_route_and_gets_it(tmp_path: Path) -> None:
    log = tmp_path / "ride.log"
    log.write_text("(0.0) can0 100#00\n")
    route = tmp_path / "route.csv"
    route.write_text("# biro-route: 1\ndistance_m,speed_limit_mps,stop\n0,10,0\n500,10,1\n")
    without = {s.name for s in plan(load_graph(), replay=log, available=lambda m: True, warn=lambda t: None)}
    assert "mpc" not in without and {"can_bridge", "dynamics"} <= without
    by = {s.name: s for s in plan(load_graph(), replay=log, route=route, available=lambda m: True,
                                  warn=lambda t: None)}
    mpc = by["mpc"]
    assert mpc.module == "biro_mpc.node" and not mpc.required  # the graph estimates on without advice
    assert mpc.overrides["route"] == str(route.resolve()) and mpc.overrides["use_sim_time"] is True
    assert "route:=" + str(route.resolve()) in mpc.command("py")


def test_replay_state_is_the_runs_own_and_live_state_the_cars(tmp_path: Path) -> None:
    log = tmp_path / "ride.log"
    log.write_text("(0.0) can0 100#00\n")
    cfg = load_graph()
    assert {n.name: n.run_state for n in cfg.nodes}["dynamics"] == "state_file"
    live = {s.name: s for s in plan(cfg, state_dir=tmp_path / "st", available=lambda m: True, warn=lambda t: None)}
    assert "state_file" not in live["dynamics"].overrides  # live: dynamics.yaml's persistent path
    dyn_yaml = yaml.safe_load((Path(cfg.source).parent / "dynamics.yaml").read_text())
    assert dyn_yaml["dynamics"]["ros__parameters"]["state_file"] == "/var/lib/biro/dynamics_state.json"
    for replay in (log, tmp_path):  # a candump log and (below) a bag
        if replay == tmp_path:
            (tmp_path / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
        by = {s.name: s for s in plan(cfg, replay=replay, state_dir=tmp_path / "st", available=lambda m: True,
                                      warn=lambda t: None)}
        assert by["dynamics"].overrides["state_file"] == str((tmp_path / "st" / "dynamics_state.json").resolve())
        assert all("state_file" not in s.overrides for n, s in by.items() if n != "dynamics")
    g = _graph(tmp_path, [{"name": "a", "module": TEST_NODE, "run_state": "not a name"}])
    with pytest.raises(BiroInputError, match="run_state"):
        load_graph(g)


def test_a_log_replay_gives_the_bridge_a_resume_file_of_its_own_run(tmp_path: Path) -> None:
    """A bridge killed during a log replay resumes from its resume file (biro_can_bridge.resume), and
    the bag player killed during a bag replay from its own (biro_bringup.player): each file is the
    run's own; a live graph gets none."""
    log = tmp_path / "ride.log"
    log.write_text("(0.0) can0 100#00\n")
    cfg = load_graph()
    assert {n.name: n.resume for n in cfg.nodes}["can_bridge"] == "resume_file"
    assert {n.name: n.resume for n in cfg.nodes}["bag_player"] == "resume_file"
    by = {s.name: s for s in plan(cfg, replay=log, state_dir=tmp_path / "st", available=lambda m: True,
                                  warn=lambda t: None)}
    assert by["can_bridge"].overrides["resume_file"] == str((tmp_path / "st" / "can_bridge_resume.json").resolve())
    live = {s.name: s for s in plan(cfg, state_dir=tmp_path / "st", available=lambda m: True, warn=lambda t: None)}
    assert not any(s.resume and s.resume in s.overrides for s in live.values())
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    bag = {s.name: s for s in plan(cfg, replay=tmp_path / "bag", state_dir=tmp_path / "st",
                                   available=lambda m: True, warn=lambda t: None)}
    assert bag["bag_player"].overrides["resume_file"] == str((tmp_path / "st" / "bag_player_resume.json").resolve())
    with pytest.raises(BiroInputError, match="resume"):
        load_graph(_graph(tmp_path, [{"name": "a", "module": TEST_NODE, "resume": "not a name"}]))


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_resumable_replay_source_that_dies_is_restarted(tmp_path: Path) -> None:
    """A source that keeps a resume file is restarted in a replay (it goes on where it was), under the
    same crash-loop guard as every node."""
    marker = tmp_path / "m"
    log = tmp_path / "ride.log"
    log.write_text("(0.000000) can0 100#00\n")
    src = {**_talker("source", marker, role="can_source", exit_after_s=0.5, exit_code=5), "resume": "resume_file"}
    g = _graph(tmp_path, [src, _talker("other", marker)],
               restart={"max_restarts": 1, "window_s": 60, "backoff_s": 0.2, "backoff_max_s": 1.0})
    p = subprocess.run([sys.executable, "-m", "biro_core.cli", "launch", "--graph", str(g), "--replay", str(log),
                        "--record", str(tmp_path / "rec")], capture_output=True, text=True, timeout=50)
    out = p.stdout + p.stderr
    assert "source exited with code 5; restarting in 0 s (restart 1/1" in out, out
    assert len(_pids(marker, "source")) == 2, out  # then the crash loop guard: giving up, the graph stops
    assert p.returncode == 1 and "giving up" in out, out


def test_a_state_file_named_in_params_is_kept(tmp_path: Path) -> None:
    from biro_bringup.launcher import _explicit_params, split_params_file

    f = tmp_path / "p.yaml"
    f.write_text("dynamics:\n  ros__parameters:\n    state_file: /x/s.json\n/**:\n  ros__parameters:\n"
                 "    use_sim_time: false\nelevation:\n  ros__parameters:\n    queue_depth: 3\n")
    ros_file, _ = split_params_file(f, tmp_path)
    assert _explicit_params(ros_file, "dynamics") == {"state_file", "use_sim_time"}
    assert _explicit_params(ros_file, "recorder") == {"use_sim_time"}
    assert _explicit_params(None, "dynamics") == set()


def test_missing_modules_are_skipped_but_not_the_replay_source(tmp_path: Path) -> None:
    warnings: list[str] = []
    specs = plan(load_graph(), available=lambda m: m != "biro_dynamics.node", warn=warnings.append)
    assert "dynamics" not in {s.name for s in specs}
    assert any("dynamics" in w and "not installed" in w for w in warnings)
    log = tmp_path / "x.log"
    log.write_text("")
    with pytest.raises(BiroInputError, match="can_bridge"):
        plan(load_graph(), replay=log, available=lambda m: m != "biro_can_bridge.node", warn=lambda t: None)


def test_bad_launch_yaml_names_file_and_entry(tmp_path: Path) -> None:
    p = _graph(tmp_path, [{"name": "a", "module": TEST_NODE, "colour": "red"}])
    with pytest.raises(BiroInputError, match=r"graph.yaml: nodes\[0\]: unknown key.*colour"):
        load_graph(p)
    p = _graph(tmp_path, [{"name": "a", "module": TEST_NODE}], ros={"discovery_range": "EVERYWHERE"})
    with pytest.raises(BiroInputError, match="discovery_range"):
        load_graph(p)
    with pytest.raises(BiroInputError, match="no such file"):
        plan(load_graph(), replay=tmp_path / "missing.log", available=lambda m: True)


def test_non_utf8_binary_or_missing_yaml_is_one_line_without_control_bytes(tmp_path: Path) -> None:
    from biro_bringup.launcher import split_params_file

    cases = {"latin.yaml": "a: caf\xe9\n".encode("latin-1"), "bin.yaml": b"\x00\x01\x1b[31mred",
             "ctl.yaml": b"nodes: [\x1b[2J\n", "missing.yaml": None}
    for name, data in cases.items():
        f = tmp_path / name
        if data is not None:
            f.write_bytes(data)
        for read in (load_graph, lambda q: split_params_file(q, tmp_path)):
            with pytest.raises(BiroInputError) as exc:
                read(f)
            msg = str(exc.value)
            assert name in msg and "\n" not in msg and not any(ord(c) < 32 for c in msg), msg


def test_params_override_widens_discovery_on_purpose(tmp_path: Path) -> None:
    from biro_bringup.launcher import child_environment, split_params_file

    f = tmp_path / "p.yaml"
    f.write_text("biro_launch:\n  ros: {discovery_range: SUBNET}\n/**:\n  ros__parameters: {x: 1}\n")
    ros_file, section = split_params_file(f, tmp_path)
    cfg = load_graph(override=section)
    assert cfg.discovery_range == "SUBNET"
    assert yaml.safe_load(ros_file.read_text()) == {"/**": {"ros__parameters": {"x": 1}}}
    env = child_environment(cfg, tmp_path, base={"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    env = child_environment(load_graph(), tmp_path, base={"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"  # only the YAML widens it


def test_nodes_get_a_dds_profile_with_a_short_heartbeat_unless_one_is_configured(tmp_path: Path) -> None:
    """A rejoining reliable reader waits for heartbeat rounds (issue 13): the nodes' writers send one
    every ros.heartbeat_period_s; the car's own Fast DDS profile, when the environment names one, wins."""
    import xml.etree.ElementTree as ET

    from biro_bringup.launcher import FASTDDS_PROFILE_ENV, child_environment, write_dds_profile

    cfg = load_graph()
    assert cfg.heartbeat_period_s == 0.1
    profile = write_dds_profile(cfg, tmp_path)
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    writer = ET.parse(profile).getroot().find("f:profiles/f:data_writer", ns)
    assert writer.get("is_default_profile") == "true"
    period = writer.find("f:times/f:heartbeatPeriod", ns)
    assert (int(period.find("f:sec", ns).text), int(period.find("f:nanosec", ns).text)) == (0, 100_000_000)
    assert child_environment(cfg, tmp_path, base={}, dds_profile=profile)[FASTDDS_PROFILE_ENV] == str(profile)
    own = {FASTDDS_PROFILE_ENV: "/etc/biro/fastdds.xml"}
    env = child_environment(cfg, tmp_path, base=own, dds_profile=profile)
    assert env[FASTDDS_PROFILE_ENV] == own[FASTDDS_PROFILE_ENV]
    slow = load_graph(_graph(tmp_path, [_talker("a", tmp_path)], ros={"heartbeat_period_s": 1.5}))
    text = write_dds_profile(slow, tmp_path).read_text()
    assert "<sec>1</sec><nanosec>500000000</nanosec>" in text
    assert write_dds_profile(load_graph(_graph(tmp_path, [_talker("a", tmp_path)], ros={"heartbeat_period_s": 0})),
                             tmp_path / "none") is None
    with pytest.raises(BiroInputError, match="heartbeat_period_s"):
        load_graph(_graph(tmp_path, [_talker("a", tmp_path)], ros={"heartbeat_period_s": -1}))


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_the_dds_profile_loads_in_a_node_without_errors(tmp_path: Path) -> None:
    """Fast DDS parses the launcher's profile (a bad one is only an XMLPARSER error line in the output)."""
    from biro_bringup.launcher import FASTDDS_PROFILE_ENV, write_dds_profile

    profile = write_dds_profile(load_graph(), tmp_path)
    code = ("import rclpy; from std_msgs.msg import Int64; rclpy.init(); n = rclpy.create_node('profile_check'); "
            "from rclpy.qos import QoSProfile, ReliabilityPolicy; "
            "n.create_publisher(Int64, '/test/profile', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)); "
            "n.destroy_node(); rclpy.shutdown(); print('ok')")
    bad = tmp_path / "bad.xml"
    bad.write_text("<dds><profiles><data_writer profile_name='x' is_default_profile='true'><times>"
                   "<heartbeatPeriod><sec>zero</sec></heartbeatPeriod></times></data_writer></profiles></dds>")
    runs = {}
    for name, path in (("ours", profile), ("bad", bad)):
        runs[name] = subprocess.run([sys.executable, "-c", code], env={**os.environ, FASTDDS_PROFILE_ENV: str(path)},
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=40)
    assert runs["ours"].returncode == 0 and runs["ours"].stdout.strip() == "ok", runs["ours"].stdout
    assert "XMLPARSER" in runs["bad"].stdout and "ok" in runs["bad"].stdout, runs["bad"].stdout  # the check can fail


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_an_open_dds_configuration_is_reported_as_an_error(tmp_path: Path) -> None:
    """Static peers (or SUBNET, not run here: no traffic beyond localhost in tests) open the car's
    topics to other hosts: the launcher says so loudly (ERROR, also on /diagnostics)."""
    marker = tmp_path / "m"
    g = _graph(tmp_path, [_talker("quiet", marker)], ros={"discovery_range": "LOCALHOST",
                                                            "static_peers": ["127.0.0.1"]})
    p = _launch(["--graph", str(g)])
    try:
        _wait_for(lambda: _pids(marker, "quiet"), 30, "the node")
    finally:
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=30)
    assert "WARNING: DDS is OPEN beyond this machine (discovery LOCALHOST, static peers 127.0.0.1)" in out, out
    # (the closed default says nothing: test_replay_end_stops_graph_with_exit_0)


def test_node_command_line() -> None:
    s = NodeSpec(name="n", module="m.x", params=[Path("/a.yaml")], remaps={"/in": "/out"},
                 overrides={"flag": True, "path": "/tmp/a b", "channels": ["can0", "can1"]})
    cmd = s.command("py")
    assert cmd[cmd.index("--params-file") + 1] == "/a.yaml"
    assert "/in:=/out" in cmd and "flag:=true" in cmd and "channels:=[can0, can1]" in cmd
    assert yaml.safe_load(cmd[cmd.index("-p", cmd.index("flag:=true")) + 1].split(":=", 1)[1]) == "/tmp/a b"


def test_namespace_runs_every_node_under_it(tmp_path: Path) -> None:
    log = tmp_path / "ride.log"
    log.write_text("(0.0) can0 100#00\n")
    plain = plan(load_graph(), replay=log, available=lambda m: True, warn=lambda t: None)
    assert all(s.namespace == "" and not any(a.startswith("__ns:=") for a in s.command("py")) for s in plain)
    specs = plan(load_graph(), replay=log, namespace="/car2", available=lambda m: True, warn=lambda t: None)
    assert specs and all(s.namespace == "car2" and "__ns:=/car2" in s.command("py") for s in specs)
    cfg = load_graph(override={"namespace": "fleet/car3"})  # the graph's `namespace:` (or biro_launch: in --params)
    assert {s.namespace for s in plan(cfg, available=lambda m: True, warn=lambda t: None)} == {"fleet/car3"}
    assert {s.namespace for s in plan(cfg, namespace="car4", available=lambda m: True, warn=lambda t: None)} == {
        "car4"}  # --namespace wins over the graph's
    for bad in ("car-2", "2car", "car2//x", "car 2"):
        with pytest.raises(BiroInputError, match="not a ROS namespace"):
            plan(load_graph(), namespace=bad, available=lambda m: True, warn=lambda t: None)


def test_params_files_are_keyed_by_the_full_node_name_under_a_namespace(tmp_path: Path) -> None:
    from biro_bringup.launcher import namespaced_params_file

    f = tmp_path / "dynamics.yaml"
    f.write_text("dynamics:\n  ros__parameters: {publish_rate_hz: 5.0}\n/**:\n  ros__parameters: {x: 1}\n")
    assert namespaced_params_file(f, "", tmp_path) == f  # no namespace: the file as it is
    out = yaml.safe_load(namespaced_params_file(f, "car2", tmp_path / "w").read_text())
    assert out == {"/car2/dynamics": {"ros__parameters": {"publish_rate_hz": 5.0}}, "/**": {"ros__parameters": {
        "x": 1}}}


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_namespaced_node_gets_its_parameter_file(tmp_path: Path) -> None:
    """rcl applies `NAME:` keys only to /NAME: the rewritten file reaches /car2/NAME."""
    marker = tmp_path / "m"
    pfile = tmp_path / "p.yaml"
    pfile.write_text(f"echo:\n  ros__parameters: {{marker_dir: '{marker}', exit_after_s: 1.0, exit_code: 0}}\n")
    g = _graph(tmp_path, [{"name": "echo", "module": TEST_NODE, "params": str(pfile), "required": False}])
    p = _launch(["--graph", str(g), "--namespace", "car2"])
    try:
        _wait_for(lambda: _pids(marker, "echo"), 30, "the node's marker (its marker_dir from the params file)")
    finally:
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=30)
    assert "namespace /car2" in out


# ---- processes --------------------------------------------------------------------------------

@pytest.mark.ros
@pytest.mark.timeout(60)
def test_required_node_that_dies_is_restarted_up_to_the_limit(tmp_path: Path) -> None:
    marker = tmp_path / "m"
    g = _graph(tmp_path, [_talker("crasher", marker, exit_after_s=0.3, exit_code=4),
                          _talker("steady", marker)])
    t0 = time.monotonic()
    p = _launch(["--graph", str(g)])
    out, _ = p.communicate(timeout=45)
    assert p.returncode == 1, out
    assert len(_pids(marker, "crasher")) == 3, out  # first start + 2 restarts
    # the first restart at once, then the back-off
    assert "restarting in 0 s (restart 1/2)" in out and "restarting in 0.2 s (restart 2/2)" in out, out
    assert "giving up" in out
    assert all(not _alive(pid) for pid in _pids(marker, "steady") + _pids(marker, "crasher"))
    assert time.monotonic() - t0 < 40


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_killed_node_is_handed_over_to_its_warm_standby(tmp_path: Path) -> None:
    """Each node gets a standby (its process with the imports done, not a node yet: no marker); a
    kill -9 makes the standby the node at once, a required node or not, and a new standby follows."""
    import re

    marker = tmp_path / "m"
    g = _graph(tmp_path, [_talker("victim", marker), _talker("optional", marker, required=False)],
               restart={"max_restarts": 2, "window_s": 60, "backoff_s": 0.2, "backoff_max_s": 1.0,
                        "standby_delay_s": 0.5})
    with _launched(["--graph", str(g)]) as (p, lines):

        def standby(name: str, k: int = 0) -> int | None:
            pids = [int(m.group(1)) for ln in list(lines) if (m := re.search(rf"warm standby for {name} prepared "
                                                                              r"\(pid (\d+)\)", ln))]
            return pids[k] if len(pids) > k else None

        _wait_for(lambda: _pids(marker, "victim") and _pids(marker, "optional") and standby("victim")
                  and standby("optional"), 30, "both nodes and their standbys")
        first, sb = _pids(marker, "victim")[0], standby("victim")
        assert sb not in _pids(marker, "victim") and _alive(sb)  # a standby does not build the node
        os.kill(first, signal.SIGKILL)
        _wait_for(lambda: len(_pids(marker, "victim")) == 2, 20, "the restarted node")
        assert set(_pids(marker, "victim")) == {first, sb}  # the standby became the node
        os.kill(_pids(marker, "optional")[0], signal.SIGKILL)
        _wait_for(lambda: len(_pids(marker, "optional")) == 2, 20, "the restarted optional node")
        _wait_for(lambda: standby("victim", 1), 20, "the next standby")
        assert p.poll() is None
    out = "".join(lines)
    assert p.returncode == 0, out
    assert "victim was killed by SIGKILL; restarting in 0 s (restart 1/2, warm standby)" in out, out
    assert f"restarted victim (pid {sb}, warm standby)" in out, out
    assert "optional was killed by SIGKILL; restarting in 0 s" in out, out
    standbys = [int(x) for x in re.findall(r"warm standby for \w+ prepared \(pid (\d+)\)", out)]
    assert not any(_alive(pid) for pid in _pids(marker, "victim") + _pids(marker, "optional") + standbys)


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_a_node_killed_again_soon_after_a_hand_over_is_handed_over_again(tmp_path: Path) -> None:
    """After a hand-over the next standby is prepared `standby_after_restart_s` later, not
    `standby_delay_s` (which a start from scratch waits, its own imports first): a node killed again
    before `standby_delay_s` is handed over to a standby again (told "go" while it may still be
    importing, it becomes the node: noderunner.wait_as_standby), the back-off and limit unchanged."""
    import re

    marker = tmp_path / "m"
    g = _graph(tmp_path, [_talker("victim", marker)],
               restart={"max_restarts": 2, "window_s": 60, "backoff_s": 0.2, "backoff_max_s": 1.0,
                        "standby_delay_s": 8.0, "standby_after_restart_s": 0.2})
    with _launched(["--graph", str(g)]) as (p, lines):

        def standby(k: int) -> int | None:
            pids = [int(m.group(1)) for ln in list(lines)
                    if (m := re.search(r"warm standby for victim prepared \(pid (\d+)\)", ln))]
            return pids[k] if len(pids) > k else None

        _wait_for(lambda: _pids(marker, "victim") and standby(0), 40, "the node and its first standby")
        os.kill(_pids(marker, "victim")[0], signal.SIGKILL)
        _wait_for(lambda: len(_pids(marker, "victim")) == 2, 20, "the first restart")
        t_handover = time.monotonic()
        # well before standby_delay_s (8 s): prepared 0.2 s after the hand-over
        _wait_for(lambda: standby(1), 6, "the next standby, prepared soon after the hand-over")
        assert time.monotonic() - t_handover < 6.0
        second = standby(0)
        assert second in _pids(marker, "victim")  # the first standby is the node now
        os.kill(second, signal.SIGKILL)  # killed again at once: its next standby is still starting
        _wait_for(lambda: len(_pids(marker, "victim")) == 3, 30, "the second restart")
        assert standby(1) in _pids(marker, "victim")  # that standby became the node
        assert p.poll() is None
    out = "".join(lines)
    assert p.returncode == 0, out
    assert "victim was killed by SIGKILL; restarting in 0.2 s (restart 2/2, warm standby)" in out, out
    assert f"restarted victim (pid {standby(1)}, warm standby), restart 2/2" in out, out


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_crash_looping_node_that_is_not_required_is_left_down_and_the_graph_goes_on(tmp_path: Path) -> None:
    marker = tmp_path / "m"
    g = _graph(tmp_path, [_talker("crasher", marker, exit_after_s=0.3, exit_code=4, required=False),
                          _talker("steady", marker)])
    with _launched(["--graph", str(g)]) as (p, lines):
        _wait_for(lambda: any("giving up" in ln for ln in list(lines)), 40, "the crash loop given up")
        assert p.poll() is None, "a node that is not required must not stop the graph"
    out = "".join(lines)
    assert p.returncode == 0, out
    assert "giving up; not required: the graph goes on without it" in out, out
    assert len(_pids(marker, "crasher")) == 3 and len(_pids(marker, "steady")) == 1


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_all_nodes_in_bounded_time(tmp_path: Path, sig: signal.Signals) -> None:
    marker = tmp_path / "m"
    names = ("a", "b", "c", "d", "stubborn")  # five nodes: rclpy's own SIGINT handling failed 1 in 4 here
    g = _graph(tmp_path, [_talker(n, marker, mode="stubborn" if n == "stubborn" else "talker") for n in names],
               shutdown={"sigint_timeout_s": 1.0, "sigterm_timeout_s": 2.0})
    p = _launch(["--graph", str(g)])
    try:
        _wait_for(lambda: all(_pids(marker, n) for n in names), 30, "five nodes")
        pids = [pid for n in names for pid in _pids(marker, n)]
        time.sleep(0.5)
        t0 = time.monotonic()
        p.send_signal(sig)
        out, _ = p.communicate(timeout=15)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out
    assert f"received {sig.name}" in out
    assert "stubborn still running: sending SIGTERM" in out  # it ignores SIGINT only
    assert took < 1.0 + 2.0 + 3.0, out
    assert not [pid for pid in pids if _alive(pid)]
    assert "Traceback" not in out and "RCLError" not in out, out


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_killing_the_launcher_leaves_no_orphans(tmp_path: Path) -> None:
    marker = tmp_path / "m"
    g = _graph(tmp_path, [_talker("a", marker), _talker("b", marker)])
    p = _launch(["--graph", str(g)])
    _wait_for(lambda: _pids(marker, "a") and _pids(marker, "b"), 25, "two nodes")
    pids = _pids(marker, "a") + _pids(marker, "b")
    p.kill()
    p.communicate(timeout=10)
    _wait_for(lambda: not any(_alive(pid) for pid in pids), 10, "children to die with the launcher")


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_replay_end_stops_graph_with_exit_0(tmp_path: Path) -> None:
    marker = tmp_path / "m"
    log = tmp_path / "ride.log"
    log.write_text("(0.000000) can0 100#00\n")
    g = _graph(tmp_path, [_talker("source", marker, role="can_source", exit_after_s=1.5, exit_code=0),
                          _talker("other", marker)])
    t0 = time.monotonic()
    p = _launch(["--graph", str(g), "--replay", str(log), "--rate", "4"])
    out, _ = p.communicate(timeout=40)
    assert p.returncode == 0, out
    assert "source finished the replay" in out and "all nodes stopped" in out
    assert "restarting" not in out and "DDS is OPEN" not in out  # LOCALHOST, no peers: nothing to warn of
    assert not any(_alive(pid) for pid in _pids(marker, "other"))
    assert time.monotonic() - t0 < 30


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_bag_player_killed_during_a_bag_replay_resumes_it_and_the_graph_goes_on(tmp_path: Path) -> None:
    """`biro launch --replay BAG`: a kill -9 of the player used to stop the graph (exit 1); now it is
    restarted (a hand-over when its standby is ready) and resumes the bag from its resume file
    (biro_bringup.player), and the replay ends normally (exit 0) with the bag played to its end."""
    import re

    from test_bringup_export import make_bag

    bag = make_bag(tmp_path / "rides", seconds=30.0)
    marker = tmp_path / "m"
    g = _graph(tmp_path, [{"name": "bag_player", "module": "biro_bringup.player", "role": "bag_source"},
                          _talker("other", marker)],
               restart={"max_restarts": 2, "window_s": 60, "backoff_s": 0.2, "backoff_max_s": 1.0,
                        "replay_start_delay_s": 0.2, "standby_delay_s": 0.5})
    params = tmp_path / "params.yaml"  # nobody subscribes here: do not wait 10 s for a subscriber
    params.write_text("bag_player:\n  ros__parameters:\n    wait_subscribers_s: 0.2\n")
    rec = tmp_path / "rec"  # the run's state (the player's resume file) goes to rec/run_state_*
    with _launched(["--graph", str(g), "--replay", str(bag), "--rate", "3", "--params", str(params),
                    "--record", str(rec)]) as (p, lines):

        def player_pid() -> int | None:
            pids = [int(m.group(1)) for ln in list(lines) if (m := re.search(r"started bag_player \(pid (\d+)", ln))]
            return pids[-1] if pids else None

        _wait_for(lambda: player_pid() and list(rec.glob("run_state_*/bag_player_resume.json")), 60,
                  "the player publishing (its first promise saved)")
        _wait_for(lambda: any("warm standby for bag_player prepared" in ln for ln in list(lines)), 30,
                  "the player's standby")
        os.kill(player_pid(), signal.SIGKILL)
        _wait_for(lambda: p.poll() is not None, 60, "the end of the replay")
    out = "".join(lines)
    assert "bag_player was killed by SIGKILL; restarting in 0 s" in out, out
    assert "[bag_player]: resumed the replay of" in out, out
    assert "bag_player finished the replay" in out, out
    assert p.returncode == 0, out
    assert re.search(r"end of bag: \d+ messages published \(\d+ skipped: played before the restart\)", out), out


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_restarts_are_reported_on_diagnostics(tmp_path: Path, ros_context, spin_until) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    seen: list = []
    node = Node("diag_listener", context=ros_context)
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: seen.extend(m.status), 50)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    marker = tmp_path / "m"
    g = _graph(tmp_path, [_talker("crasher", marker, exit_after_s=1.0, exit_code=3)])
    p = _launch(["--graph", str(g)])
    try:
        def restarted() -> bool:
            return any(s.name == "biro_launch: crasher" and dict((kv.key, kv.value) for kv in s.values).get(
                "restarts") in ("1", "2") for s in seen)

        spin_until(ex, restarted, 40)
        spin_until(ex, lambda: any(s.name == "biro_launch" and "giving up" in s.message and s.level == b"\x02"
                                   for s in seen), 40)
        assert p.wait(timeout=20) == 1
    finally:
        p.kill()
        p.communicate(timeout=10)
        ex.shutdown()
        node.destroy_node()
    events = [s.message for s in seen if s.name == "biro_launch"]
    # (the first events may precede discovery of this listener)
    assert any("crasher exited with code 3; restarting in" in e for e in events), events


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_node_with_bad_parameter_is_not_restarted(tmp_path: Path) -> None:
    marker = tmp_path / "m"
    g = _graph(tmp_path, [_talker("bad", marker, rate_hz=-5.0), _talker("good", marker)])
    p = _launch(["--graph", str(g)])
    out, _ = p.communicate(timeout=45)
    assert p.returncode == 1, out
    assert "bad configuration" in out and "rate_hz" in out, out
    assert "bad exited with code 2 (bad configuration" in out and "restarting" not in out
    assert "Traceback" not in out
    assert not any(_alive(pid) for pid in _pids(marker, "good"))


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_replay_source_crash_is_not_replayed_again(tmp_path: Path) -> None:
    marker = tmp_path / "m"
    log = tmp_path / "ride.log"
    log.write_text("(0.000000) can0 100#00\n")
    g = _graph(tmp_path, [_talker("source", marker, role="can_source", exit_after_s=0.5, exit_code=5),
                          _talker("other", marker)])
    p = _launch(["--graph", str(g), "--replay", str(log)])
    out, _ = p.communicate(timeout=40)
    assert p.returncode == 1, out
    assert "source exited with code 5 during the replay; not restarted" in out
    assert len(_pids(marker, "source")) == 1


def test_cli_bad_input_exit_2(tmp_path: Path) -> None:
    (tmp_path / "empty_route.csv").write_text("# biro-route: 1\ndistance_m\n")
    for args in (["--replay", str(tmp_path / "missing.log")], ["--params", str(tmp_path / "none.yaml")],
                 ["--rate", "0", "--replay", str(tmp_path)], ["--route", str(tmp_path / "no_route.csv")],
                 ["--route", str(tmp_path / "empty_route.csv")]):
        r = subprocess.run([sys.executable, "-m", "biro_core.cli", "launch", *args], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr and r.stderr.strip()


def _launch_in(tmpdir: Path, args: list[str]) -> subprocess.Popen:
    """`biro launch` with its temporary directory redirected to `tmpdir` (TMPDIR), to watch it."""
    tmpdir.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ, "TMPDIR": str(tmpdir)})


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_temporary_folder_is_removed_after_sigint(tmp_path: Path) -> None:
    marker, tmpdir = tmp_path / "m", tmp_path / "tmp"
    g = _graph(tmp_path, [_talker("a", marker)], shutdown={"sigint_timeout_s": 2.0, "sigterm_timeout_s": 2.0})
    params = tmp_path / "p.yaml"
    params.write_text("a:\n  ros__parameters:\n    rate_hz: 5.0\n")  # written into the temporary folder
    p = _launch_in(tmpdir, ["--graph", str(g), "--params", str(params)])
    try:
        _wait_for(lambda: _pids(marker, "a"), 30, "the node")
        work = list(tmpdir.glob("biro-launch-*"))
        assert len(work) == 1 and (work[0] / "params-override.yaml").is_file()  # it exists while running
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=15)
        assert time.monotonic() - t0 < 2.0 + 2.0 + 3.0
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out
    assert not list(tmpdir.glob("biro-launch-*")), out


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_temporary_folder_is_removed_at_the_end_of_a_replay_and_on_bad_input(tmp_path: Path) -> None:
    marker, tmpdir = tmp_path / "m", tmp_path / "tmp"
    log = tmp_path / "ride.log"
    log.write_text("(0.000000) can0 100#00\n")
    g = _graph(tmp_path, [_talker("source", marker, role="can_source", exit_after_s=1.0, exit_code=0),
                          _talker("other", marker)])
    p = _launch_in(tmpdir, ["--graph", str(g), "--replay", str(log), "--record", str(tmp_path / "rec")])
    out, _ = p.communicate(timeout=40)
    assert p.returncode == 0, out
    assert not list(tmpdir.glob("biro-launch-*")), out
    bad = tmp_path / "bad.yaml"
    bad.write_text("nodes: [")
    p = _launch_in(tmpdir, ["--graph", str(g), "--params", str(bad)])
    out, _ = p.communicate(timeout=40)
    assert p.returncode == 2, out
    assert not list(tmpdir.glob("biro-launch-*")), out


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_transition_whose_answer_is_late_is_not_asked_again_into_a_refusal(ros_context) -> None:
    """A lifecycle node slow to answer configure (its buses take 1.5 s to open, as under load) has made
    the transition when the launcher asks again; rclpy's lifecycle node raises on a configure from
    inactive and never answers it, so a blind re-send waited out the whole deadline ("no answer within
    30 s", a replay whose bridge was never activated). The launcher looks at the state first."""
    import threading as _threading

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.lifecycle import Node as LifecycleNode
    from rclpy.lifecycle import TransitionCallbackReturn

    from biro_bringup import lifecycle

    class Slow(LifecycleNode):
        configures = 0

        def on_configure(self, state):
            type(self).configures += 1
            time.sleep(1.5)
            return TransitionCallbackReturn.SUCCESS

    slow = Slow("slow_bridge", context=ros_context)
    caller = __import__("rclpy").create_node("launcher_side", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(slow)
    stop = _threading.Event()

    def spin() -> None:  # as run_node: a raising callback (an invalid transition) does not stop the node
        while not stop.is_set():
            try:
                ex.spin_once(timeout_sec=0.05)
            except Exception:
                pass

    spinner = _threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        target = lifecycle.node_path(caller, "slow_bridge", 10.0)
        t0 = time.monotonic()
        lifecycle.change_state(caller, target, "configure", timeout_s=20.0)
        assert time.monotonic() - t0 < 10.0  # not the whole deadline
        assert lifecycle.get_state(caller, target) == "inactive" and Slow.configures == 1
        lifecycle.change_state(caller, target, "activate", timeout_s=20.0)
        assert lifecycle.get_state(caller, target) == "active"
        t0 = time.monotonic()
        with pytest.raises(lifecycle.LifecycleError, match="no answer|refused"):
            lifecycle.change_state(caller, target, "cleanup", timeout_s=5.0)  # not from active: an error, not a hang
        assert time.monotonic() - t0 < 15.0
        assert lifecycle.get_state(caller, target) == "active"
    finally:
        stop.set()
        spinner.join(timeout=5)
        ex.shutdown()
        slow.destroy_node()
        caller.destroy_node()
