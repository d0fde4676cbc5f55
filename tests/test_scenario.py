"""`stampgen test`: scenario files parsed key by key, run on the virtual BS2 in virtual time.

Expected timings come from the BS2's own: PULSOUT n is n × 2 µs, PAUSE n is n ms, a DEBUG byte
takes 1.04 ms at 9600 baud; the robot runs come from the corpus' RBB forward run (122 loops of
24.6 ms at full speed: ~50 cm straight ahead).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main
from stampgen.cli_errors import exit_code
from stampgen.scenario.parse import KeyLines, ScenarioError, load_scenario, parse_scenario, unescape
from stampgen.scenario.runner import run_scenario

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
FORWARD = CORPUS / "boebot_forward.json"
LINE_WORLD = "[start]\nx = 0\ny = 0\n[target]\nx = 50\ny = 0\ntolerance_cm = 2\n"


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def write(tmp_path: Path, body: str, program: str | None = None, name: str = "s.toml") -> Path:
    """A scenario file (and its program prog.bs2, when given as source) in tmp_path."""
    if program is not None:
        (tmp_path / "prog.bs2").write_text(HEAD + program)
    path = tmp_path / name
    path.write_text(body)
    return path


def outcome(tmp_path: Path, program: str, steps: str, head: str = "") -> tuple[str | None, float]:
    """Run a scenario: (its failure line or None, its virtual seconds)."""
    path = write(tmp_path, f'program = "prog.bs2"\n{head}{steps}', program)
    result = run_scenario(load_scenario(path))
    return (result.failure.line(result.origin) if result.failure else None), result.virtual_s


# ---- parsing -----------------------------------------------------------------------------------


def test_key_lines_find_top_keys_steps_and_inline_tables() -> None:
    text = (
        'program = "a.bs2"\n'  # 1
        "# comment\n"  # 2
        "timeout = 2\n"  # 3
        "[[step]]\n"  # 4
        'wait_debug = "x"\n'  # 5
        "[[step]]\n"  # 6
        "set_pin = { pin = 5, level = 0 }\n"  # 7
        "[step.expect_pulse]\n"  # 8
        "pin = 3\n"  # 9
    )
    lines = KeyLines(text)
    assert lines.of("program") == 1 and lines.of("timeout") == 3
    assert lines.of("step[1]") == 4 and lines.of("step[1].wait_debug") == 5
    assert lines.of("step[2].set_pin.level") == 7  # inline table: the line of set_pin
    assert lines.of("step[2].expect_pulse.pin") == 9
    assert lines.of("nowhere") == 1


def test_unescape_gives_bytes() -> None:
    assert unescape("42\\r") == b"42\r"
    assert unescape("a\\x0D\\xffb\\\\") == b"a\r\xffb\\"
    assert unescape("\r\n\u00e9") == b"\r\n\xe9"  # a TOML basic string's escapes, already done
    with pytest.raises(ValueError, match=r"unknown escape \\q"):
        unescape("\\q")
    with pytest.raises(ValueError, match="is not a byte"):
        unescape("\u20ac")


def test_parse_a_full_scenario() -> None:
    text = (
        'program = "hello.bs2"\ntimeout = 2.5\nfail_debug = ["Error", \'Oops\\x21\']\n'
        'world = "square"\nrobot = "noisy"\n'
        '[[step]]\nwait_debug = "Ready"\ntimeout = 9\n'
        "[[step]]\nsend = '42\\r'\n"
        "[[step]]\nset_pin = { pin = 5, level = -1 }\n"
        "[[step]]\nwait = 0.5\n"
        "[[step]]\nexpect_pin = { pin = 10, level = 1 }\n"
        "[[step]]\nexpect_pulse = { pin = 13, min_us = 1600, max_us = 1800 }\n"
        "[[step]]\nexpect_reached = {}\n"
        '[[step]]\nfail_debug = "Overflow"\n'
    )
    sc = parse_scenario(text, "t.toml", Path("/x"))
    assert sc.program == "/x/hello.bs2" and sc.timeout == 2.5 and sc.name == "t"
    assert sc.fail_debug == (b"Error", b"Oops!") and (sc.world, sc.robot) == ("square", "noisy")
    kinds = [(s.number, s.kind, s.timeout, s.line) for s in sc.steps]
    assert kinds[:3] == [(1, "wait_debug", 9.0, 6), (2, "send", 2.5, 9), (3, "set_pin", 2.5, 11)]
    assert sc.steps[1].value == b"42\r"
    assert sc.steps[5].value == {"pin": 13, "min_us": 1600.0, "max_us": 1800.0}
    assert sc.steps[6].value == {"within_cm": None}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("timeout = 1\n", "t.toml:1: program: missing (the .bs2 source or image to run)"),
        ('program = "p.bs2"\nfoo = 1\n[[step]]\nwait = 1\n',
         "t.toml:2: foo: unknown key (allowed: fail_debug, name, program, robot, step, "
         "timeout, world)"),
        ('program = "p.bs2"\n', "t.toml:1: step: missing: give at least one [[step]]"),
        ('program = "p.bs2"\ntimeout = 0\n[[step]]\nwait = 1\n',
         "t.toml:2: timeout: must be a finite number > 0, got 0"),
        ('program = "p.bs2"\n[[step]]\nwait = 1\n[[step]]\nsend = "a"\nwait = 2\n',
         "t.toml:4: step[2]: needs exactly one of wait_debug, send, set_pin, wait, expect_pin, "
         "expect_pulse, expect_reached, fail_debug (got send, wait)"),
        ('program = "p.bs2"\n[[step]]\nwait = 1\n[[step]]\n\nset_pin = { pin = 5, level = 2 }\n',
         "t.toml:6: step[2].set_pin.level: must be an integer -1..1, got 2"),
        ('program = "p.bs2"\n[[step]]\nexpect_pin = { pin = 16, level = 0 }\n',
         "t.toml:3: step[1].expect_pin.pin: must be an integer 0..15, got 16"),
        ('program = "p.bs2"\n[[step]]\nexpect_pin = { level = 0 }\n',
         "t.toml:3: step[1].expect_pin.pin: missing"),
        ('program = "p.bs2"\n[[step]]\nexpect_pulse = { pin = 1, min_us = 9, max_us = 3 }\n',
         "t.toml:3: step[1].expect_pulse.max_us: must be >= min_us (9), got 3"),
        ('program = "p.bs2"\n[[step]]\nexpect_reached = { within_cm = 3 }\n',
         "t.toml:3: step[1].expect_reached: needs world = ... (a robot that can reach a "
         "target)"),
        ('program = "p.bs2"\n[[step]]\nsend = \'\\q\'\n',
         "t.toml:3: step[1].send: unknown escape \\q (allowed: \\r \\n \\t \\\\ \\0 \\xNN)"),
        ('program = "p.bs2"\n[[step]]\nsend = 42\n', "t.toml:3: step[1].send: must be a string, "
                                                     "got int"),
        ('program = "p.bs2"\n[[step]]\nsend = "a"\ntimeout = 3\n',
         "t.toml:4: step[1].timeout: a send step does not wait: no timeout"),
        ('program = "p.bs2"\nrobot = "ideal"\n[[step]]\nwait = 1\n',
         "t.toml:2: robot: only with world (the robot drives in it)"),
        ('program = "p.bs2"\nfail_debug = [""]\n[[step]]\nwait = 1\n',
         "t.toml:2: fail_debug[0]: must not be empty"),
        ('program = "p.bs2"\n[step]\nwait = 1\n',
         "t.toml:2: step: must be [[step]] tables (an array), got a table"),
        ('program = "p.bs2"\nworld = "square"\n[[step]]\nexpect_reached = true\n',
         "t.toml:4: step[1].expect_reached: must be an inline table { } of within_cm, got a "
         "boolean"),
    ],
)
def test_invalid_scenarios_name_line_and_key(text: str, message: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, "t.toml")
    assert err.value.message == message and exit_code(err.value) == 2


def test_toml_syntax_error_names_line_and_column() -> None:
    with pytest.raises(ScenarioError, match=r"^t\.toml:3:8: invalid TOML: "):
        parse_scenario('program = "p.bs2"\n[[step]]\nwait = \n', "t.toml")


def test_load_checks_the_files_it_names(tmp_path: Path) -> None:
    path = write(tmp_path, '# x\nprogram = "missing.bs2"\n[[step]]\nwait = 1\n')
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert err.value.message == f"{path}:2: program: no such file: {tmp_path}/missing.bs2"
    path = write(tmp_path, 'program = "prog.bs2"\nworld = "mars"\n[[step]]\nwait = 1\n', "END\n")
    with pytest.raises(ScenarioError,
                       match=r"s\.toml:2: world: mars: no such file, and not a bundled world"):
        load_scenario(path)
    path = write(tmp_path, 'program = "prog.bs2"\nworld = "square"\nrobot = "bot.toml"\n'
                           "[[step]]\nwait = 1\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert err.value.message == (
        f"{path}:3: robot: {tmp_path}/bot.toml: no such file"
    )
    (tmp_path / "w.toml").write_text(LINE_WORLD)  # a world file beside the scenario
    path = write(tmp_path, 'program = "prog.bs2"\nworld = "w.toml"\n[[step]]\nwait = 1\n')
    assert load_scenario(path).world == str(tmp_path / "w.toml")


# ---- running -----------------------------------------------------------------------------------

ECHO_P10 = "DO\n  IF IN5 = 1 THEN HIGH 10 ELSE LOW 10\nLOOP\n"


def test_set_pin_drives_an_input_and_expect_pin_reads_the_output(tmp_path: Path) -> None:
    """The program copies IN5 to P10: undriven, P5 reads 0; set to 1 it reads 1; let go, 0."""
    steps = (
        "[[step]]\nwait = 0.01\n[[step]]\nexpect_pin = { pin = 10, level = 0 }\n"
        "[[step]]\nset_pin = { pin = 5, level = 1 }\n[[step]]\nwait = 0.01\n"
        "[[step]]\nexpect_pin = { pin = 10, level = 1 }\n"
        "[[step]]\nset_pin = { pin = 5, level = -1 }\n[[step]]\nwait = 0.01\n"
        "[[step]]\nexpect_pin = { pin = 10, level = 0 }\n"
    )
    assert outcome(tmp_path, ECHO_P10, steps)[0] is None
    failing = "[[step]]\nwait = 0.01\n[[step]]\nexpect_pin = { pin = 10, level = 1 }\n"
    line, _ = outcome(tmp_path, ECHO_P10, failing)
    assert line == (
        f"{tmp_path}/s.toml: step 2 (expect_pin): expected P10 = 1; seen P10 = 0 (output) "
        "(t = 0.010 s)"
    )
    line, _ = outcome(tmp_path, ECHO_P10, "[[step]]\nexpect_pin = { pin = 5, level = 1 }\n")
    assert "seen P5 = 0 (input, not driven)" in line


def test_expect_pulse_checks_the_next_pulsout_width(tmp_path: Path) -> None:
    """PULSOUT 13, 850 is 850 × 2 µs = 1700 µs wide, one every ~20 ms."""
    servo = "DO\n  PULSOUT 13, 850\n  PAUSE 20\nLOOP\n"
    ok = "[[step]]\nexpect_pulse = { pin = 13, min_us = 1600, max_us = 1800 }\n"
    assert outcome(tmp_path, servo, ok)[0] is None
    narrow = "[[step]]\nexpect_pulse = { pin = 13, min_us = 1000, max_us = 1200 }\n"
    line, _ = outcome(tmp_path, servo, narrow)
    assert line.endswith(
        "step 1 (expect_pulse): expected a PULSOUT on P13 of 1000..1200 µs within 5 s; "
        "seen 1700 µs (t = 0.000 s)"
    )
    line, _ = outcome(tmp_path, servo, "[[step]]\nexpect_pulse = { pin = 12 }\ntimeout = 0.5\n")
    assert line.endswith("seen no PULSOUT on P12 (t = 0.500 s)")


def test_wait_and_wait_debug_in_virtual_time(tmp_path: Path) -> None:
    """"go" is matched the moment its "o" starts: 1.04 ms (10 bits at 9600 baud) after the
    "g", sent at once. "A" comes after PAUSE 1000, so a 0.05 s wait for it after a 0.9 s wait
    fails at 0.001 + 0.9 + 0.05 = 0.951 s, a 0.2 s one passes; the failure shows the DEBUG
    output since the last match."""
    prog = 'DEBUG "go", CR\nPAUSE 1000\nDEBUG "A"\nEND\n'
    late = '[[step]]\nwait_debug = "go"\n[[step]]\nwait = 0.9\n' \
           '[[step]]\nwait_debug = "A"\ntimeout = 0.05\n'
    line, _ = outcome(tmp_path, prog, late)
    assert line.endswith(
        "step 3 (wait_debug): expected DEBUG output containing 'A' within 0.05 s; "
        "seen '\\r' (t = 0.951 s)"
    )  # "go" was matched; the CR after it is what came since
    assert outcome(tmp_path, prog, late.replace("0.05", "0.2"))[0] is None


def test_a_ten_minute_scenario_runs_in_virtual_time(tmp_path: Path) -> None:
    """Ten PAUSE 60000s (10 minutes of virtual time), then "done"."""
    prog = 'i VAR Byte\nFOR i = 1 TO 10\n  PAUSE 60000\nNEXT\nDEBUG "done"\nEND\n'
    line, virtual = outcome(tmp_path, prog, '[[step]]\nwait_debug = "done"\ntimeout = 700\n')
    assert line is None and 600.0 <= virtual < 600.1


def test_wait_debug_sees_the_program_end(tmp_path: Path) -> None:
    line, _ = outcome(tmp_path, 'DEBUG "bye"\nEND\n', '[[step]]\nwait_debug = "hi"\n')
    assert line.endswith("seen the program ended (END) (t = 5.000 s)")


def test_fail_debug_from_the_start_and_from_a_step(tmp_path: Path) -> None:
    prog = 'DEBUG "Ready", CR\nPAUSE 100\nDEBUG "Error 7", CR\nPAUSE 100\nEND\n'
    line, _ = outcome(tmp_path, prog, "[[step]]\nwait = 1\n", head='fail_debug = "Error"\n')
    # "Ready\r" is 6 bytes from t = 0, then PAUSE 100: "r" of "Error" is the 3rd byte after
    assert line.startswith(f"{tmp_path}/s.toml: step 1 (wait): expected no 'Error' in the DEBUG "
                           "output (fail_debug); seen 'Ready\\rError' (t = 0.1")
    # watched from step 2 on, after the text was already sent: it does not count
    steps = '[[step]]\nwait = 0.5\n[[step]]\nfail_debug = "Error"\n[[step]]\nwait = 1\n'
    assert outcome(tmp_path, prog, steps)[0] is None
    steps = '[[step]]\nfail_debug = "Error"\n[[step]]\nwait_debug = "never"\n'
    line, _ = outcome(tmp_path, prog, steps)
    assert "step 2 (wait_debug): expected no 'Error' in the DEBUG output" in line


def test_a_crash_fails_the_step_it_happens_in(tmp_path: Path) -> None:
    crash = "DO\n WRITE 2046, 255\n WRITE 2045, 255\nLOOP\n"  # overwrites its own first opcode
    line, _ = outcome(tmp_path, crash, "[[step]]\nwait = 1\n")
    assert "step 1 (wait): expected a running program; seen the program crashed (" in line


def test_a_program_that_does_not_compile_fails_at_step_0(tmp_path: Path) -> None:
    line, _ = outcome(tmp_path, "GOTO nowhere\n", "[[step]]\nwait = 1\n")
    assert line.startswith(f"{tmp_path}/s.toml: step 0 (program): expected a program that loads; "
                           f"seen {tmp_path}/prog.bs2:3:")


def test_expect_reached_with_the_robot_in_a_world(tmp_path: Path) -> None:
    """RBB's forward run (a 2 s FREQOUT, then 122 loops of 24.6 ms = 3.0 s at full speed) ends
    ~50 cm ahead: the line world's target (50, 0) ± 2 cm is reached after ~48/50 of the drive,
    at ~4.9 s; square's (100, 50) is not (sqrt(50² + 50²) ≈ 70.7 cm off)."""
    (tmp_path / "line.toml").write_text(LINE_WORLD)
    body = f'program = "{FORWARD}"\nworld = "line.toml"\n[[step]]\nexpect_reached = {{}}\n'
    result = run_scenario(load_scenario(write(tmp_path, body)))
    assert result.passed and 4.8 < result.virtual_s < 5.0
    body = f'program = "{FORWARD}"\nworld = "square"\n[[step]]\nexpect_reached = {{}}\n' \
           "timeout = 10\n"
    result = run_scenario(load_scenario(write(tmp_path, body)))
    assert result.failure is not None and result.failure.step == 1
    assert result.failure.expected == (
        "the robot within 3 cm of the target (100, 50) within 10 s"
    )
    assert result.failure.seen.startswith("70.") and result.failure.t_s == 10.0


def test_a_pressed_whisker_wins_over_the_simulated_one(tmp_path: Path) -> None:
    """With a world, P5 is the left whisker (1 = free in open space); set_pin overrides it."""
    prog = "DO\n  IF IN5 = 0 THEN HIGH 10 ELSE LOW 10\nLOOP\n"
    steps = (
        '[[step]]\nwait = 0.01\n[[step]]\nexpect_pin = { pin = 10, level = 0 }\n'
        '[[step]]\nset_pin = { pin = 5, level = 0 }\n[[step]]\nwait = 0.01\n'
        '[[step]]\nexpect_pin = { pin = 10, level = 1 }\n'
    )
    assert outcome(tmp_path, prog, steps, head='world = "square"\n')[0] is None


# ---- the command ------------------------------------------------------------------------------


def test_command_exit_codes_report_and_junit(tmp_path: Path) -> None:
    ok = write(tmp_path, 'program = "prog.bs2"\n[[step]]\nwait_debug = "hi"\n', 'DEBUG "hi"\n',
               name="ok.toml")
    bad = write(tmp_path, 'program = "prog.bs2"\n[[step]]\nwait_debug = "yo"\ntimeout = 1\n',
                name="bad.toml")
    junit = tmp_path / "out" / "report.xml"
    code, out, err = run("test", str(ok), "--junit", str(junit))
    assert code == 0 and err == ""
    assert out.splitlines()[-1] == "1 scenario: 1 passed, 0 failed"
    code, out, _ = run("test", str(bad), str(ok), "--jobs", "2", "--junit", str(junit))
    lines = out.splitlines()
    assert code == 1 and lines[0].startswith(f"FAIL {bad}: 0/1 steps")
    assert lines[1] == (
        f"{bad}: step 1 (wait_debug): expected DEBUG output containing 'yo' within 1 s; "
        "seen the program ended (END) (t = 1.000 s)"
    )
    assert lines[2].startswith(f"PASS {ok}: 1/1 steps") and lines[3] == (
        "2 scenarios: 1 passed, 1 failed"
    )
    root = ET.parse(junit).getroot()
    suite = root.find("testsuite")
    assert suite is not None and (suite.get("tests"), suite.get("failures")) == ("2", "1")
    cases = suite.findall("testcase")
    assert [(c.get("name"), c.get("file")) for c in cases] == [("bad", str(bad)), ("ok", str(ok))]
    fail = cases[0].find("failure")
    assert fail is not None and fail.get("message") == lines[1]
    assert cases[1].find("failure") is None and cases[1].findtext("system-out").startswith("hi")


def test_command_invalid_files_exit_2_and_run_nothing(tmp_path: Path) -> None:
    ok = write(tmp_path, 'program = "prog.bs2"\n[[step]]\nwait = 1\n', "END\n", name="ok.toml")
    bad = write(tmp_path, 'program = "prog.bs2"\n[[step]]\nwait = "1"\n', name="bad.toml")
    code, out, err = run("test", str(ok), str(bad))
    assert code == 2 and out == ""
    assert err == f"stampgen: error: {bad}:3: step[1].wait: must be a number, got a string\n"
    code, _, err = run("test")
    assert code == 2 and err.startswith("stampgen: error: give one or more SCENARIO.toml")
    code, _, err = run("test", str(tmp_path / "none.toml"))
    assert code == 2 and "none.toml: cannot read" in err


def test_help_scenario_documents_every_step_kind() -> None:
    from stampgen.scenario.parse import STEP_KINDS

    code, out, _ = run("test", "--help-scenario")
    assert code == 0 and out.startswith("A scenario is a TOML file.")
    for kind in (*STEP_KINDS, "program", "timeout", "world", "robot"):
        assert f"{kind} = " in out
    code, out, _ = run("test", "--help")
    assert code == 0 and "Examples:" in out and "--junit" in out


def test_machine_says_until_when_it_waits_for_input() -> None:
    """The bench's jump over input waits rests on this: DEBUGIN waits for ever, SERIN 16 with a
    500 ms timeout until 500 ms after the wait began; a program that is not waiting: None."""
    from stampgen.pbasic import tokenize
    from stampgen.vm.machine import Machine, StopReason

    m = Machine(bytes(tokenize(HEAD + "n VAR Byte\nDEBUGIN DEC n\n").eeprom))
    assert m.input_wait_until_us is None  # not run yet
    assert m.run(until_us=10_000) is StopReason.INPUT and m.input_wait_until_us == float("inf")
    m.feed_input(b"5\r")
    assert m.run(until_us=20_000) is StopReason.END and m.input_wait_until_us is None
    m = Machine(bytes(tokenize(HEAD + "n VAR Byte\nSERIN 16, 84, 500, nope, [DEC n]\nnope:\n"
                                "PAUSE 1000\n").eeprom))
    assert m.run(until_us=10_000) is StopReason.INPUT
    start = m.input_wait_until_us
    assert start is not None and 500_000 <= start < 510_000  # begun within the first 10 ms
