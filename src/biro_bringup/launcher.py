"""`biro launch`: start the node graph, one process per node, supervise, shut down cleanly.

There is no `launch`/`launch_ros` on PyPI, so this is a small launcher of our own: the graph is a
YAML file (config/graph.yaml: nodes with module, parameter file, remaps, required flag, role), the
plan (which processes with which arguments) is a pure function of it and the command line, and
the supervisor is plain `subprocess`. Children run in their own session (so a terminal's Ctrl-C
reaches only the launcher, which stops them in order) and get SIGTERM if the launcher itself dies
(PR_SET_PDEATHSIG), so no node is orphaned.

Shutdown: SIGINT to every child, SIGTERM to those still alive after `sigint_timeout_s`, SIGKILL
after `sigterm_timeout_s`. With --replay, the source (CAN bridge in log mode, or the bag player)
exits 0 at the end; the others get `drain_s` to flush, then are stopped the same way, so the
recorder closes its bag.

Files: the launcher's own temporary folder (`biro-launch-*`: the --params override, the logs of a
run without --record) is removed when it exits, also after SIGINT/SIGTERM. A node that keeps
state across restarts names its parameter in the graph (`run_state: state_file`): live, the
node's own file applies (on the car /var/lib/biro, see dynamics.yaml); in a replay the launcher
points it to a file of this run (`<record>/run_state_<UTC time>/<node>_state.json`, or the
temporary folder without --record), so a replay never reads the car's or another run's state,
unless the --params file names that parameter for the node itself.

Namespace (`namespace:` in the graph YAML, `biro launch --namespace NS`, which wins): every node
runs with `-r __ns:=/NS`, so its relative topics (`biro/energy`) become `/NS/biro/energy` while
/diagnostics and /clock stay global; the parameter files' node keys (`dynamics:`) are rewritten to
the node's full name (`/NS/dynamics:`), which is what rcl matches for a namespaced node. Two
graphs under different namespaces share a ROS domain without mixing.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from biro_bringup import lifecycle
from biro_core.errors import BiroInputError, printable, read_utf8
from biro_ros.noderunner import PRELOAD_ENV, STANDBY_ENV, block_stop_signals

CONFIG_DIR = Path(__file__).resolve().parent / "config"
DEFAULT_GRAPH = CONFIG_DIR / "graph.yaml"
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")
ROLES = ("", "can_source", "bag_source", "recorder", "route_consumer", "view")
LAUNCH_SECTION = "biro_launch"  # section of a --params file that overrides the graph YAML
# Replay sources that can resume a replay (the graph's `resume:` wins): the CAN bridge keeps its position
# in `resume_file` (biro_can_bridge.resume), the bag player in its own (biro_bringup.player), so restarted
# they publish nothing twice.
RESUME_PARAMS = {"biro_can_bridge.node": "resume_file", "biro_bringup.player": "resume_file"}


@dataclass
class NodeSpec:
    """One node process of the graph."""

    name: str
    module: str
    params: list[Path] = field(default_factory=list)
    remaps: dict[str, str] = field(default_factory=dict)
    overrides: dict[str, Any] = field(default_factory=dict)  # -p name:=value, after the files
    required: bool = True
    role: str = ""
    ready: str = "started"  # replay waits for: "started" (in the ROS graph) or "subscribed" (has subscriptions)
    run_state: str = ""  # parameter naming the node's state file; a replay sets it to a file of its own run
    namespace: str = ""  # "" (the root, /) or "car2": the node runs as /car2/NAME
    lifecycle: bool = False  # a managed node: the launcher drives configure/activate (autostart false)
    resume: str = ""  # replay source: parameter naming its resume file; with it a killed source resumes the replay

    def command(self, python: str = sys.executable) -> list[str]:
        cmd = [python, "-m", self.module, "--ros-args", "-r", f"__node:={self.name}"]
        if self.namespace:
            cmd += ["-r", f"__ns:=/{self.namespace}"]
        for p in self.params:
            cmd += ["--params-file", str(p)]
        for src, dst in self.remaps.items():
            cmd += ["-r", f"{src}:={dst}"]
        for key, value in self.overrides.items():
            cmd += ["-p", f"{key}:={_ros_value(value)}"]
        return cmd


@dataclass
class GraphConfig:
    """The launch YAML after validation."""

    nodes: list[NodeSpec]
    discovery_range: str = "LOCALHOST"
    static_peers: list[str] = field(default_factory=list)
    domain_id: int | None = None
    heartbeat_period_s: float = 0.1  # reliable writers' heartbeat (Fast DDS profile of the children); 0 = DDS default
    max_restarts: int = 3
    window_s: float = 60.0
    backoff_s: float = 0.5
    backoff_max_s: float = 2.0
    standby: bool = True  # keep a warm standby process per restartable node (biro_ros.noderunner)
    standby_delay_s: float = 5.0  # a node's standby is prepared this long after it started (its imports first)
    standby_after_restart_s: float = 0.5  # ... and this long after a hand-over to its standby (no imports left)
    drain_s: float = 1.0
    sigint_timeout_s: float = 5.0
    sigterm_timeout_s: float = 3.0
    startup_timeout_s: float = 30.0
    replay_start_delay_s: float = 3.0
    source: Path | None = None
    namespace: str = ""  # every node under /NAMESPACE ("" = the root)


def _ros_value(value: Any) -> str:
    """A value as the ROS command line parses it (YAML syntax)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value if value and not any(c in value for c in ":[]{},'\"# ") else yaml.safe_dump(value).strip()
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def _read_yaml(path: Path, what: str) -> Any:
    """A UTF-8 YAML file (errors.read_utf8: missing, binary, latin-1 refused in one line), parsed."""
    text = read_utf8(path, what)
    try:
        return yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise BiroInputError(f"{printable(path, limit=200)}: not valid YAML "
                             f"({printable(str(exc).splitlines()[0], limit=120)})") from None


def _num(section: dict, key: str, default: float, where: str, lo: float = 0.0) -> float:
    value = section.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or value < lo:
        raise BiroInputError(f"{where}: '{key}' must be a number >= {lo}, got {value!r}")
    return float(value)


def _flag(section: dict, key: str, default: bool, where: str) -> bool:
    value = section.get(key, default)
    if not isinstance(value, bool):
        raise BiroInputError(f"{where}: '{key}' must be true or false, got {value!r}")
    return value


def check_namespace(text: str | None, where: str) -> str:
    """A ROS namespace as `biro launch` takes it: '' / None (the root) or 'car2', 'fleet/car2'
    (a leading '/' is allowed); returns it without slashes at the ends; refuses anything rcl would."""
    if text is None:
        return ""
    if not isinstance(text, str):
        raise BiroInputError(f"{where}: namespace must be a string like 'car2', got {text!r}")
    ns = text.strip("/")
    if not ns:
        return ""
    for token in ns.split("/"):
        if not token or not (token[0].isalpha() or token[0] == "_") or not all(
                c.isascii() and (c.isalnum() or c == "_") for c in token):
            raise BiroInputError(f"{where}: {printable(text, limit=80)!s} is not a ROS namespace (letters, digits, "
                                 "'_', separated by '/', each part starting with a letter or '_')")
    return ns


def load_graph(path: str | Path = DEFAULT_GRAPH, override: dict | None = None) -> GraphConfig:
    """Read and check a launch YAML; `override` (the biro_launch section of --params) wins."""
    path = Path(path)
    data = _read_yaml(path, "launch file")
    if not isinstance(data, dict):
        raise BiroInputError(f"{path}: launch file must be a mapping with 'nodes'")
    for key, value in (override or {}).items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    unknown = set(data) - {"ros", "restart", "shutdown", "nodes", "namespace"}
    if unknown:
        raise BiroInputError(f"{path}: unknown section(s) {sorted(unknown)}")
    ros = data.get("ros") or {}
    restart = data.get("restart") or {}
    shutdown = data.get("shutdown") or {}
    rng = str(ros.get("discovery_range", "LOCALHOST")).upper()
    if rng not in DISCOVERY_RANGES:
        raise BiroInputError(f"{path}: ros.discovery_range must be one of {DISCOVERY_RANGES}, got {rng!r}")
    domain = ros.get("domain_id")
    if domain is not None and (isinstance(domain, bool) or not isinstance(domain, int) or not 0 <= domain <= 232):
        raise BiroInputError(f"{path}: ros.domain_id must be an integer 0..232 or null, got {domain!r}")
    peers = ros.get("static_peers") or []
    if not isinstance(peers, list):
        raise BiroInputError(f"{path}: ros.static_peers must be a list of hosts")
    heartbeat = _num(ros, "heartbeat_period_s", 0.1, f"{path}: ros")
    nodes_raw = data.get("nodes")
    if not isinstance(nodes_raw, list) or not nodes_raw:
        raise BiroInputError(f"{path}: 'nodes' must be a non-empty list")
    nodes: list[NodeSpec] = []
    names: set[str] = set()
    for i, raw in enumerate(nodes_raw):
        where = f"{path}: nodes[{i}]"
        if not isinstance(raw, dict):
            raise BiroInputError(f"{where}: must be a mapping with name and module")
        bad = set(raw) - {"name", "module", "params", "remaps", "required", "role", "parameters", "ready",
                          "run_state", "lifecycle", "resume"}
        if bad:
            raise BiroInputError(f"{where}: unknown key(s) {sorted(bad)}")
        name, module = raw.get("name"), raw.get("module")
        if not isinstance(name, str) or not name.isidentifier():
            raise BiroInputError(f"{where}: 'name' must be a valid ROS node name, got {name!r}")
        if name in names:
            raise BiroInputError(f"{where}: node name {name!r} used twice")
        names.add(name)
        if not isinstance(module, str) or not all(p.isidentifier() for p in module.split(".")):
            raise BiroInputError(f"{where}: 'module' must be a Python module path, got {module!r}")
        params = raw.get("params") or []
        params = [params] if isinstance(params, str) else params
        files = []
        for p in params:
            f = Path(p) if Path(p).is_absolute() else (path.parent / p)
            if not f.is_file():
                raise BiroInputError(f"{where}: parameter file {f} does not exist")
            files.append(f.resolve())
        remaps = raw.get("remaps") or {}
        if not isinstance(remaps, dict):
            raise BiroInputError(f"{where}: 'remaps' must be a mapping FROM: TO")
        role = raw.get("role", "") or ""
        if role not in ROLES:
            raise BiroInputError(f"{where}: 'role' must be one of {ROLES[1:]}, got {role!r}")
        ready = raw.get("ready", "started")
        if ready not in ("started", "subscribed"):
            raise BiroInputError(f"{where}: 'ready' must be 'started' or 'subscribed', got {ready!r}")
        overrides = raw.get("parameters") or {}
        if not isinstance(overrides, dict):
            raise BiroInputError(f"{where}: 'parameters' must be a mapping")
        lifecycle_node = raw.get("lifecycle", False)
        if not isinstance(lifecycle_node, bool):
            raise BiroInputError(f"{where}: 'lifecycle' must be true or false, got {lifecycle_node!r}")
        run_state = raw.get("run_state", "") or ""
        if not isinstance(run_state, str) or run_state and not run_state.isidentifier():
            raise BiroInputError(f"{where}: 'run_state' must be a parameter name, got {run_state!r}")
        resume_param = raw.get("resume", RESUME_PARAMS.get(str(module), "")) or ""
        if not isinstance(resume_param, str) or resume_param and not resume_param.isidentifier():
            raise BiroInputError(f"{where}: 'resume' must be a parameter name, got {resume_param!r}")
        nodes.append(NodeSpec(name=name, module=module, params=files, remaps={str(k): str(v) for k, v in
                              remaps.items()}, overrides=dict(overrides), required=bool(raw.get("required", True)),
                              role=role, ready=ready, run_state=run_state, lifecycle=lifecycle_node,
                              resume=resume_param))
    return GraphConfig(
        nodes=nodes, discovery_range=rng, static_peers=[str(p) for p in peers], domain_id=domain,
        heartbeat_period_s=heartbeat, max_restarts=int(_num(restart, "max_restarts", 3, f"{path}: restart")),
        window_s=_num(restart, "window_s", 60.0, f"{path}: restart"),
        backoff_s=_num(restart, "backoff_s", 0.5, f"{path}: restart"),
        backoff_max_s=_num(restart, "backoff_max_s", 2.0, f"{path}: restart"),
        standby=_flag(restart, "standby", True, f"{path}: restart"),
        standby_delay_s=_num(restart, "standby_delay_s", 5.0, f"{path}: restart"),
        standby_after_restart_s=_num(restart, "standby_after_restart_s", 0.5, f"{path}: restart"),
        drain_s=_num(shutdown, "drain_s", 1.0, f"{path}: shutdown"),
        sigint_timeout_s=_num(shutdown, "sigint_timeout_s", 5.0, f"{path}: shutdown"),
        sigterm_timeout_s=_num(shutdown, "sigterm_timeout_s", 3.0, f"{path}: shutdown"),
        startup_timeout_s=_num(restart, "startup_timeout_s", 30.0, f"{path}: restart"),
        replay_start_delay_s=_num(restart, "replay_start_delay_s", 3.0, f"{path}: restart"),
        source=path,
        namespace=check_namespace(data.get("namespace"), f"{path}: namespace"),
    )


def split_params_file(path: str | Path, workdir: Path) -> tuple[Path | None, dict]:
    """A --params FILE: ROS parameters for the nodes (`node: {ros__parameters: ...}` or `/**:`)
    plus an optional `biro_launch:` section overriding the graph YAML. Returns the ROS part as a
    file (None when empty) and the launch section."""
    path = Path(path)
    data = _read_yaml(path, "parameter file")
    if not isinstance(data, dict):
        raise BiroInputError(f"{path}: a parameter file must be a mapping of node names")
    launch = data.pop(LAUNCH_SECTION, None) or {}
    if not isinstance(launch, dict):
        raise BiroInputError(f"{path}: '{LAUNCH_SECTION}' must be a mapping (ros, restart, shutdown, nodes)")
    for key, value in data.items():
        if not isinstance(value, dict) or "ros__parameters" not in value:
            raise BiroInputError(f"{path}: entry {key!r} must be 'NODE: {{ros__parameters: {{...}}}}'")
    if not data:
        return None, launch
    out = workdir / "params-override.yaml"
    out.write_text(yaml.safe_dump(data))
    return out, launch


def _explicit_params(params_file: Path | None, node: str, namespace: str = "") -> set[str]:
    """Parameters that a --params file (as split_params_file wrote it) sets for `node` or `/**`."""
    if params_file is None:
        return set()
    data = yaml.safe_load(params_file.read_text()) or {}
    names: set[str] = set()
    keys = {node, "**", f"**/{node}"} | ({f"{namespace}/{node}", f"{namespace}/**"} if namespace else set())
    for key, value in data.items():
        if str(key).lstrip("/") in keys:
            names |= set((value or {}).get("ros__parameters") or {})
    return names


def namespaced_params_file(path: Path, namespace: str, workdir: Path) -> Path:
    """A copy of a parameter file for nodes under /NAMESPACE: rcl matches a namespaced node only by
    its full name (or a wildcard), so a plain `dynamics:` key becomes `/NAMESPACE/dynamics:`; keys
    that already start with '/' (`/**`, full names) are kept. Unchanged without a namespace."""
    if not namespace:
        return path
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        return path
    out = {(k if str(k).startswith("/") else f"/{namespace}/{k}"): v for k, v in data.items()}
    tag = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:10]  # one copy per file and namespace
    target = workdir / "params" / namespace.replace("/", "_") / f"{tag}_{path.name}"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(yaml.safe_dump(out, sort_keys=False))
    return target


def is_bag(path: Path) -> bool:
    """A rosbag2 bag: a folder with metadata.yaml or .mcap files, or a single .mcap file."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file() or any(path.glob("*.mcap"))
    return path.suffix == ".mcap"


def module_available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def plan(
    config: GraphConfig,
    *,
    replay: str | Path | None = None,
    rate: float = 1.0,
    record: str | Path | None = None,
    route: str | Path | None = None,
    params_override: Path | None = None,
    state_dir: Path | None = None,
    namespace: str | None = None,
    view: bool = False,
    available: Callable[[str], bool] = module_available,
    warn: Callable[[str], None] = print,
) -> list[NodeSpec]:
    """The processes to start for this command line (pure apart from `available`). In a replay,
    every node's `run_state` parameter points into `state_dir` (when given). A `route_consumer` node
    (the mpc advice) runs only with a route (`--route`), which it gets as its `route` parameter.
    `namespace` (--namespace) wins over the graph's `namespace:`; every node runs under it."""
    if not rate > 0 or rate != rate:
        raise BiroInputError(f"--rate must be > 0, got {rate}")
    ns = config.namespace if namespace is None else check_namespace(namespace, "--namespace")
    mode = "live"
    replay_path = None
    if replay is not None:
        replay_path = Path(replay).resolve()
        if not replay_path.exists():
            raise BiroInputError(f"--replay {replay}: no such file or bag")
        mode = "bag" if is_bag(replay_path) else "log"
    out: list[NodeSpec] = []
    for spec in config.nodes:
        s = replace(spec, params=list(spec.params), remaps=dict(spec.remaps), overrides=dict(spec.overrides),
                    namespace=ns)
        if params_override is not None:
            s.params.append(params_override)
        if s.role == "recorder":
            if record is None:
                continue
            Path(record).mkdir(parents=True, exist_ok=True)
            s.overrides["output_dir"] = str(Path(record).resolve())
        elif s.role == "can_source":
            if mode == "bag":
                continue
            if mode == "log":
                s.overrides.update(source="log", log_path=str(replay_path), rate=float(rate),
                                   start_delay_s=config.replay_start_delay_s)
                if s.resume and state_dir is not None:  # this run's own file (removed by launch() at a fresh start)
                    s.overrides[s.resume] = str(Path(state_dir).resolve() / f"{s.name}_resume.json")
        elif s.role == "view":
            if not view:
                continue  # the live view server runs only with --view
        elif s.role == "route_consumer":
            if route is None:
                continue
            s.overrides["route"] = str(Path(route).resolve())
        elif s.role == "bag_source":
            if mode != "bag":
                continue
            s.overrides.update(bag_path=str(replay_path), rate=float(rate), start_delay_s=config.replay_start_delay_s)
            s.required = True
            if s.resume and state_dir is not None:  # this run's own file (removed by launch() at a fresh start)
                s.overrides[s.resume] = str(Path(state_dir).resolve() / f"{s.name}_resume.json")
        if mode != "live":
            # Replay: everyone but the source runs on the ride's clock (/clock from the bridge's
            # bus time or the player's bag time), so their timers tick in ride time at any --rate.
            s.overrides["use_sim_time"] = s.role not in ("can_source", "bag_source")
            if s.run_state and state_dir is not None:
                s.overrides[s.run_state] = str(Path(state_dir).resolve() / f"{s.name}_state.json")
        if not available(s.module):
            if s.role in ("can_source", "bag_source") and mode != "live":
                raise BiroInputError(f"node {s.name}: module {s.module} is not installed; cannot replay {replay}")
            warn(f"[biro launch] skipping node {s.name}: module {s.module} is not installed")
            continue
        out.append(s)
    if not out:
        raise BiroInputError("no node of the graph can be started (none of their modules is installed)")
    return out


# Why the launcher gives its nodes a Fast DDS profile (issue 13): a reliable, volatile reader
# matched to a writer that is already publishing delivers nothing until a HEARTBEAT / ACKNACK / GAP
# exchange with that writer has told it which older samples to skip; the data received meanwhile
# is held back. Fast DDS sends periodic heartbeats every 3 s by default, and after a kill -9 (the
# dead reader still matched until its 20 s lease ends) that exchange failed again and again: a
# restarted dynamics node got no /biro/motor for 4-14 s, 2 restarts in 12 for over 20 s (UDP only
# as well as with shared memory), then the held samples in one burst. With the writers'
# heartbeat at 0.1 s, 12 restarts in 12 received within 3.2 s (docs/reliability.md). The cost is
# one small heartbeat per writer and reader every 0.1 s while samples are unacknowledged.
FASTDDS_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"  # Fast DDS 2.x (Jazzy); 3.x reads FASTDDS_DEFAULT_PROFILES_FILE
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by biro launch (biro_bringup/launcher.py): every node's reliable writers send a heartbeat
     every {period:g} s (Fast DDS default 3 s), so a reader that joins or rejoins gets data at once -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="biro_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>{sec}</sec><nanosec>{nanosec}</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
"""


def write_dds_profile(config: GraphConfig, folder: Path) -> Path | None:
    """The Fast DDS profile of the nodes (None when `ros.heartbeat_period_s` is 0: DDS defaults)."""
    period = config.heartbeat_period_s
    if not period > 0:
        return None
    sec = int(period)
    path = Path(folder) / "fastdds_profile.xml"
    path.write_text(FASTDDS_PROFILE.format(period=period, sec=sec, nanosec=int(round((period - sec) * 1e9))),
                    encoding="utf-8")
    return path


def child_environment(config: GraphConfig, log_dir: Path, base: dict[str, str] | None = None,
                      dds_profile: Path | None = None) -> dict[str, str]:
    """Environment of every node: DDS range from the graph YAML (LOCALHOST unless widened there),
    domain id, log folder, unbuffered output, and the launcher's Fast DDS profile (`dds_profile`)
    unless the environment already names one (the car's own configuration wins)."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = config.discovery_range
    if config.static_peers:
        env["ROS_STATIC_PEERS"] = ";".join(config.static_peers)
    else:
        env.pop("ROS_STATIC_PEERS", None)
    if config.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(config.domain_id)
    env.setdefault("ROS_DOMAIN_ID", "0")
    env["ROS_LOG_DIR"] = str(log_dir)
    env["PYTHONUNBUFFERED"] = "1"
    if dds_profile is not None and not env.get(FASTDDS_PROFILE_ENV) and not env.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        env[FASTDDS_PROFILE_ENV] = str(dds_profile)
    return env


def _set_pdeathsig() -> None:
    """In the child: get SIGTERM when the launcher dies, whatever killed it (Linux); SIGINT/SIGTERM
    stay pending until the node's run_node handles them (startup safe against a signal at any moment)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    block_stop_signals()


@dataclass
class Child:
    spec: NodeSpec
    proc: subprocess.Popen | None = None
    restarts: list[float] = field(default_factory=list)  # monotonic times of restarts
    next_start: float | None = None  # pending restart time
    state: str = "starting"  # running | restarting | exited | failed | done
    last_code: int | None = None
    standby: subprocess.Popen | None = None  # a warm standby of this node (imports done, not in the graph)
    standby_due: float | None = None  # when to prepare the next standby (monotonic)


class Supervisor:
    """Starts the planned nodes, restarts the ones that die (a required one that gives up stops the
    graph), keeps a warm standby per node for a fast restart, stops all on request."""

    def __init__(self, config: GraphConfig, specs: Sequence[NodeSpec], env: dict[str, str],
                 out: Callable[[str], None] | None = None, diagnostics: Any = None,
                 work_dir: Path | None = None) -> None:
        self.config = config
        self.children = [Child(s) for s in specs]
        self.env = env
        # where the nodes leave their module lists for their standbys (None: no standbys)
        self.preload_dir = Path(work_dir) / "preload" if work_dir is not None and config.standby else None
        if self.preload_dir is not None:
            self.preload_dir.mkdir(parents=True, exist_ok=True)
        self.out = out or (lambda text: print(text, flush=True))
        self.diag = diagnostics
        self.stop_requested = False
        self.exit_code = 0
        self._last_diag = 0.0

    # -- events ---------------------------------------------------------------------------
    def report(self, text: str, level: int = 0, child: Child | None = None) -> None:
        self.out(f"[biro launch] {text}")
        if self.diag is not None:
            self.diag.event(text, level, self.children)

    def _env(self, c: Child, **extra: str) -> dict[str, str]:
        env = dict(self.env)
        if self.preload_dir is not None:
            env[PRELOAD_ENV] = str(self.preload_dir / f"{c.spec.namespace.replace('/', '_')}_{c.spec.name}.modules")
        env.update(extra)
        return env

    def _spawn(self, c: Child) -> None:
        c.proc = subprocess.Popen(c.spec.command(), env=self._env(c), start_new_session=True,
                                  preexec_fn=_set_pdeathsig, stdin=subprocess.DEVNULL)
        self._started(c)

    def _started(self, c: Child, handed_over: bool = False) -> None:
        """A node runs. Its next standby is prepared `standby_delay_s` after a start from scratch (not
        competing with the node's own imports), but `standby_after_restart_s` after a hand-over: that
        node has nothing left to import, and a node killed again soon after (a second fault, a crash
        loop's next death) otherwise found its next standby not started or still importing: 7-23 s
        for such a second restart, docs/reliability.md)."""
        c.state = "running"
        c.next_start = None
        if self.preload_dir is not None and self._restartable(c) and c.standby is None:
            delay = self.config.standby_after_restart_s if handed_over else self.config.standby_delay_s
            c.standby_due = time.monotonic() + delay

    def _restartable(self, c: Child) -> bool:
        """Every node but a replay source that cannot resume (restarted, it would replay the ride again
        from its start: duplicates in the bag)."""
        return not (c.spec.role in ("can_source", "bag_source") and self._replaying(c)) or self._resumable(c)

    @staticmethod
    def _resumable(c: Child) -> bool:
        return bool(c.spec.resume and c.spec.overrides.get(c.spec.resume))

    def _spawn_standby(self, c: Child) -> None:
        """A warm standby: the node's process with its imports done, waiting on stdin (noderunner)."""
        try:
            c.standby = subprocess.Popen(c.spec.command(), env=self._env(c, **{STANDBY_ENV: "1"}),
                                         start_new_session=True, preexec_fn=_set_pdeathsig, stdin=subprocess.PIPE)
        except OSError as exc:
            self.out(f"[biro launch] no warm standby for {c.spec.name}: {exc}")
            c.standby = None
        c.standby_due = None
        if c.standby is not None:
            self.out(f"[biro launch] warm standby for {c.spec.name} prepared (pid {c.standby.pid})")

    def _take_standby(self, c: Child) -> bool:
        """Make the standby the node (True), if there is a live one."""
        sb, c.standby = c.standby, None
        if sb is None or sb.poll() is not None:
            return False
        try:
            sb.stdin.write(b"go\n")
            sb.stdin.close()
        except OSError:  # it died just now
            return False
        c.proc = sb
        self._started(c, handed_over=True)
        return True

    @staticmethod
    def _drop_standby(c: Child) -> None:
        sb, c.standby = c.standby, None
        if sb is not None and sb.poll() is None:
            try:
                sb.stdin.close()  # end of file: it exits 0 without joining the graph
            except OSError:
                pass

    def start(self) -> None:
        """Start every node; replay sources last, once the others are in the ROS graph (bounded
        by `startup_timeout_s`), so the start of a replay is not lost to slow-starting nodes. A
        lifecycle source (the CAN bridge) starts with the others but unconfigured; it is configured
        (buses open) meanwhile and activated once they are ready (biro_bringup.lifecycle)."""
        sources = [c for c in self.children if c.spec.role in ("can_source", "bag_source")]
        driven = [c for c in sources if self.diag is not None and c.spec.lifecycle]
        for c in driven:
            c.spec.overrides["autostart"] = False
            self._spawn(c)
            self.report(f"started {c.spec.name} (pid {c.proc.pid}): python -m {c.spec.module} (lifecycle: "
                        "unconfigured, activated once the others are ready)")
        for c in self.children:
            if c not in sources:
                self._spawn(c)
                self.report(f"started {c.spec.name} (pid {c.proc.pid}): python -m {c.spec.module}")
        others = {(c.spec.name, c.spec.namespace): c.spec.ready for c in self.children if c not in sources}

        def wait_for_consumers() -> None:
            if not (others and self.diag is not None):
                return
            t0 = time.monotonic()
            missing = self.diag.wait_for_nodes(others, self.config.startup_timeout_s,
                                               alive=lambda: not self.stop_requested and all(
                                                   c.proc.poll() is None for c in self.children if c.proc is not None))
            if missing and not self.stop_requested:
                self.report(f"{', '.join(missing)} not up after {time.monotonic() - t0:.1f} s; starting the "
                            "replay anyway", 1)

        for c in driven:
            try:
                lifecycle.activate_when_ready(self.diag.node, c.spec.name, wait_for_consumers,
                                              timeout_s=self.config.startup_timeout_s, report=self.report,
                                              namespace=c.spec.namespace)
            except lifecycle.LifecycleError as exc:  # it exits 2 on a bad configuration: step() stops the graph
                self.report(f"{c.spec.name}: {exc}", 2, c)
                if self._replaying(c):  # a replay source never activated never ends: stop, do not hang
                    self.exit_code = 1
                    self.stop_requested = True
                    self.report(f"{c.spec.name} could not be activated: stopping the replay", 2, c)
            c.spec.overrides["autostart"] = True  # a (live) restart configures and activates itself
            if self.stop_requested:
                return
        if not driven and sources:
            wait_for_consumers()
        for c in sources:
            if c in driven:
                continue
            if self.stop_requested:
                return
            self._spawn(c)
            self.report(f"started {c.spec.name} (pid {c.proc.pid}): python -m {c.spec.module}")

    # -- supervision ----------------------------------------------------------------------
    def step(self, now: float | None = None) -> bool:
        """Check children once; False when the graph is finished (replay ended or gave up)."""
        now = time.monotonic() if now is None else now
        for c in self.children:
            if c.state == "restarting" and c.next_start is not None and now >= c.next_start:
                self._restart(c)
            if c.standby is not None and c.standby.poll() is not None:  # a standby that died by itself
                c.standby = None
                c.standby_due = now + self.config.standby_delay_s
            if c.state == "running" and c.standby is None and c.standby_due is not None and now >= c.standby_due:
                self._spawn_standby(c)
            if c.state != "running" or c.proc is None:
                continue
            code = c.proc.poll()
            if code is None:
                continue
            c.last_code = code
            if c.spec.role in ("can_source", "bag_source") and code == 0 and self._replaying(c):
                c.state = "done"
                self.report(f"{c.spec.name} finished the replay; stopping the graph in {self.config.drain_s:g} s")
                return False
            why = _describe_exit(code)
            if c.spec.role in ("can_source", "bag_source") and self._replaying(c) and not self._resumable(c):
                # Restarting would replay the ride again from its start (duplicates in the bag).
                c.state = "failed"
                self.exit_code = 1
                self.report(f"{c.spec.name} {why} during the replay; not restarted: stopping the graph", 2, c)
                return False
            if code == 2:  # run_node's "bad configuration": restarting cannot help
                if not self._give_up(c, f"{c.spec.name} exited with code 2 (bad configuration, see its message "
                                     "above); not restarted"):
                    return False
                continue
            c.restarts = [t for t in c.restarts if now - t < self.config.window_s]
            if len(c.restarts) >= self.config.max_restarts:
                if not self._give_up(c, f"{c.spec.name} {why}; restarted {len(c.restarts)} times within "
                                     f"{self.config.window_s:g} s, giving up"):
                    return False
                continue
            # The first death in the window is restarted at once (a kill, an OOM: most likely a one-off);
            # then the back-off doubles (a crash loop still ends, by the limit above).
            delay = 0.0 if not c.restarts else min(self.config.backoff_s * 2 ** (len(c.restarts) - 1),
                                                   self.config.backoff_max_s)
            c.restarts.append(now)
            c.state = "restarting"
            c.next_start = now + delay
            how = ", warm standby" if c.standby is not None and c.standby.poll() is None else ""
            self.report(f"{c.spec.name} {why}; restarting in {delay:g} s "
                        f"(restart {len(c.restarts)}/{self.config.max_restarts}{how})", 2, c)
            if delay == 0.0:
                self._restart(c)
        if self.diag is not None and now - self._last_diag >= 1.0:
            self._last_diag = now
            self.diag.periodic(self.children)
        return True

    def _restart(self, c: Child) -> None:
        """Start the node again: hand over to its warm standby if it has a live one, else a new process."""
        if self._take_standby(c):
            how = "warm standby"
        else:
            self._spawn(c)
            how = "new process"
        self.report(f"restarted {c.spec.name} (pid {c.proc.pid}, {how}), restart {len(c.restarts)}/"
                    f"{self.config.max_restarts}", 1, c)

    def _give_up(self, c: Child, text: str) -> bool:
        """A node that cannot be restarted (bad configuration, crash loop): a required one stops the
        graph (False), one that is not required is left stopped and the graph goes on (True)."""
        c.state = "failed"
        self._drop_standby(c)
        c.standby_due = None
        if c.spec.required:
            self.exit_code = 1
            self.report(f"{text}: stopping the graph", 2, c)
            return False
        self.report(f"{text}; not required: the graph goes on without it", 2, c)
        return True

    def _replaying(self, c: Child) -> bool:
        o = c.spec.overrides
        return o.get("source") == "log" or bool(o.get("bag_path"))

    def run(self, poll_s: float = 0.05) -> int:
        """Supervise until stop is requested, the replay ends, or a required node gives up."""
        self.start()
        finished_by_source = False
        while not self.stop_requested:
            if not self.step():
                finished_by_source = self.exit_code == 0
                break
            time.sleep(poll_s)
        if finished_by_source:
            deadline = time.monotonic() + self.config.drain_s
            while time.monotonic() < deadline and not self.stop_requested:
                time.sleep(poll_s)
        self.shutdown()
        return self.exit_code

    def shutdown(self) -> None:
        """SIGINT to all, then SIGTERM, then SIGKILL, each after its timeout; reap everything.
        Standbys are told to go (end of their stdin: they exit 0 without joining the graph)."""
        standbys = [c.standby for c in self.children if c.standby is not None]
        for c in self.children:
            self._drop_standby(c)
            c.standby_due = None
        _reap_standbys(standbys)
        alive = [c for c in self.children if c.proc is not None and c.proc.poll() is None]
        for c in self.children:
            if c.state == "restarting":
                c.state = "exited"
        if not alive:
            return
        self.report(f"stopping {len(alive)} node(s): " + ", ".join(c.spec.name for c in alive))
        for sig, timeout in ((signal.SIGINT, self.config.sigint_timeout_s),
                             (signal.SIGTERM, self.config.sigterm_timeout_s), (signal.SIGKILL, 5.0)):
            alive = [c for c in alive if c.proc.poll() is None]
            if not alive:
                break
            if sig != signal.SIGINT:
                self.report(f"{', '.join(c.spec.name for c in alive)} still running: sending {sig.name}", 1)
            for c in alive:
                try:
                    os.killpg(c.proc.pid, sig)  # the node and anything it started
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(c.proc.poll() is None for c in alive):
                time.sleep(0.02)
        for c in self.children:
            if c.proc is not None:
                try:
                    c.last_code = c.proc.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    self.report(f"{c.spec.name} (pid {c.proc.pid}) did not exit even after SIGKILL", 2)
                if c.state == "running":
                    c.state = "exited"
        self.report("all nodes stopped")


def _reap_standbys(procs: Sequence[subprocess.Popen], timeout_s: float = 3.0) -> None:
    """Wait for standbys told to go; SIGKILL what is still there after `timeout_s` (a standby has no
    state to save and is not in the graph)."""
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=5.0)


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


class LaunchDiagnostics:
    """Publishes the launcher's view of every node on /diagnostics (optional: needs rclpy).

    One clock with the graph: live, arrays are stamped with wall time (ROS time); in a replay
    (`replay=True`) with the ride time of the latest /clock, which the launcher reads itself. Before
    the first /clock nothing is published; the events of that time are kept (the last
    MAX_HELD_EVENTS) and go out with the first stamped array. Status names carry the namespace."""

    MAX_HELD_EVENTS = 50

    def __init__(self, namespace: str = "", replay: bool = False) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._ctx = Context()
        rclpy.init(args=[], context=self._ctx, signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node("biro_launch", context=self._ctx, namespace=f"/{namespace}" if namespace
                                       else None)
        self._prefix = f"{namespace}/" if namespace else ""
        self._pub = self._node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._replay = replay
        self._clock: Any = None  # builtin_interfaces/Time of the latest /clock (replay)
        self._held: list[tuple[str, int]] = []
        self._executor = None
        if replay:
            from rosgraph_msgs.msg import Clock

            self._node.create_subscription(Clock, "/clock", self._on_clock, 10)
            self._executor = SingleThreadedExecutor(context=self._ctx)
            self._executor.add_node(self._node)

    @property
    def node(self) -> Any:
        """The launcher's own rclpy node (for service calls: lifecycle transitions)."""
        return self._node

    def _on_clock(self, msg: Any) -> None:
        self._clock = msg.clock

    def _stamp(self) -> Any:
        """The stamp for an array now (None: no ride time yet in a replay)."""
        if not self._replay:
            return self._node.get_clock().now().to_msg()
        for _ in range(20):  # take what /clock has delivered (the launcher does not spin otherwise)
            self._executor.spin_once(timeout_sec=0.0)
        return self._clock

    def _publish(self, children: Sequence[Child], event: str = "", level: int = 0) -> None:
        from biro_ros.diagnostics import array, status

        stamp = self._stamp()
        if stamp is None:
            if event:
                self._held = [*self._held, (event, level)][-self.MAX_HELD_EVENTS:]
            return
        levels = {"running": 0, "done": 0, "restarting": 1, "exited": 1, "failed": 2, "starting": 0}
        sts = []
        for c in children:
            lvl = levels.get(c.state, 1)
            if c.state in ("exited", "failed") and not c.spec.required:
                lvl = 1
            sts.append(status(f"{self._prefix}biro_launch: {c.spec.name}", lvl, c.state, {
                "module": c.spec.module, "pid": c.proc.pid if c.proc else "", "required": c.spec.required,
                "restarts": len(c.restarts), "last_exit_code": "" if c.last_code is None else c.last_code}))
        held, self._held = self._held, []
        for text, lvl in [*held, *([(event, level)] if event else [])]:
            sts.append(status(f"{self._prefix}biro_launch", lvl, text))
        self._pub.publish(array(stamp, *sts))

    def wait_for_nodes(self, ready: dict[tuple[str, str], str], timeout_s: float,
                       alive: Callable[[], bool]) -> list[str]:
        """Wait until every node ((name, namespace) -> how) is ready: in the ROS graph ("started")
        or also subscribed to a topic of ours ("subscribed": a node shows up before its __init__ has
        created its subscriptions, and what is published before they match is lost). A node of the
        same name in another namespace (another graph in the domain) does not count. Returns the
        nodes not ready at the timeout (or as soon as a child died: the supervisor handles that)."""
        deadline = time.monotonic() + timeout_s
        system = {"/clock", "/parameter_events", "/rosout"}
        while True:
            present = set(self._node.get_node_names_and_namespaces())
            missing = []
            for (name, namespace), how in ready.items():
                full_ns = f"/{namespace}" if namespace else "/"
                if (name, full_ns) not in present:
                    missing.append(name)
                elif how == "subscribed":
                    try:
                        subs = self._node.get_subscriber_names_and_types_by_node(name, full_ns)
                    except Exception:
                        subs = []
                    if not any(topic not in system for topic, _types in subs):
                        missing.append(name)
            if not missing or time.monotonic() > deadline or not alive():
                return missing
            time.sleep(0.1)

    def event(self, text: str, level: int, children: Sequence[Child]) -> None:
        self._publish(children, text, level)

    def periodic(self, children: Sequence[Child]) -> None:
        self._publish(children)

    def close(self) -> None:
        from rclpy.duration import Duration

        if self._executor is not None:
            self._executor.shutdown(timeout_sec=0.5)
        try:  # let the last events (e.g. "giving up") reach their subscribers before leaving
            self._pub.wait_for_all_acked(Duration(seconds=1.0))
        except Exception:
            pass
        self._node.destroy_node()
        self._ctx.try_shutdown()


def launch(
    *,
    graph: str | Path = DEFAULT_GRAPH,
    params: str | Path | None = None,
    replay: str | Path | None = None,
    rate: float = 1.0,
    record: str | Path | None = None,
    route: str | Path | None = None,
    diagnostics: bool = True,
    out: Callable[[str], None] | None = None,
    state_dir: str | Path | None = None,
    namespace: str | None = None,
    view: bool = False,
) -> int:
    """Run the graph until SIGINT/SIGTERM or the end of the replay; return the exit code.

    `state_dir`: where a replay's nodes keep their state (default: a new `run_state_<UTC time>`
    folder under `record`, else the temporary folder, removed at exit)."""
    workdir = Path(tempfile.mkdtemp(prefix="biro-launch-"))
    sup: Supervisor | None = None

    def _on_signal(signum: int, _frame: Any) -> None:
        if sup is None:  # before the graph runs: unwind, the finally below removes the temporary folder
            raise KeyboardInterrupt
        if not sup.stop_requested:
            sup.report(f"received {signal.Signals(signum).name}: shutting down")
        sup.stop_requested = True

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    diag = None
    try:
        override_file, override = (None, {})
        if params is not None:
            override_file, override = split_params_file(params, workdir)
        config = load_graph(graph, override)
        if state_dir is None and replay is not None:
            state_dir = (Path(record) / time.strftime("run_state_%Y%m%dT%H%M%S", time.gmtime())) if record \
                else workdir
        specs = plan(config, replay=replay, rate=rate, record=record, route=route, params_override=override_file,
                     state_dir=state_dir, namespace=namespace, view=view, warn=out or (lambda t: print(t, flush=True)))
        for spec in specs:  # a state file the user's --params names explicitly is kept
            if spec.run_state and spec.run_state in _explicit_params(override_file, spec.name, spec.namespace):
                spec.overrides.pop(spec.run_state, None)
            spec.params = [namespaced_params_file(f, spec.namespace, workdir) for f in spec.params]
        if state_dir is not None and any(s.run_state and s.run_state in s.overrides or s.resume and s.resume in
                                         s.overrides for s in specs):
            Path(state_dir).mkdir(parents=True, exist_ok=True)
        for spec in specs:  # a fresh replay starts at the log's start, whatever an interrupted earlier run left
            if spec.resume and spec.resume in spec.overrides:
                Path(spec.overrides[spec.resume]).unlink(missing_ok=True)
        log_dir = Path(os.environ["ROS_LOG_DIR"]) if os.environ.get("ROS_LOG_DIR") else (
            Path(record) / "log" if record else workdir / "log")
        log_dir.mkdir(parents=True, exist_ok=True)
        env = child_environment(config, log_dir, dds_profile=write_dds_profile(config, workdir))
        # The launcher's own rclpy (for /diagnostics) uses the same network settings as the nodes (not
        # the profile: Fast DDS reads it once per process, and the file goes with the temporary folder).
        for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_LOG_DIR"):
            os.environ[key] = env[key]
        if config.static_peers:
            os.environ["ROS_STATIC_PEERS"] = env["ROS_STATIC_PEERS"]
        if diagnostics:
            try:
                diag = LaunchDiagnostics(specs[0].namespace, replay=replay is not None)
            except Exception as exc:  # rclpy missing or broken: supervise anyway
                print(f"[biro launch] no /diagnostics from the launcher: {exc}", file=sys.stderr)
        sup = Supervisor(config, specs, env, out=out, diagnostics=diag, work_dir=workdir)
        mode = "live" if replay is None else f"replaying {replay} at {rate:g}x"
        if specs[0].namespace:
            mode += f", namespace /{specs[0].namespace}"
        sup.report(f"{mode}; DDS discovery {config.discovery_range}, domain {env['ROS_DOMAIN_ID']}, "
                   f"logs in {log_dir}")
        if config.discovery_range in ("SUBNET", "SYSTEM_DEFAULT") or config.static_peers:
            sup.report(f"WARNING: DDS is OPEN beyond this machine (discovery {config.discovery_range}"
                       f"{', static peers ' + ', '.join(config.static_peers) if config.static_peers else ''}): "
                       "every host on the network can read the car's topics and publish to them; "
                       "keep ros.discovery_range LOCALHOST on the car unless this is wanted", 2)
        return sup.run()
    except KeyboardInterrupt:
        return 130  # interrupted before the graph ran (128 + SIGINT)
    finally:
        if sup is not None:
            sup.stop_requested = True
            sup.shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
        if diag is not None:
            diag.close()
        shutil.rmtree(workdir, ignore_errors=True)
