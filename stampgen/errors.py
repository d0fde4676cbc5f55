"""The error types every part of stampgen raises for an *expected* failure.

Library errors speak of values and names (`k1 = 0: must be in (0, 100]`), never of command-line
options, and carry the name and value as fields. Each package has its own base class
(PBasicError, VMError, BridgeError, DesignError, WorldError), all StampgenErrors, so a script can
catch one package's failures or all of them. Exit codes and `--option` wording belong to the
command line alone: :mod:`stampgen.cli_errors` maps a class (and its fields) to both.
Anything that is not a StampgenError is a bug and is allowed to show a traceback.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any


class StampgenError(Exception):
    """An expected failure: bad input, a missing device, a program that does not compile.

    `name` is the parameter or field the error is about (`k1`, `link`), when there is one, and
    `value` what it held. The message either starts with the name, or, when it speaks of
    several (`names`), is a template with a `{name}` marker for each (values in it go through
    :func:`literal`, `{{` and `}}` being single braces); the command line spells the names as
    options (`--k1`) through :meth:`worded`.
    """

    def __init__(self, message: str, *, name: str | None = None, value: Any = None,
                 names: tuple[str, ...] = ()) -> None:
        self.name = name
        self.value = value
        self.names: tuple[str, ...] = names or ((name,) if name else ())
        self._template = message if names else None
        super().__init__(_fill(message, names, str) if names else message)

    @property
    def message(self) -> str:
        return str(self.args[0]) if self.args else ""

    def worded(self, spell: Callable[[str], str]) -> str:
        """The message with each name spelled by `spell` (the CLI: `k1` -> `--k1`)."""
        template = getattr(self, "_template", None)
        names = getattr(self, "names", ())
        if template is not None:
            return _fill(template, names, spell)
        name = getattr(self, "name", None)
        message = self.message
        if name and message.startswith(name) and message[len(name):][:1] in (" ", ":", ""):
            return spell(name) + message[len(name):]
        return message


def literal(text: object) -> str:
    """`text` for a template message: its braces doubled, so no `{name}` in a value (a path
    such as `a{link}`) is taken for a marker."""
    return str(text).replace("{", "{{").replace("}", "}}")


_MARKER = re.compile(r"\{\{|\}\}|\{(\w+)\}")


def _fill(template: str, names: tuple[str, ...], spell: Callable[[str], str]) -> str:
    """`{name}` -> spell(name) for the listed names, `{{` / `}}` -> one brace, all else kept."""

    def one(m: re.Match[str]) -> str:
        token, name = m.group(0), m.group(1)
        if name is None:
            return token[0]
        return spell(name) if name in names else token

    return _MARKER.sub(one, template)


class InvalidValue(StampgenError):
    """A value, or a combination of values, that the caller passed is refused.

    It is the caller's mistake, not a failure of a file, a device or a run: the command line
    reports it as a usage error (exit code 2). Package errors of this kind list it first among
    their bases (`class DesignValueError(InvalidValue, DesignError)`).
    """


class UsageError(InvalidValue):
    """A bad option value or combination, worded in the command line's own terms.

    Raised by the command layer (the modules the CLI calls), which may speak of options.
    """


class Interrupted(StampgenError):
    """The user stopped a long run (Ctrl-C) after it saved what it had: exit 130, like a shell."""
