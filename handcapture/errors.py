"""Errors the user can act on.

`InputError` carries the one line the CLI prints for bad input (exit status 2): it names the file,
frame, camera or key at fault.  Anything else escaping a command is an internal error (exit 1).
"""

from __future__ import annotations


class InputError(Exception):
    """Bad input or usage: printed as one line, exit status 2, no traceback."""

    def __init__(self, message: str, *, path: str | None = None, where: str | None = None):
        parts = [p for p in (path, where) if p]
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class Cancelled(Exception):
    """The user stopped a long run (Ctrl-C, Esc); outputs are left as they were."""
