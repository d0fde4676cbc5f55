"""The pytest plugin installed with stampgen (entry point `pytest11`): fixtures `bs2` and `boebot`.

    def test_hello(bs2):
        bs2.load("hello.bs2")                 # relative to the test file's folder
        bs2.wait_debug("Ready")
        bs2.send("21\\r")
        assert "42" in bs2.wait_debug("\\r")

`bs2` is a fresh virtual BS2 (stampgen.scenario.stamp.VirtualStamp); `boebot` the same with its
pins wired to a simulated Boe-Bot in the world "square" (`boebot.load(prog, world=...)` for
another). This module is loaded by every pytest session of an environment where stampgen is
installed, so it imports nothing of stampgen until a test asks for a fixture.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:  # pragma: no cover
    from stampgen.scenario.stamp import VirtualStamp


@pytest.fixture
def bs2(request: pytest.FixtureRequest) -> VirtualStamp:
    """A fresh virtual BS2 on virtual time: load(), run(), wait_debug(), send(), pin(n), ..."""
    from stampgen.scenario.stamp import VirtualStamp

    return VirtualStamp(base=request.path.parent)


@pytest.fixture
def boebot(request: pytest.FixtureRequest) -> VirtualStamp:
    """A virtual BS2 driving a simulated Boe-Bot (world "square" unless load() names one)."""
    from stampgen.scenario.stamp import VirtualStamp

    return VirtualStamp(base=request.path.parent, world="square")
