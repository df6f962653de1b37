"""Every `biro` sub-command that reads a file, against every kind of input (issue 9, item 4).

Each cell either works (exit 0) or prints exactly one line on stderr and exits 2; never a traceback,
never a control byte on the terminal. Run with `-s` to see the matrix (command × input → exit code).
The commands run in-process through `biro_core.cli.main` (fast); `biro launch` gets a stand-in for the
graph so that a source it accepts starts nothing (what it refuses is refused before anything starts).
A few cells run again as real processes, to prove there is no traceback at the process level either.
"""

from __future__ import annotations

import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest

from biro_core.cli import main

INPUTS = ("csv", "bag", "mcap", "candump", "empty", "binary", "latin1", "nobag", "missing")

# command -> argv with {IN} the input and {OUT} a fresh output folder; a profile-taking command uses
# the simulated ride as its RIDE and the input as --profile.
COMMANDS: dict[str, list[str]] = {
    "simulate --cycle": ["simulate", "--cycle", "{IN}", "--csv", "{OUT}/s.csv", "--noise", "none"],
    "simulate --profile": ["simulate", "--cycle", "ece15", "--profile", "{IN}", "--csv", "{OUT}/s.csv"],
    "diagnose": ["diagnose", "{IN}", "--json", "{OUT}/d.json"],
    "diagnose --profile": ["diagnose", "{CSV}", "--profile", "{IN}"],
    "fit": ["fit", "{IN}", "--profile", "biro", "--free", "rolling.c_r", "--out", "{OUT}/p.yaml"],
    "fit --profile": ["fit", "{CSV}", "--profile", "{IN}", "--free", "rolling.c_r", "--out", "{OUT}/p.yaml"],
    "import": ["import", "{IN}", "--csv", "{OUT}/i.csv"],
    "import --preset tum": ["import", "{IN}", "--preset", "tum-bmw-i3", "--csv", "{OUT}/i.csv"],
    "import --preset leafspy": ["import", "{IN}", "--preset", "leafspy", "--csv", "{OUT}/i.csv"],
    "table2 --table": ["table2", "--table", "{IN}"],
    "breakdown --cycle": ["breakdown", "--cycle", "{IN}", "--crew", "80"],
    "effects --profile": ["effects", "--profile", "{IN}"],
    "dem --dem": ["dem", "49.8", "18.1", "--dem", "{IN}"],
    "elevation": ["elevation", "{IN}", "--csv", "{OUT}/e.csv"],
    "elevation --dem": ["elevation", "{CSV}", "--dem", "{IN}", "--csv", "{OUT}/e.csv"],
    "elevation --gpx": ["elevation", "{CSV}", "--gpx", "{IN}", "--csv", "{OUT}/e.csv"],
    "export": ["export", "{IN}", "--csv", "{OUT}/x.csv"],
    "launch --replay": ["launch", "--replay", "{IN}"],
    "launch --params": ["launch", "--params", "{IN}"],
    "launch --graph": ["launch", "--graph", "{IN}"],
    "coastdown": ["coastdown", "{IN}", "--json", "{OUT}/c.json"],
    "coastdown --profile": ["coastdown", "{CSV}", "--profile", "{IN}"],
}

# cells that must work (the rest may refuse, with one line and exit 2)
MUST_WORK = {
    ("simulate --cycle", "csv"), ("breakdown --cycle", "csv"), ("import", "csv"),
    ("launch --replay", "bag"), ("launch --replay", "mcap"), ("launch --replay", "candump"),
    ("export", "bag"), ("export", "mcap"),
    *((cmd, kind) for cmd in ("diagnose", "fit", "elevation") for kind in ("csv", "bag", "mcap", "candump")),
}
# cells that must refuse: a telemetry CSV is no replay source, a ride is no profile/table/DEM folder
MUST_REFUSE = {
    ("launch --replay", "csv"), ("table2 --table", "csv"), ("dem --dem", "csv"),
    *((cmd, kind) for cmd in COMMANDS for kind in ("empty", "binary", "latin1", "missing")
      if not cmd.startswith("launch --graph") or kind != "empty"),
}
MUST_REFUSE -= {("launch --params", "empty")}  # an empty parameter file is a valid, empty YAML

# known failures in readers owned by another helper: (command, input) -> reason (xfail, strict)
KNOWN: dict[tuple[str, str], str] = {}

CONTROL_OK = {"\n"}


def control_chars(text: str) -> list[str]:
    return [repr(c) for c in text if unicodedata.category(c) in ("Cc", "Cf") and c not in CONTROL_OK]


class _FakeGraph:
    """Stands in for biro_bringup.launcher.launch: runs the launcher's own checks that come before any node
    starts (parameter file, launch YAML, plan of the nodes), then records that the graph would start."""

    def __init__(self, workdir: Path) -> None:
        self.calls: list[dict] = []
        self.workdir = workdir

    def __call__(self, *, graph, params=None, replay=None, rate=1.0, record=None, **kwargs) -> int:
        from biro_bringup import launcher

        override_file, override = launcher.split_params_file(params, self.workdir) if params else (None, {})
        config = launcher.load_graph(graph, override)
        launcher.plan(config, replay=replay, rate=rate, record=record, params_override=override_file,
                      warn=lambda _text: None)
        self.calls.append({"graph": graph, "params": params, "replay": replay})
        return 0


RESULTS: dict[tuple[str, str], str] = {}


def _argv(cmd: str, kind: str, inputs: dict[str, Path], out: Path) -> list[str]:
    return [a.replace("{IN}", str(inputs[kind])).replace("{OUT}", str(out)).replace("{CSV}", str(inputs["csv"]))
            for a in COMMANDS[cmd]]


@pytest.fixture(scope="module", autouse=True)
def _print_matrix():
    yield
    if RESULTS:
        width = max(len(c) for c in COMMANDS)
        print("\n\ncommand × input -> exit code (0 works, 2 one-line refusal; 1 = internal error, TB = traceback)")
        print(f"{'':<{width}}  " + " ".join(f"{k:>7}" for k in INPUTS))
        for cmd in COMMANDS:
            print(f"{cmd:<{width}}  " + " ".join(f"{RESULTS.get((cmd, k), '-'):>7}" for k in INPUTS))


CELLS = [
    pytest.param(cmd, kind, id=f"{cmd.replace(' ', '')}-{kind}",
                 marks=[pytest.mark.xfail(strict=True, reason=KNOWN[(cmd, kind)])] if (cmd, kind) in KNOWN else [])
    for cmd in COMMANDS for kind in INPUTS
]


@pytest.mark.parametrize("cmd,kind", CELLS)
def test_cell(cmd, kind, cli_inputs, tmp_path, capsys, monkeypatch):
    fake = _FakeGraph(tmp_path)
    import biro_bringup.launcher

    monkeypatch.setattr(biro_bringup.launcher, "launch", fake)
    argv = _argv(cmd, kind, cli_inputs, tmp_path)
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse: usage errors are not what this matrix is about
        rc = f"exit{exc.code}"
    except BaseException as exc:
        RESULTS[(cmd, kind)] = "TB"
        raise AssertionError(f"biro {' '.join(argv)}: traceback {type(exc).__name__}: {exc}") from exc
    cap = capsys.readouterr()
    RESULTS[(cmd, kind)] = str(rc)
    assert not control_chars(cap.out + cap.err), f"control bytes in the output: {control_chars(cap.out + cap.err)}"
    assert "Traceback" not in cap.err
    assert rc in (0, 2), f"exit {rc}: {cap.err[-500:]}"
    if rc == 2:
        lines = cap.err.strip().splitlines()
        assert len(lines) == 1, f"{len(lines)} lines on stderr: {cap.err[-800:]}"
        assert lines[0].startswith("biro ")
        assert not fake.calls, "a refused replay or parameter file started the graph"
    if (cmd, kind) in MUST_WORK:
        assert rc == 0, cap.err
    if (cmd, kind) in MUST_REFUSE:
        assert rc == 2, f"accepted: {cap.out[-300:]}"
    if cmd.startswith("launch") and rc == 0:
        assert len(fake.calls) == 1


# A few cells as real processes: the entry point itself never shows a traceback either.
PROCESS_CELLS = [("diagnose", "binary"), ("table2 --table", "latin1"), ("launch --replay", "csv"),
                 ("launch --params", "latin1"), ("simulate --profile", "binary"), ("export", "nobag")]


@pytest.mark.parametrize("cmd,kind", PROCESS_CELLS, ids=[f"{c.replace(' ', '')}-{k}" for c, k in PROCESS_CELLS])
def test_process_cell(cmd, kind, cli_inputs, tmp_path):
    argv = _argv(cmd, kind, cli_inputs, tmp_path)
    r = subprocess.run([sys.executable, "-m", "biro_core.cli", *argv], capture_output=True, timeout=120)
    err = r.stderr.decode("utf-8", errors="backslashreplace")
    assert r.returncode == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not control_chars(err + r.stdout.decode("utf-8", errors="backslashreplace"))


# Outputs the system refuses (a folder as the file, a folder that does not exist): one line, exit 2.
OUTPUT_CELLS = {
    "simulate --csv FOLDER": ["simulate", "--cycle", "ece15", "--noise", "none", "--csv", "{OUT}"],
    "export --csv FOLDER": ["export", "{BAG}", "--csv", "{OUT}"],
    "diagnose --json NO/DIR": ["diagnose", "{CSV}", "--json", "{OUT}/no/such/d.json"],
    "table2 --json NO/DIR": ["table2", "--json", "{OUT}/no/such/t.json"],
}


@pytest.mark.parametrize("name", list(OUTPUT_CELLS))
def test_unwritable_output_is_one_line(name, cli_inputs, tmp_path, capsys):
    argv = [a.replace("{OUT}", str(tmp_path)).replace("{CSV}", str(cli_inputs["csv"]))
            .replace("{BAG}", str(cli_inputs["bag"])) for a in OUTPUT_CELLS[name]]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path) in err[0], err
    assert f"/.{tmp_path.name}." not in err[0], "names the writer's temporary file instead of the output"
