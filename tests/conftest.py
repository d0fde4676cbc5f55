"""Suite-wide rules: where the reference material is, what happens when it is not there, and
how long a test may wait.

Many tests check stampgen against Parallax's truth in `../shared` (the golden tokenizer corpus, the
DEBUG vectors, the specs). From an unpacked sdist or a lone checkout that folder is absent: the
tests of every module that reads it then skip, and say why. CI sets STAMPGEN_REQUIRE_SHARED=1,
which makes a missing folder an error before any test runs, so the corpus can never be skipped
there by accident.

`wall(seconds)` is the only place a test's wall-clock limit is scaled: tests wait on events
(the expected output, a process's exit, a log line) and use a wall limit only as the point
where they give up, so the limits are generous and a slow machine can stretch all of them at
once with STAMPGEN_TEST_TIMEOUT_SCALE (e.g. 3 under valgrind or on an overloaded CI runner).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REQUIRE_SHARED = "STAMPGEN_REQUIRE_SHARED"
SCALE_ENV = "STAMPGEN_TEST_TIMEOUT_SCALE"
_MISSING = f"needs the reference material ../shared, which is not beside this checkout ({SHARED})"


def _reads_shared(path: Path, cache: dict[Path, bool]) -> bool:
    """Whether a test module reads ../shared (every such module names the folder "shared")."""
    if path not in cache:
        try:
            cache[path] = '"shared"' in path.read_text(encoding="utf-8")
        except OSError:
            cache[path] = False
    return cache[path]


def pytest_report_header(config: pytest.Config) -> str:
    state = "found" if SHARED.is_dir() else "MISSING: the tests that read it skip"
    required = f" (required by ${REQUIRE_SHARED})" if os.environ.get(REQUIRE_SHARED) else ""
    return f"stampgen reference material {SHARED}: {state}{required}"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if (SHARED / "corpus").is_dir():
        return
    if os.environ.get(REQUIRE_SHARED):
        raise pytest.UsageError(f"${REQUIRE_SHARED} is set, but the suite {_MISSING}")
    cache: dict[Path, bool] = {}
    skip = pytest.mark.skip(reason=_MISSING)
    for item in items:
        if _reads_shared(Path(item.path), cache):
            item.add_marker(skip, append=False)  # before an empty-set skip


def timeout_scale(environ: os._Environ[str] | dict[str, str] = os.environ) -> float:
    """The factor from $STAMPGEN_TEST_TIMEOUT_SCALE (default 1); a bad value fails loudly."""
    text = environ.get(SCALE_ENV, "").strip()
    if not text:
        return 1.0
    try:
        scale = float(text)
    except ValueError:
        scale = 0.0
    if not scale > 0 or scale == float("inf"):
        raise ValueError(f"{SCALE_ENV}={text!r}: expected a positive number such as 2 or 0.5")
    return scale


def wall(seconds: float) -> float:
    """A wall-clock limit of `seconds`, scaled by $STAMPGEN_TEST_TIMEOUT_SCALE."""
    return seconds * timeout_scale()
