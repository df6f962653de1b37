"""`ros2 launch biro_bringup biro.launch.py` — the Biro graph for ROS 2 workspace users.

    ros2 launch biro_bringup biro.launch.py [replay:=ride.log|BAG] [rate:=10] [record:=DIR]
                                           [route:=ROUTE.csv] [namespace:=car2] [view:=true]

It mirrors `biro launch` by construction: the nodes, their parameter files, overrides (source=log,
rate, use_sim_time:=true for every node but the source in a replay, the recorder's output_dir,
the mpc's route), remaps and namespace come from biro_bringup/config/graph.yaml through the same
biro_bringup.launcher.load_graph and plan(). Each node runs as its package's console script (the
graph node name: `ros2 run biro_dynamics dynamics`). A parameter file of another package
(`../../biro_can_bridge/config/...`) is taken from that package's share directory when the
source-tree path does not exist (an isolated colcon install).

Not mirrored: the supervision (restarts, ordered shutdown, a replay source started last); the CAN
bridge therefore configures and activates itself (autostart), and waits start_delay_s.
"""

from __future__ import annotations

from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "replay": ("", "candump log or rosbag2 bag to play through the graph ('' = live: the car's CAN buses)"),
    "rate": ("1.0", "replay speed, x real time"),
    "record": ("", "folder for the ride bags ('' = no recorder)"),
    "route": ("", "route file (contract §8): starts the mpc advice"),
    "namespace": ("", "put every node and topic under /NAMESPACE (/diagnostics and /clock stay global)"),
    "view": ("false", "start the live view (Foxglove WebSocket server on 127.0.0.1:8765)"),
}


def _share_path(graph_dir: Path, param_file: str) -> str:
    """A graph.yaml parameter path, or the same file in its package's share directory (colcon)."""
    path = graph_dir / param_file
    if path.is_file() or Path(param_file).is_absolute():
        return str(path)
    parts = Path(param_file).parts
    ups = len([p for p in parts if p == ".."])
    if ups == 2 and len(parts) > 3:  # ../../<package>/<sub>/<file>
        from ament_index_python.packages import get_package_share_directory

        return str(Path(get_package_share_directory(parts[2])).joinpath(*parts[3:]))
    return str(path)


def node_kwargs(values: dict[str, str]) -> list[dict]:
    """The launch_ros Node arguments for these launch-argument values (pure: from graph.yaml + plan)."""
    import inspect

    import yaml

    from biro_bringup.launcher import DEFAULT_GRAPH, load_graph, plan

    raw = yaml.safe_load(DEFAULT_GRAPH.read_text())
    for node in raw["nodes"]:
        params = node.get("params") or []
        params = [params] if isinstance(params, str) else params
        node["params"] = [_share_path(DEFAULT_GRAPH.parent, p) for p in params]
    config = load_graph(DEFAULT_GRAPH, {"nodes": raw["nodes"]})
    want_view = str(values.get("view", "false")).lower() in ("1", "true", "yes")
    extra = {"view": want_view} if "view" in inspect.signature(plan).parameters else {}
    specs = plan(config, replay=values.get("replay") or None, rate=float(values.get("rate") or 1.0),
                 record=values.get("record") or None, route=values.get("route") or None,
                 namespace=values.get("namespace") or None, **extra)
    out = []
    for spec in specs:
        if spec.role == "view" and not want_view:
            continue
        out.append({
            "package": spec.module.split(".")[0],
            "executable": spec.name,  # the package's console script of that node (setup.cfg)
            "name": spec.name,
            "namespace": getattr(spec, "namespace", "") or "",
            "parameters": [*(str(p) for p in spec.params), dict(spec.overrides)],
            "remappings": list(spec.remaps.items()),
            "output": "screen",
        })
    return out


def _launch_setup(context, *args, **kwargs) -> list:
    values = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    return [Node(**kw) for kw in node_kwargs(values)]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()),
        OpaqueFunction(function=_launch_setup),
    ])
