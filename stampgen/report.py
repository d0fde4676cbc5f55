"""One small object for everything a command says: results, notes, warnings, traces, progress.

The command layer (the modules `stampgen/cli.py` delegates to) receives a Reporter instead of
its own set of `echo`/`echo_err`/`note`/`trace`/`progress` callbacks; the library below it
returns values and raises errors, and takes a Reporter only where it reports while it works
(a flash's progress). `Reporter.click()` is the terminal's, `Reporter.quiet()` a script's, and a
test passes one that records (`Reporter(out=lines.append, err=errs.append)`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol


class Bar(Protocol):
    def update(self, n: int) -> None: ...


#: progress(total, label) -> a context manager whose value has update(n) (click.progressbar's)
Progress = Callable[[int, str], contextlib.AbstractContextManager[Any]]


class _NoBar:
    """A progress bar nobody watches (not on a terminal): also its own context manager."""

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def update(self, n: int) -> None:
        """Progress nobody watches."""


def no_progress(total: int, label: str) -> _NoBar:
    """A `Progress` that draws nothing, for runs off a terminal."""
    return _NoBar()


def _discard(text: str) -> None:
    """A message nobody reads."""


@dataclass(frozen=True)
class Reporter:
    """Where a command's output goes.

    `out` takes results (stdout: what a pipe wants), `err` everything about the run (stderr):
    notes and warnings prefixed the way every stampgen command prefixes them, and traces when
    `tracing`. `progress`, when given, draws bars; without it `bar` is a silent stand-in.
    """

    out: Callable[[str], None] = _discard
    err: Callable[[str], None] = _discard
    progress: Progress | None = None
    tracing: bool = False

    @classmethod
    def quiet(cls) -> Reporter:
        """Says nothing: for scripts that only want the return values."""
        return cls()

    @classmethod
    def click(cls, progress: Progress | None = None, tracing: bool = False) -> Reporter:
        """The terminal's: click.echo to stdout and stderr."""
        import click

        return cls(out=click.echo, err=lambda s: click.echo(s, err=True), progress=progress,
                   tracing=tracing)

    def result(self, text: str) -> None:
        self.out(text)

    def note(self, text: str) -> None:
        self.err(f"stampgen: note: {text}")

    def warning(self, text: str) -> None:
        self.err(f"stampgen: warning: {text}")

    def status(self, text: str) -> None:
        """A line about the run in the command's own words (`stampgen: monitoring ...`)."""
        self.err(f"stampgen: {text}")

    def trace(self, text: str) -> None:
        if self.tracing:
            self.err(text)

    @contextlib.contextmanager
    def bar(self, total: int, label: str) -> Iterator[Bar]:
        if self.progress is None:
            yield _NoBar()
            return
        with self.progress(total, label) as bar:
            yield bar
