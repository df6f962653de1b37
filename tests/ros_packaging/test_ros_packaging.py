"""Workspace-ready packages (issue 15 item 3), tested without colcon (not on this machine's index).

- every src/biro_* Python package has what colcon's ament_python build needs (package.xml, setup.py,
  setup.cfg, resource/<pkg>), and installs like colcon installs it (`setup.py install --prefix`):
  the package, its data, the ament index marker, package.xml, one executable per node in lib/<pkg>;
- package.xml names a rosdep key for every import the package's modules make (scanned, so a new
  import without a key fails here); -pip keys only where rosdep has no system package;
- each console script resolves to a callable, and each graph.yaml node is `ros2 run PKG NAME`;
- the plugin entry points of the setup.cfg files equal the root pyproject's (the venv install);
- the launch file (launch/launch_ros are not on PyPI either) is executed against recording
  stand-ins of the launch API and must produce graph.yaml's nodes, parameter files, use_sim_time in
  a replay, remaps and the namespace.
"""

from __future__ import annotations

import ast
import configparser
import importlib
import subprocess
import sys
import tomllib
import types
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"
PACKAGES = ["biro_core", "biro_ros", "biro_can_bridge", "biro_elevation", "biro_dynamics", "biro_mpc",
            "biro_predictor", "biro_fleet", "biro_bringup"]
GRAPH = SRC / "biro_bringup" / "config" / "graph.yaml"
LAUNCH_FILE = SRC / "biro_bringup" / "launch" / "biro.launch.py"
# import name -> rosdep key (rosdistro rosdep/python.yaml; the -pip ones have no system package there)
ROSDEP = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml", "can": "python3-can",
          "cantools": "python3-cantools-pip", "casadi": "casadi-pip", "filterpy": "python3-filterpy-pip",
          "rosbags": "python3-rosbags-pip", "matplotlib": "python3-matplotlib", "sklearn": "python3-sklearn",
          "openpyxl": "python3-openpyxl-pip", "tifffile": "python3-tifffile-pip", "msgpack": "python3-msgpack",
          "foxglove": "python3-foxglove-sdk-pip", "launch": "launch", "launch_ros": "launch_ros",
          "ament_index_python": "ament_index_python", "dask": "python3-dask-pip",
          "distributed": "python3-distributed-pip", "pyarrow": "python3-pyarrow-pip"}
ROS_IMPORTS = {"rclpy", "builtin_interfaces", "rcl_interfaces", "rosgraph_msgs", "lifecycle_msgs", "std_msgs"}


def _cfg(pkg: str) -> configparser.ConfigParser:
    cfg = configparser.ConfigParser()
    cfg.read(SRC / pkg / "setup.cfg")
    return cfg


def _entries(cfg: configparser.ConfigParser, group: str) -> dict[str, str]:
    if not cfg.has_option("options.entry_points", group):
        return {}
    lines = [x.strip() for x in cfg.get("options.entry_points", group).splitlines() if x.strip()]
    return {k.strip(): v.strip() for k, v in (x.split("=", 1) for x in lines)}


def _imports(pkg: str) -> set[str]:
    """Top-level modules the package's source imports (at any depth of the code)."""
    out: set[str] = set()
    for f in (SRC / pkg).rglob("*.py"):
        if f.name == "setup.py":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                out |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_has_what_colcon_needs_and_a_rosdep_key_per_import(pkg: str) -> None:
    catkin = pytest.importorskip("catkin_pkg.package", reason="catkin_pkg missing: run `make setup`")
    d = SRC / pkg
    for f in ("package.xml", "setup.py", "setup.cfg", f"resource/{pkg}"):
        assert (d / f).is_file(), f"{pkg}: {f} missing"
    xml = catkin.parse_package(str(d / "package.xml"))
    assert xml.name == pkg and [e.content for e in xml.exports if e.tagname == "build_type"] == ["ament_python"]
    assert "ament_python" in {b.name for b in xml.buildtool_depends}
    declared = {dep.name for dep in xml.exec_depends}
    stdlib = set(sys.stdlib_module_names)
    needed = set()
    for mod in _imports(pkg) - stdlib - {pkg}:
        if mod.startswith("biro_") or mod in ROS_IMPORTS or mod.endswith("_msgs"):
            needed.add(mod)
        else:
            assert mod in ROSDEP, f"{pkg} imports {mod}: add its rosdep key to ROSDEP and package.xml"
            needed.add(ROSDEP[mod])
    assert needed <= declared, f"{pkg}/package.xml lacks {sorted(needed - declared)}"
    cfg = _cfg(pkg)
    assert cfg.get("metadata", "name") == pkg
    assert cfg.get("install", "install_scripts") == f"$base/lib/{pkg}"  # where `ros2 run` looks
    listed = set(cfg.get("options", "packages").split())
    on_disk = {pkg + ("." + ".".join(p.parent.relative_to(d).parts) if p.parent != d else "")
               for p in d.rglob("__init__.py") if "__pycache__" not in p.parts}
    assert listed == on_disk, f"{pkg}/setup.cfg packages {sorted(listed)} != {sorted(on_disk)}"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_console_scripts_resolve_to_callables(pkg: str) -> None:
    pytest.importorskip("rclpy", reason="rclpy missing: run `make setup`")
    for name, target in _entries(_cfg(pkg), "console_scripts").items():
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), f"{pkg}: {name} = {target}"


def test_every_graph_node_is_ros2_run_package_name() -> None:
    for node in yaml.safe_load(GRAPH.read_text())["nodes"]:
        pkg = node["module"].split(".")[0]
        scripts = _entries(_cfg(pkg), "console_scripts")
        assert scripts.get(node["name"]) == f"{node['module']}:main", (pkg, node["name"], scripts)


def test_plugin_entry_points_match_the_root_pyproject() -> None:
    root = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    from_cfgs: dict[str, dict[str, str]] = {}
    for pkg in PACKAGES:
        cfg = _cfg(pkg)
        if cfg.has_section("options.entry_points"):
            for group in cfg.options("options.entry_points"):
                if group != "console_scripts":
                    from_cfgs.setdefault(group, {}).update(_entries(cfg, group))
    # entries of packages that have colcon files (a package without them fails the tests above)
    ours = {g: {k: v for k, v in items.items() if v.split(".")[0] in PACKAGES} for g, items in root.items()}
    assert from_cfgs == {g: items for g, items in ours.items() if items}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_installs_as_colcon_installs_it(pkg: str, tmp_path: Path) -> None:
    """What colcon's ament_python task runs, into a prefix of our own."""
    prefix, build = tmp_path / "install", tmp_path / "build"
    res = subprocess.run([sys.executable, "setup.py", "-q", "build", "--build-base", str(build), "install",
                          "--prefix", str(prefix), "--single-version-externally-managed", "--record",
                          str(tmp_path / "files.txt")], cwd=SRC / pkg, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    site = next(prefix.glob("lib/python3*/site-packages"))
    assert (site / pkg / "__init__.py").is_file()
    assert not (site / pkg / "setup.py").exists()  # the build script is not a module of the package
    assert (prefix / "share/ament_index/resource_index/packages" / pkg).is_file()
    assert (prefix / "share" / pkg / "package.xml").is_file()
    for name in _entries(_cfg(pkg), "console_scripts"):
        assert (prefix / "lib" / pkg / name).is_file(), f"ros2 run {pkg} {name}: no lib/{pkg}/{name}"
    if pkg == "biro_bringup":
        assert (prefix / "share/biro_bringup/launch/biro.launch.py").is_file()
        assert (site / "biro_bringup/config/graph.yaml").is_file()
    if pkg == "biro_can_bridge":
        assert (site / "biro_can_bridge/biro.dbc").is_file()
        assert (prefix / "share/biro_can_bridge/config/can_bridge.yaml").is_file()
    if pkg == "biro_core":
        assert (site / "biro_core/profiles/biro.yaml").is_file()


# ---- the launch file against recording stand-ins of the launch API -----------------------------

class _Recorder:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorder):
    def perform(self, context):  # the real one: the launch configuration's value in the context
        return context.launch_configurations[self.args[0]]


def _load_launch_file(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    fakes = {"launch": {"LaunchDescription": _Recorder},
             "launch.actions": {"DeclareLaunchArgument": _Recorder, "OpaqueFunction": _Recorder},
             "launch.substitutions": {"LaunchConfiguration": _LaunchConfiguration},
             "launch_ros": {}, "launch_ros.actions": {"Node": _Recorder}}
    for name, attrs in fakes.items():
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location("biro_launch_file", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _nodes(module: types.ModuleType, **values: str) -> dict[str, dict]:
    desc = module.generate_launch_description()
    entities = desc.args[0]
    declared = {e.args[0]: e.kwargs["default_value"] for e in entities if "default_value" in e.kwargs}
    assert set(declared) == {"replay", "rate", "record", "route", "namespace", "view"}
    opaque = next(e for e in entities if "function" in e.kwargs)
    context = types.SimpleNamespace(launch_configurations={**declared, **values})
    return {n.kwargs["name"]: n.kwargs for n in opaque.kwargs["function"](context)}


def test_launch_file_mirrors_graph_yaml(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    tree = ast.parse(LAUNCH_FILE.read_text())
    top = {n.module for n in tree.body if isinstance(n, ast.ImportFrom)}
    assert {"launch", "launch.actions", "launch.substitutions", "launch_ros.actions"} <= top
    module = _load_launch_file(monkeypatch)
    graph = {n["name"]: n for n in yaml.safe_load(GRAPH.read_text())["nodes"]}

    live = _nodes(module)
    always = {n for n, g in graph.items() if not g.get("role") or g.get("role") == "can_source"}
    assert set(live) == always  # no recorder, bag player, mpc or view unless asked for
    for name, kw in live.items():
        g = graph[name]
        assert (kw["package"], kw["executable"]) == (g["module"].split(".")[0], name)
        files = [Path(p).name for p in kw["parameters"][:-1]]
        want = g.get("params") or []
        assert files == [Path(p).name for p in ([want] if isinstance(want, str) else want)]
        assert all(Path(p).is_file() for p in kw["parameters"][:-1])
        assert kw["remappings"] == list((g.get("remaps") or {}).items())
        assert kw["namespace"] == "" and "use_sim_time" not in kw["parameters"][-1]
        for key, value in (g.get("parameters") or {}).items():
            assert kw["parameters"][-1][key] == value

    log = tmp_path / "ride.log"
    log.write_text("(1598522400.000000) can0 110#0000000000000000\n")
    replay = _nodes(module, replay=str(log), rate="10", record=str(tmp_path / "rides"), namespace="car2")
    assert set(replay) == always | {"recorder"}
    for name, kw in replay.items():
        overrides = kw["parameters"][-1]
        assert kw["namespace"] == "car2"
        assert overrides["use_sim_time"] is (graph[name].get("role") != "can_source")  # the source makes /clock
    bridge = replay["can_bridge"]["parameters"][-1]
    assert (bridge["source"], bridge["log_path"], bridge["rate"]) == ("log", str(log.resolve()), 10.0)
    assert replay["recorder"]["parameters"][-1]["output_dir"] == str((tmp_path / "rides").resolve())
