"""`biro launch` and `biro export` (contract §6): argument parsing only, the work is elsewhere."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from biro_core.errors import BiroInputError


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
    parser.add_argument("--graph", metavar="FILE", default=None,
                        help="launch YAML listing the nodes (default: biro_bringup/config/graph.yaml)")


def run_launch(args: argparse.Namespace) -> int:
    from biro_bringup.launcher import DEFAULT_GRAPH, launch

    if args.params is not None and not Path(args.params).is_file():
        raise BiroInputError(f"--params {args.params}: no such file")
    if args.graph is not None and not Path(args.graph).is_file():
        raise BiroInputError(f"--graph {args.graph}: no such file")
    return launch(graph=args.graph or DEFAULT_GRAPH, params=args.params, replay=args.replay, rate=args.rate,
                  record=args.record)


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
