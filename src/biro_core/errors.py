"""Errors that the command line turns into a one-line reason and exit status 2."""

from __future__ import annotations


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
