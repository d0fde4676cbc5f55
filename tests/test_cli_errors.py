"""The CLI layer is the only place that knows exit codes and option names (issue 10 s4)."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

from stampgen import cli_errors
from stampgen.bridge import errors as bridge
from stampgen.cli import main
from stampgen.design.errors import DesignError, DesignValueError
from stampgen.errors import InvalidValue, StampgenError, UsageError
from stampgen.pbasic import PBasicError
from stampgen.scenario.parse import ScenarioError
from stampgen.sim.world import WorldError

#: the codes `flash --help` has documented since issue 5 (protocol.md section 5 + the port's)
DOCUMENTED = [
    (10, "The port does not exist or cannot be opened for a reason other than busy/permission."),
    (11, "Another program holds the port (exclusive lock failed, EBUSY, Windows 'Access is "
         "denied')."),
    (12, "The OS refused access to the device file (Linux: not in the dialout group)."),
    (13, "The port vanished while in use (USB cable pulled, virtual Stamp closed its end)."),
    (20, "Nothing came back at all: no BS2-family module or cable on the port."),
    (21, "Bytes are echoed but the Stamp never answers: unpowered, held in reset or damaged."),
    (22, "Every model was probed and none gave a reply in the table."),
    (23, "The Stamp on the port is not the model the program was compiled for."),
    (24, "The Stamp answered, but with a version or reply code not in the table (unknown "
         "firmware)."),
    (30, "A packet's echo differs from what was sent, or bytes follow its ACK (noise, 2nd "
         "talker)."),
    (31, "The Stamp answered a packet with NAK 0x01: checksum / communication error."),
    (32, "The Stamp answered a packet with NAK 0x02: EEPROM write error."),
    (33, "The Stamp answered a packet with a byte that is neither ACK nor a known NAK."),
    (34, "The packet was echoed but the ACK never came."),
    (35, "The packet (or part of it) was not echoed during the download."),
    (40, "More packets than the module's EEPROM holds."),
    (41, "An image file that is not a valid packets file, EEPROM image or corpus JSON."),
    (50, "monitor --until: the text did not come within --duration."),
]


def test_flash_help_lists_the_documented_codes_unchanged() -> None:
    assert list(cli_errors.EXIT_CODES) == DOCUMENTED
    text = CliRunner().invoke(main, ["flash", "--help"], terminal_width=100).output
    listed = [(int(m.group(1)), m.group(2)) for m in re.finditer(r"^ +(\d\d) +(\S.*)$", text, re.M)]
    assert [code for code, _ in listed] == [code for code, _ in DOCUMENTED]


@pytest.mark.parametrize(
    ("error", "code"),
    [
        (StampgenError("x"), 1),
        (PBasicError(110), 1),
        (WorldError("x"), 1),
        (DesignError("x"), 1),
        (DesignValueError("k1 = 0: x", name="k1"), 2),
        (UsageError("x"), 2),
        (ScenarioError("x"), 2),
        (bridge.BridgeError("x"), 9),
        (bridge.BridgeValueError("x"), 2),  # a value refused, even though a BridgeError
        (bridge.PortBusy("x"), 11),
        (bridge.BadImage("x"), 41),
    ],
)
def test_exit_code_of_each_class(error: StampgenError, code: int) -> None:
    assert cli_errors.exit_code(error) == code == cli_errors.exit_code(type(error))


def test_library_errors_carry_no_exit_code_and_subclass_per_package() -> None:
    for cls in (PBasicError, WorldError, DesignError, bridge.BridgeError, ScenarioError):
        assert issubclass(cls, StampgenError) and "exit_code" not in vars(cls)
    assert not hasattr(StampgenError("x"), "exit_code")
    assert issubclass(DesignValueError, InvalidValue) and issubclass(DesignValueError, DesignError)


def test_names_are_spelled_as_options_only_by_the_cli() -> None:
    one = DesignValueError("stop_radius_cm = 0.1: must be ...", name="stop_radius_cm", value=0.1)
    assert (one.name, one.value) == ("stop_radius_cm", 0.1)
    assert cli_errors.message(one) == "--stop-radius = 0.1: must be ..."
    two = DesignValueError("{k2} = 9 with {k1} = 1: up to 3 for this k1", name="k2",
                           names=("k2", "k1"))
    assert two.message == "k2 = 9 with k1 = 1: up to 3 for this k1"
    assert cli_errors.message(two) == "--k2 = 9 with --k1 = 1: up to 3 for this k1"
    # a message that does not start with its name is left as it is
    assert cli_errors.message(DesignError("k1x: y", name="k1")) == "k1x: y"
    assert cli_errors.message(StampgenError("{$STAMP} is {not} a field")) == (
        "{$STAMP} is {not} a field")


def test_bridge_value_errors_keep_their_cli_wording(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from stampgen.bridge.servers import _make_link, parse_host_port

    with pytest.raises(bridge.BridgeValueError) as exc:
        parse_host_port("localhost:http")
    assert exc.value.message.startswith("rfc2217 'localhost:http': expected [HOST:]PORT")
    assert cli_errors.message(exc.value).startswith("--rfc2217 'localhost:http': expected")
    (tmp_path / "taken").write_text("")
    with pytest.raises(bridge.BridgeValueError) as exc:
        _make_link(str(tmp_path / "taken"), "/dev/null", force=False)
    assert exc.value.name == "link" and "use force to replace it" in exc.value.message
    assert cli_errors.message(exc.value) == (
        f"--link {tmp_path / 'taken'}: a file is already there; use --force to replace it")


def test_values_with_braces_do_not_break_a_template(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Only the `{name}` markers are filled in: a path such as `a{b}` stays as it is (with
    str.format it raised KeyError, a traceback instead of the one-line error)."""
    from stampgen.bridge.servers import _make_link

    taken = tmp_path / "a{b}{link}"
    taken.write_text("")
    with pytest.raises(bridge.BridgeValueError) as exc:
        _make_link(str(taken), "/dev/null", force=False)
    assert cli_errors.message(exc.value) == (
        f"--link {tmp_path}/a{{b}}{{link}}: a file is already there; use --force to replace it")


def test_write_build_names_its_parameters(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from stampgen.design.plan import BuildOptions, build, write_build

    result = build(BuildOptions(timing="model"))
    (tmp_path / f"{result.name}.bs2").mkdir()
    with pytest.raises(DesignError) as exc:
        write_build(result, tmp_path)
    assert exc.value.message.endswith("exists and is not a file; choose another name or out_dir")
    assert cli_errors.message(exc.value).endswith("choose another --name or -o/--output")
    assert cli_errors.exit_code(exc.value) == 1


def test_literal_braces_in_a_template() -> None:
    from stampgen.errors import literal

    err = DesignError(f"{literal('x{k1}y{{')}: {{k1}} and {{z}}", names=("k1",))
    assert err.message == "x{k1}y{{: k1 and {z}"
    assert cli_errors.message(err) == "x{k1}y{{: --k1 and {z}"
