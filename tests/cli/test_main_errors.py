"""biro_core.cli.main turns every failure into one terminal-safe line: input errors exit 2, bugs exit 1."""

from __future__ import annotations

import types

import pytest

from biro_core import cli
from biro_core.errors import BiroInputError


def _command(monkeypatch, exc: BaseException):
    def run(_args):
        raise exc

    fake = types.SimpleNamespace(add_arguments=lambda _p: None, run=run)
    monkeypatch.setattr(cli, "_module", lambda _name: fake)


@pytest.mark.parametrize("exc,code,needle", [
    (BiroInputError("ride.csv, line 3: \x1b[2J is not a number\nsecond line"), 2, "\\x1b[2J is not a number\\nsecond"),
    (IsADirectoryError(21, "Is a directory", "/tmp/out"), 2, "/tmp/out: Is a directory"),
    (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), 2, "not UTF-8 text"),
    (ZeroDivisionError("float division by zero"), 1, "internal error"),
])
def test_failures_are_one_safe_line(monkeypatch, capsys, exc, code, needle):
    _command(monkeypatch, exc)
    assert cli.main(["effects"]) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("biro effects: ") and needle in err
    assert not any(ord(c) < 32 for c in err[:-1])


def test_debug_shows_the_traceback(monkeypatch):
    _command(monkeypatch, ZeroDivisionError("boom"))
    monkeypatch.setenv("BIRO_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        cli.main(["effects"])
