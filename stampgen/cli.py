"""Command line: parses options and delegates; no logic of its own lives here.

Each command imports its sub-package lazily so that `stampgen --help` starts fast.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from functools import wraps
from typing import Any, TypeVar

import click

from stampgen import __version__
from stampgen.errors import StampgenError

F = TypeVar("F", bound=Callable[..., Any])


def expected_errors(fn: F) -> F:
    """Turn a StampgenError into one line on stderr and its exit code (no traceback)."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except StampgenError as exc:
            click.echo(f"stampgen: error: {exc.message}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("stampgen: interrupted", err=True)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="stampgen")
def main() -> None:
    """stampgen: firmware for the Boe-Bot's BASIC Stamp 2, from control law to robot.

    \b
    Typical session:
      stampgen build --k1 1 --k2 10          design gains and tables, render PBASIC into firmware/
      stampgen tokenize firmware/X.bs2 --map  compile to the BS2's 2 KB EEPROM image
      stampgen emulate firmware/X.bs2         run it on a virtual BS2, DEBUG output on stdout
      stampgen simulate firmware/X.bs2 --world square
                                              drive a simulated Boe-Bot with the exact image
      stampgen flash firmware/X.bs2 --monitor download to a real Stamp and watch DEBUG

    Run `stampgen COMMAND --help` for each command's options.
    """


# ---- commands are registered below, one section per sub-package -----------------------------
