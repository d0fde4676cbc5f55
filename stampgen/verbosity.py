"""How much a command says besides its result: -q/--quiet, normal, -v/--verbose.

The command line sets the level once (stampgen/cli.py adds both options to every command);
the code that prints a note, a progress bar or a summary line on stderr asks here. Errors and
warnings are never silenced: quiet drops what a script does not need, not what went wrong.
"""

from __future__ import annotations

import sys

QUIET, NORMAL, VERBOSE = -1, 0, 1
_level = NORMAL


def set_level(level: int) -> None:
    global _level
    _level = level


def level() -> int:
    return _level


def quiet() -> bool:
    return _level <= QUIET


def verbose() -> bool:
    return _level >= VERBOSE


def is_chatter(line: str) -> bool:
    """A stderr line quiet drops: anything but an error or a warning."""
    return not line.startswith(("stampgen: error", "stampgen: warning", "warning"))


def say(line: str) -> None:
    """A note, progress or summary line on stderr, unless quiet."""
    if not (quiet() and is_chatter(line)):
        print(line, file=sys.stderr, flush=True)


def detail(line: str) -> None:
    """A line only -v/--verbose shows."""
    if verbose():
        print(line, file=sys.stderr, flush=True)
