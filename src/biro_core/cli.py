"""The `biro` command: one entry point, sub-commands loaded lazily so `biro dem` needs no CasADi."""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import sys

from biro_core.errors import BiroInputError, printable

# name -> (module, one-line help). Each module defines add_arguments(parser) and run(args) -> int.
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("biro_core.commands.simulate", "simulate a ride of the virtual car (contract §4)"),
    "diagnose": ("biro_core.commands.diagnose", "compare model and measurement, rank missing effects (§3)"),
    "fit": ("biro_core.commands.fit", "calibrate a profile's parameters on rides"),
    "import": ("biro_core.commands.import_ride", "convert real logs (TUM BMW i3, LeafSpy, any CSV) to telemetry CSV"),
    "table2": ("biro_core.commands.table2", "ingest paper Table 2, check it, fit motor losses and R_i"),
    "breakdown": ("biro_core.commands.breakdown", "energy by effect and the crew-mass study (paper Figs. 17-18)"),
    "coastdown": ("biro_core.commands.coastdown", "fit C_a and C_r on coast-down runs, with σ and the runs to drive (§9)"),
    "effects": ("biro_core.commands.effects", "list the effect catalog: parameters, units, defaults, bounds (§2)"),
    "dem": ("biro_elevation.cli", "terrain height from elevation tiles (§5)"),
    "elevation": ("biro_elevation.cli", "fuse barometer, DEM and GNSS into altitude and slope (§5)"),
    "launch": ("biro_bringup.cli", "start the ROS 2 node graph, live or replaying a log or bag (§6)"),
    "export": ("biro_bringup.cli", "write a recorded bag as telemetry CSV (§6)"),
}


def _module(name: str):
    return importlib.import_module(COMMANDS[name][0])


def version() -> str:
    """The installed distribution's version (pyproject.toml), so `biro --version` names what is really run."""
    try:
        return importlib.metadata.version("biro")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (biro is not installed; `pip install -e .`)"


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="biro", description="Energy estimation for the Estrima Biro.")
    parser.add_argument("--version", action="version", version=f"biro {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_mod, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only == name:
            mod = _module(name)
            adder = getattr(mod, f"add_{name}_arguments", None) or mod.add_arguments
            adder(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[0] if argv and argv[0] in COMMANDS else None
    try:
        parser = build_parser(only=command)
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        mod = _module(args.command)
        runner = getattr(mod, f"run_{args.command}", None) or mod.run
        return int(runner(args) or 0)
    except BiroInputError as exc:
        return _refuse(command, str(exc))
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `biro diagnose ride.csv | head`: the reader left, not an error of ours
        sys.stderr.close()
        return 0
    except OSError as exc:  # a path the system refuses (a folder given as a file, no permission, disk full)
        where = f"{exc.filename}: " if exc.filename else ""
        return _refuse(command, f"{where}{exc.strerror or exc}")
    except UnicodeDecodeError as exc:  # a reader that forgot to say which file: still one line, exit 2
        return _refuse(command, f"an input is not UTF-8 text ({exc.reason} at byte {exc.start})")
    except Exception as exc:  # a bug of ours: one line that says so; BIRO_DEBUG=1 shows the traceback
        if os.environ.get("BIRO_DEBUG"):
            raise
        _refuse(command, f"internal error, please report it with the command line: {type(exc).__name__}: {exc} "
                "(BIRO_DEBUG=1 shows the traceback)")
        return 1


MESSAGE_LIMIT = 600  # characters of a one-line refusal


def _refuse(command: str | None, message: str) -> int:
    """Print `message` as one terminal-safe line on stderr (no control bytes, no line breaks); exit status 2."""
    print(printable(f"biro {command or ''}: {message}".replace("  ", " "), limit=MESSAGE_LIMIT), file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
