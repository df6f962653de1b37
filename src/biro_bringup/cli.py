"""`biro launch` and `biro export` (contract §6): argument parsing only, the work is elsewhere."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from biro_core.errors import BiroInputError, printable, read_utf8
from biro_core.routefile import read_route

# `biro` sub-commands of this module (entry-point group biro.commands in pyproject.toml): name -> help
HELP = {
    "launch": "start the ROS 2 node graph, live or replaying a log or bag (§6)",
    "export": "write a recorded bag as telemetry CSV (§6)",
}


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def add_launch_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--params", metavar="FILE", help="ROS parameter YAML applied to every node after its own "
                        "file; an optional 'biro_launch:' section overrides the launch YAML (docs/ros.md)")
    parser.add_argument("--replay", metavar="LOG_OR_BAG",
                        help="play a candump log (through the CAN bridge) or a rosbag2 bag through the graph; "
                        "exit when it ends")
    parser.add_argument("--rate", type=_rate, default=1.0, metavar="X", help="replay speed, x real time (default 1)")
    parser.add_argument("--record", metavar="DIR", help="record the rides as rosbag2 MCAP bags under DIR")
    parser.add_argument("--route", metavar="ROUTE.csv",
                        help="route file (contract §8): the mpc node advises along it (/biro/advice); without "
                        "it no advice is published")
    parser.add_argument("--namespace", metavar="NS", default=None,
                        help="put every node and topic under /NS (e.g. /car2/biro/energy); /diagnostics and /clock "
                        "stay global, so two graphs share a ROS domain without mixing (default: the graph's "
                        "'namespace:', else none)")
    parser.add_argument("--view", action="store_true",
                        help="start the live view: a Foxglove WebSocket server on 127.0.0.1:8765 (docs/view.md)")
    parser.add_argument("--graph", metavar="FILE", default=None,
                        help="launch YAML listing the nodes (default: biro_bringup/config/graph.yaml)")


def run_launch(args: argparse.Namespace) -> int:
    """Check every file the graph would read, then start it: a bad input is refused before any node runs."""
    from biro_bringup.launcher import DEFAULT_GRAPH, check_namespace, launch

    for opt, path in (("--params", args.params), ("--graph", args.graph)):
        if path is not None:
            read_utf8(path, opt)  # YAML is UTF-8: a binary or latin-1 file is one line, not a traceback
    if args.replay is not None:
        check_replay_source(args.replay)
    if args.route is not None:
        read_route(args.route)  # a route with no usable rows is refused here, before any node starts
    if args.namespace is not None:
        check_namespace(args.namespace, "--namespace")  # refused in one line before any node starts
    return launch(graph=args.graph or DEFAULT_GRAPH, params=args.params, replay=args.replay, rate=args.rate,
                  record=args.record, route=args.route, namespace=args.namespace, view=args.view)


CSV_SUFFIXES = (".csv", ".csv.gz", ".tsv", ".txt")
SNIFF_BYTES = 8192


def check_replay_source(text: str) -> Path:
    """`--replay` must be something the graph can play: a rosbag2 bag that the bag player opens and that
    holds messages, or a CAN log (candump .log, .asc, .blf) that holds at least one frame. Checked by
    opening it the way the player or the CAN bridge will, so that a wrong file is refused in one line
    before a node starts, not seconds later by a node in the running graph."""
    from biro_bringup.launcher import is_bag

    path = Path(text)
    where = f"--replay {printable(text, 200)}"
    if not path.exists():
        raise BiroInputError(f"{where}: no such file or bag")
    if is_bag(path):
        _check_bag(path, where)
        return path
    if path.is_dir():
        bags = sorted(p.name for p in path.iterdir() if p.is_dir() and is_bag(p))
        hint = f"; it holds {len(bags)} bag(s), give one: {printable(', '.join(bags[:3]), 160)}" if bags else ""
        raise BiroInputError(f"{where}: a folder that is not a rosbag2 bag (no metadata.yaml, no .mcap){hint}")
    from biro_can_bridge.logs import LOG_SUFFIXES, LogFrames, log_kind

    if log_kind(path) not in LOG_SUFFIXES:
        hint = ("; a telemetry CSV is not replayed through the graph: use `biro diagnose` or `biro elevation` on it"
                if path.name.lower().endswith(CSV_SUFFIXES) else "")
        raise BiroInputError(f"{where}: neither a CAN log (.log, .asc, .blf) nor a rosbag2 bag (.mcap, folder){hint}")
    if log_kind(path) == ".log" and path.suffix.lower() == ".log":
        with path.open("rb") as fh:
            if b"\x00" in fh.read(SNIFF_BYTES):
                raise BiroInputError(f"{where}: a binary file, not a candump text log")
    frames = LogFrames(path)
    for _frame in frames:
        return path  # one frame is enough: the bridge reports bad lines itself while it plays
    first = f" (first problem: {printable(frames.issues[0])})" if frames.issues else ""
    raise BiroInputError(f"{where}: no CAN frame in this log{first}")


def _check_bag(path: Path, where: str) -> None:
    """Open the bag as the player does (rosbags AnyReader, the project's message types); refuse an empty one."""
    from rosbags.highlevel import AnyReader

    from biro_bringup.bagio import typestore

    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            count = reader.message_count
    except Exception as exc:  # noqa: BLE001 - rosbags raises many types for a damaged or foreign bag
        why = f"{type(exc).__name__}: {printable(exc)}"
        raise BiroInputError(f"{where}: the bag player cannot open it ({why})") from None
    if count == 0:
        raise BiroInputError(f"{where}: the bag holds no messages")


def add_export_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", metavar="BAG", help="a rosbag2 bag recorded by the project (folder or .mcap)")
    parser.add_argument("--csv", metavar="OUT.csv", required=True, help="telemetry CSV v1 to write (contract §1)")
    parser.add_argument("--rate-hz", type=_rate, default=None,
                        help="output rate (default: the rows of the 50 Hz motor/battery stream)")


def run_export(args: argparse.Namespace) -> int:
    from biro_bringup.export import export_bag

    summary = export_bag(args.bag, args.csv, rate_hz=args.rate_hz)
    print(summary)
    return 0
