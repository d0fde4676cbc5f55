"""Every way a flash can fail, one class each, so scripts can tell them apart.

The classes follow protocol.md section 5 (the host's error table) plus the port problems a user
meets in practice (busy, permission, vanished).  One class per row keeps `except` clauses
precise; the command line gives each its own exit code (stampgen.cli_errors, `flash --help`).
"""

from __future__ import annotations

from stampgen.errors import InvalidValue, StampgenError


class BridgeError(StampgenError):
    """Base of every serial/bridge failure."""


class BridgeValueError(InvalidValue, BridgeError):
    """A value given to the bridge is refused: an unknown model, fault or slot, a program file
    that is not there, a link or an address that cannot be used (the CLI: a usage error)."""


# ---- the port itself ------------------------------------------------------------------------
class PortNotFound(BridgeError):
    """The port does not exist or cannot be opened for a reason other than busy/permission."""


class PortBusy(BridgeError):
    """Another program holds the port (exclusive lock failed, EBUSY, Windows 'Access is denied')."""


class PortPermission(BridgeError):
    """The OS refused access to the device file (Linux: not in the dialout group)."""


class PortLost(BridgeError):
    """The port vanished while in use (USB cable pulled, virtual Stamp closed its end)."""


# ---- identification ---------------------------------------------------------------------------
class NoEcho(BridgeError):
    """Nothing came back at all: no BS2-family module or cable on the port."""


class NoReply(BridgeError):
    """Bytes are echoed but the Stamp never answers: unpowered, held in reset or damaged."""


class Unidentified(BridgeError):
    """Every model was probed and none gave a reply in the table."""


class WrongModel(BridgeError):
    """The Stamp on the port is not the model the program was compiled for."""


class UnknownFirmware(BridgeError):
    """The Stamp answered, but with a version or reply code not in the table (unknown firmware)."""


# ---- download -----------------------------------------------------------------------------
class LineError(BridgeError):
    """A packet's echo differs from what was sent, or bytes follow its ACK (noise, 2nd talker)."""


class NakChecksum(BridgeError):
    """The Stamp answered a packet with NAK 0x01: checksum / communication error."""


class NakEeprom(BridgeError):
    """The Stamp answered a packet with NAK 0x02: EEPROM write error."""


class NakUnknown(BridgeError):
    """The Stamp answered a packet with a byte that is neither ACK nor a known NAK."""


class MissingAck(BridgeError):
    """The packet was echoed but the ACK never came."""


class PacketNoEcho(BridgeError):
    """The packet (or part of it) was not echoed during the download."""


# ---- the image ------------------------------------------------------------------------------
class ProgramTooLarge(BridgeError):
    """More packets than the module's EEPROM holds."""


class BadImage(BridgeError):
    """An image file that is not a valid packets file, EEPROM image or corpus JSON."""



# ---- the monitor ----------------------------------------------------------------------------
class UntilTimeout(BridgeError):
    """monitor --until: the text did not come within --duration."""
