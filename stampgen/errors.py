"""The error types every part of stampgen raises for an *expected* failure.

The CLI turns a StampgenError into one line on stderr and its exit code; anything else is a bug
and is allowed to show a traceback.
"""

from __future__ import annotations


class StampgenError(Exception):
    """An expected failure: bad input, a missing device, a program that does not compile."""

    exit_code: int = 1

    def __init__(self, message: str, *, exit_code: int | None = None) -> None:
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code

    @property
    def message(self) -> str:
        return str(self.args[0]) if self.args else ""


class UsageError(StampgenError):
    """A bad option value or combination (exit code 2, like click's own usage errors)."""

    exit_code = 2
