"""Errors that the command line turns into a one-line reason and exit status 2."""

from __future__ import annotations

from pathlib import Path


class BiroInputError(Exception):
    """Unusable input (file, parameter, option): the message names what and where."""


def printable(text: object, limit: int = 80) -> str:
    """`text` safe to show on a terminal: control bytes and undecodable bytes as escapes, cut to `limit`.

    A message that quotes a cell or a line of a binary file must never send raw control bytes
    (an escape sequence can clear or retitle the user's terminal).
    """
    if isinstance(text, bytes | bytearray):
        text = bytes(text).decode("utf-8", errors="backslashreplace")
    s = str(text)
    out = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in s)
    return out if len(out) <= limit else out[: limit - 1] + "…"


def read_utf8(path: object, what: str = "file") -> str:
    """The text of a UTF-8 file (a BOM tolerated), or a one-line BiroInputError naming the file.

    For files whose format is UTF-8 by definition (YAML profiles and parameter files, the Table 2
    CSV): a missing path, a folder, a binary or a latin-1 file is refused here, never a
    UnicodeDecodeError traceback or a half-decoded parse.
    """
    p = Path(str(path))
    where = printable(p, limit=200)
    if not p.exists():
        raise BiroInputError(f"{what} {where}: no such file")
    if p.is_dir():
        raise BiroInputError(f"{what} {where}: is a folder, not a file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise BiroInputError(f"{what} {where}: cannot read ({printable(exc.strerror or exc)})") from None
    if b"\x00" in raw:
        raise BiroInputError(f"{what} {where}: a binary file, not text")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise BiroInputError(
            f"{what} {where}, line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x}); save it as UTF-8"
        ) from None
