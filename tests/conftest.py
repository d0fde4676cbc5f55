"""Shared test helpers.

`wall(seconds)` is the only place a test's wall-clock limit is scaled: tests wait on events
(the expected output, a process's exit, a log line) and use a wall limit only as the point
where they give up, so the limits are generous and a slow machine can stretch all of them at
once with STAMPGEN_TEST_TIMEOUT_SCALE (e.g. 3 under valgrind or on an overloaded CI runner).
"""

from __future__ import annotations

import os

SCALE_ENV = "STAMPGEN_TEST_TIMEOUT_SCALE"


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
