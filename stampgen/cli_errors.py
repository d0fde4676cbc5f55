"""How the command line reports a library error: its exit code and its `--option` wording.

The library raises errors that speak of values and names and choose no exit code; this module
is the one place that maps an error class to a code (most specific class first, through the
class's MRO) and a field name to the option that sets it. `flash --help` lists the bridge's
codes from the same table, so the help cannot drift from what the command does.
"""

from __future__ import annotations

import functools

from stampgen.bridge import errors as bridge
from stampgen.errors import Interrupted, InvalidValue, StampgenError

#: the bridge's documented exit codes (protocol.md section 5, plus the port's own problems)
BRIDGE_CODES: tuple[tuple[type[bridge.BridgeError], int], ...] = (
    (bridge.PortNotFound, 10),
    (bridge.PortBusy, 11),
    (bridge.PortPermission, 12),
    (bridge.PortLost, 13),
    (bridge.NoEcho, 20),
    (bridge.NoReply, 21),
    (bridge.Unidentified, 22),
    (bridge.WrongModel, 23),
    (bridge.UnknownFirmware, 24),
    (bridge.LineError, 30),
    (bridge.NakChecksum, 31),
    (bridge.NakEeprom, 32),
    (bridge.NakUnknown, 33),
    (bridge.MissingAck, 34),
    (bridge.PacketNoEcho, 35),
    (bridge.ProgramTooLarge, 40),
    (bridge.BadImage, 41),
    (bridge.UntilTimeout, 50),
)

#: (exit code, the class's one-line description) for the help texts
EXIT_CODES: tuple[tuple[int, str], ...] = tuple(
    (code, (cls.__doc__ or "").strip().splitlines()[0]) for cls, code in BRIDGE_CODES)

#: field and parameter names whose option is not `--` + the name with '-' for '_'
OPTION_NAMES: dict[str, str] = {
    "stop_radius_cm": "--stop-radius",
    "distance_cm": "--distance",
    "hold_cycles": "--hold",
    "targets": "--target/--waypoints",
    "duration_s": "--max-time",
    "out_dir": "-o/--output",
}


@functools.lru_cache(maxsize=1)
def _codes() -> dict[type, int]:
    from stampgen.scenario.parse import ScenarioError  # an invalid scenario: it never started

    codes: dict[type, int] = {StampgenError: 1, InvalidValue: 2, ScenarioError: 2,
                              bridge.BridgeError: 9, Interrupted: 130}
    codes.update(BRIDGE_CODES)
    return codes


def exit_code(error: BaseException | type[BaseException]) -> int:
    """The exit code of an error (or error class): that of its most specific mapped class."""
    cls = error if isinstance(error, type) else type(error)
    codes = _codes()
    for base in cls.__mro__:
        if base in codes:
            return codes[base]
    return 1


def option(name: str) -> str:
    """The option that sets field or parameter `name` (`k1` -> `--k1`)."""
    return OPTION_NAMES.get(name, "--" + name.replace("_", "-"))


def message(error: StampgenError) -> str:
    """The error's one line in the command line's words: its names spelled as options."""
    return error.worded(option)
