"""The pytest plugin (entry point pytest11 -> stampgen.scenario.pytest_plugin), run by pytester
in inner pytest sessions, as a user's test suite would use it."""

from __future__ import annotations

import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

# pytester runs the inner sessions in this process and forgets the modules they imported;
# numpy cannot be imported twice in a process, so the machinery is imported here, once
import stampgen.scenario.stamp  # noqa: E402, F401
import stampgen.sim.loop  # noqa: E402, F401
import stampgen.sim.world  # noqa: E402, F401

pytest_plugins = ["pytester"]

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
CORPUS_FORWARD = Path(__file__).resolve().parents[1].parent / "shared" / "corpus" / (
    "boebot_forward.json"
)


def test_the_plugin_is_an_installed_entry_point() -> None:
    eps = entry_points(group="pytest11")
    assert any(ep.value == "stampgen.scenario.pytest_plugin" for ep in eps)


def test_importing_the_plugin_loads_no_stampgen_machinery() -> None:
    """Loaded by every pytest session of the environment: it must not import the VM, the
    tokenizer or numpy until a test asks for a fixture."""
    import subprocess

    code = (
        "import sys, stampgen.scenario.pytest_plugin\n"
        "heavy = [m for m in sys.modules if m.startswith(('stampgen.vm', 'stampgen.pbasic', "
        "'stampgen.sim', 'numpy'))]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_bs2_fixture_drives_a_program(pytester: pytest.Pytester) -> None:
    pytester.makefile(
        ".bs2",
        hello=HEAD + (
            "n VAR Word\nDEBUG \"Ready\", CR\nDO\n  DEBUGIN DEC n\n"
            "  DEBUG DEC n * 2, CR\n  PULSOUT 13, n\n  IF IN5 = 1 THEN HIGH 10 ELSE LOW 10\nLOOP\n"
        ),
    )
    pytester.makepyfile(
        """
        def test_round_trip(bs2):
            bs2.load("hello.bs2")
            assert bs2.wait_debug("Ready\\r") == "Ready\\r"
            bs2.send("21\\r")
            assert bs2.wait_debug("\\r") == "42\\r"
            bs2.run(0.01)
            assert bs2.pulses(13) == [42.0]          # PULSOUT 13, 21 -> 21 x 2 us
            assert bs2.pin(10).level == 0 and bs2.pin(10).is_output
            bs2.pin(5).set(1)
            bs2.send("1\\r")
            bs2.wait_debug("2\\r")
            bs2.run(0.01)
            assert bs2.pin(10).level == 1
            assert bs2.debug == b"Ready\\r42\\r2\\r"
            assert 0.02 < bs2.time < 0.05

        def test_ten_minutes_pass_at_once(bs2):
            bs2.load("hello.bs2")
            bs2.run(600)
            assert bs2.time >= 600 and bs2.text == "Ready\\r"

        def test_timeout_says_what_was_seen(bs2):
            bs2.load("hello.bs2")
            bs2.wait_debug("Welcome", timeout=0.5)

        def test_source_text_loads_too(bs2):
            bs2.load("' {$STAMP BS2}\\nDEBUG \\"hi\\"\\nEND\\n")
            assert bs2.wait_debug("hi") == "hi"
            bs2.run(1)
            assert bs2.stopped == "end"

        def test_a_broken_program_fails_in_one_line(bs2):
            bs2.load("' {$STAMP BS2}\\nGOTO nowhere\\n")
        """
    )
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=3, failed=2)
    result.stdout.fnmatch_lines(
        ["*AssertionError: expected DEBUG output containing 'Welcome' within 0.5 s; "
         "seen 'Ready\\r' (t = 0.500 s)",
         "*AssertionError: cannot load the program: 2:6: error *"]
    )
    assert "PBasicError" not in result.stdout.str()


def test_boebot_fixture_drives_in_a_world(pytester: pytest.Pytester) -> None:
    pytester.makefile(".toml", line="[start]\nx = 0\ny = 0\n[target]\nx = 50\ny = 0\n"
                                    "tolerance_cm = 2\n")
    pytester.makepyfile(
        f"""
        from pathlib import Path

        FORWARD = Path({str(CORPUS_FORWARD)!r})

        def test_reaches_the_line_target(boebot):
            boebot.load(FORWARD, world="line.toml")
            t = boebot.wait_reached(timeout=10)
            assert 4.8 < t < 5.0                       # 2 s beep + 48 of the 50 cm
            boebot.run(2)
            s = boebot.summary()
            assert s.reached and s.collisions == 0 and boebot.distance_to_target < 2

        def test_square_is_too_far(boebot):
            boebot.load(FORWARD)                       # world "square": target (100, 50)
            boebot.wait_reached(timeout=8)
        """
    )
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(
        ["*expected the robot within 3 cm of the target (100, 50) within 8 s; seen 70.*"]
    )


def test_a_suite_that_does_not_use_the_fixtures_is_untouched(pytester: pytest.Pytester) -> None:
    pytester.makepyfile("def test_plain():\n    assert 1 + 1 == 2\n")
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)


def test_own_fixture_named_bs2_wins(pytester: pytest.Pytester) -> None:
    """A project with its own `bs2` fixture keeps it (conftest fixtures override plugins)."""
    pytester.makeconftest("import pytest\n\n@pytest.fixture\ndef bs2():\n    return 'mine'\n")
    pytester.makepyfile("def test_mine(bs2):\n    assert bs2 == 'mine'\n")
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(passed=1)
