"""The `biro` command: one entry point, sub-commands loaded lazily so `biro dem` needs no CasADi."""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.metadata
import os
import sys

from biro_core.errors import BiroInputError, printable

# The core's own commands: name -> (module, one-line help). Each module defines add_arguments(parser)
# and run(args) -> int (or add_<name>_arguments / run_<name> when one module serves two commands).
# The packages above the core add theirs through the entry-point group `biro.commands` (pyproject.toml:
# name = module); such a module says its commands' help in a dict HELP. So the core names no module of
# theirs (biro_core imports no other biro_* package, not even by a string).
CORE_COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("biro_core.commands.simulate", "simulate a ride of the virtual car (contract §4)"),
    "diagnose": ("biro_core.commands.diagnose", "compare model and measurement, rank missing effects (§3)"),
    "fit": ("biro_core.commands.fit", "calibrate a profile's parameters on rides"),
    "import": ("biro_core.commands.import_ride", "convert real logs (TUM BMW i3, LeafSpy, any CSV) to telemetry CSV"),
    "table2": ("biro_core.commands.table2", "ingest paper Table 2, check it, fit motor losses and R_i"),
    "breakdown": ("biro_core.commands.breakdown", "energy by effect and the crew-mass study (paper Figs. 17-18)"),
    "coastdown": ("biro_core.commands.coastdown", "fit C_a and C_r on coast-down runs, σ and the runs to drive (§9)"),
    "effects": ("biro_core.commands.effects", "list the effect catalog: parameters, units, defaults, bounds (§2)"),
    "mpc": ("biro_core.commands.mpc", "eco-driving MPC in closed loop on the virtual car, PID beside it (§7)"),
    "predict": ("biro_core.commands.predict", "energy and range of a route before and while driving (§8)"),
}


COMMANDS_GROUP = "biro.commands"


@functools.cache
def commands() -> dict[str, tuple[str, str]]:
    """Every sub-command: the core's, then those registered by the packages above it (help from their HELP)."""
    table = dict(CORE_COMMANDS)
    for ep in sorted(importlib.metadata.entry_points(group=COMMANDS_GROUP), key=lambda e: e.name):
        if ep.name in table:
            continue
        try:
            help_text = getattr(importlib.import_module(ep.value), "HELP", {}).get(ep.name, "")
        except ImportError as exc:  # a package that cannot load here: the command says why when called
            help_text = f"(unavailable: {printable(exc, 120)})"
        table[ep.name] = (ep.value, help_text)
    return table


def _module(name: str):
    return importlib.import_module(commands()[name][0])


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
    for name, (_mod, help_text) in commands().items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only == name:
            mod = _module(name)
            adder = getattr(mod, f"add_{name}_arguments", None) or mod.add_arguments
            adder(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[0] if argv and argv[0] in commands() else None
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
