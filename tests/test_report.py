"""The command layer's one reporter: the prefixes every command has printed, traces on demand."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from stampgen.report import Reporter


def test_results_go_out_and_the_rest_to_err_with_the_usual_prefixes() -> None:
    out: list[str] = []
    err: list[str] = []
    report = Reporter(out=out.append, err=err.append)
    report.result("wrote x.bs2")
    report.note("n")
    report.warning("w")
    report.status("monitoring P at 9600 baud")
    report.trace("not shown: tracing is off")
    assert out == ["wrote x.bs2"]
    assert err == ["stampgen: note: n", "stampgen: warning: w",
                   "stampgen: monitoring P at 9600 baud"]


def test_traces_only_when_asked_and_quiet_says_nothing() -> None:
    err: list[str] = []
    Reporter(err=err.append, tracing=True).trace("-> 42")
    assert err == ["-> 42"]
    quiet = Reporter.quiet()
    quiet.warning("nobody hears this")  # and raises nothing
    with quiet.bar(10, "x") as bar:
        bar.update(10)


def test_bar_uses_the_given_progress() -> None:
    seen: list[tuple[str, int]] = []

    class Bar:
        def update(self, n: int) -> None:
            seen.append(("update", n))

    @contextlib.contextmanager
    def progress(total: int, label: str) -> Iterator[Bar]:
        seen.append((label, total))
        yield Bar()

    with Reporter(progress=progress).bar(3, "flash") as bar:
        bar.update(2)
    assert seen == [("flash", 3), ("update", 2)]
