"""Every way a flash can fail, each with its own exit code, so scripts can tell them apart.

The codes follow protocol.md section 5 (the host's error table) plus the port problems a user
meets in practice (busy, permission, vanished).  One class per row keeps `except` clauses
precise and lets the tests check the exact code of each fault.
"""

from __future__ import annotations

from stampgen.errors import StampgenError


class BridgeError(StampgenError):
    """Base of every serial/bridge failure."""

    exit_code = 9


# ---- the port itself ------------------------------------------------------------------------
class PortNotFound(BridgeError):
    """The port does not exist or cannot be opened for a reason other than busy/permission."""

    exit_code = 10


class PortBusy(BridgeError):
    """Another program holds the port (exclusive lock failed, EBUSY, Windows 'Access is denied')."""

    exit_code = 11


class PortPermission(BridgeError):
    """The OS refused access to the device file (Linux: not in the dialout group)."""

    exit_code = 12


class PortLost(BridgeError):
    """The port vanished while in use (USB cable pulled, virtual Stamp closed its end)."""

    exit_code = 13


# ---- identification ---------------------------------------------------------------------------
class NoEcho(BridgeError):
    """Nothing came back at all: no BS2-family module or cable on the port."""

    exit_code = 20


class NoReply(BridgeError):
    """Bytes are echoed but the Stamp never answers: unpowered, held in reset or damaged."""

    exit_code = 21


class Unidentified(BridgeError):
    """Every model was probed and none gave a reply in the table."""

    exit_code = 22


class WrongModel(BridgeError):
    """The Stamp on the port is not the model the program was compiled for."""

    exit_code = 23


class UnknownFirmware(BridgeError):
    """The Stamp answered, but with a version or reply code not in the table (unknown firmware)."""

    exit_code = 24


# ---- download -----------------------------------------------------------------------------
class LineError(BridgeError):
    """A packet's echo differs from what was sent, or bytes follow its ACK (noise, 2nd talker)."""

    exit_code = 30


class NakChecksum(BridgeError):
    """The Stamp answered a packet with NAK 0x01: checksum / communication error."""

    exit_code = 31


class NakEeprom(BridgeError):
    """The Stamp answered a packet with NAK 0x02: EEPROM write error."""

    exit_code = 32


class NakUnknown(BridgeError):
    """The Stamp answered a packet with a byte that is neither ACK nor a known NAK."""

    exit_code = 33


class MissingAck(BridgeError):
    """The packet was echoed but the ACK never came."""

    exit_code = 34


class PacketNoEcho(BridgeError):
    """The packet (or part of it) was not echoed during the download."""

    exit_code = 35


# ---- the image ------------------------------------------------------------------------------
class ProgramTooLarge(BridgeError):
    """More packets than the module's EEPROM holds."""

    exit_code = 40


class BadImage(BridgeError):
    """An image file that is not a valid packets file, EEPROM image or corpus JSON."""

    exit_code = 41


# ---- the monitor ----------------------------------------------------------------------------
class UntilTimeout(BridgeError):
    """monitor --until: the text did not come within --duration."""

    exit_code = 50


#: (exit code, class) for the help texts and the report; kept in one place so docs cannot drift.
EXIT_CODES: tuple[tuple[int, str], ...] = tuple(
    (cls.exit_code, (cls.__doc__ or "").strip().splitlines()[0])
    for cls in (
        PortNotFound,
        PortBusy,
        PortPermission,
        PortLost,
        NoEcho,
        NoReply,
        Unidentified,
        WrongModel,
        UnknownFirmware,
        LineError,
        NakChecksum,
        NakEeprom,
        NakUnknown,
        MissingAck,
        PacketNoEcho,
        ProgramTooLarge,
        BadImage,
        UntilTimeout,
    )
)
