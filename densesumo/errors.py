"""Errors a user can make (a bad argument, a missing file): the CLI prints them as one line and exits 2.

Anything else is a bug and shows its traceback; ``densesumo --debug COMMAND`` shows tracebacks always.
"""

from __future__ import annotations


class UserError(ValueError):
    """Something the user asked for cannot be done; the message says what, which value and what to do."""


class Stopped(KeyboardInterrupt):
    """A command stopped by a signal (SIGTERM; Ctrl-C is a plain ``KeyboardInterrupt``): the CLI says so in one
    line and exits 128 + the signal's number, after the command has cleaned up (workers stopped, checkpoint
    written)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum
