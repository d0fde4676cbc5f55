"""Telnet (RFC 854/855) and RFC 2217 for the virtual Stamp's server, with no I/O.

The RFC 2217 server is a network service, so everything a peer sends is hostile until parsed:

* `TelnetParser` is a small state machine that splits a byte stream into data, option
  negotiations and subnegotiations.  It holds at most `max_subneg` bytes of an unfinished
  subnegotiation (a longer one is reported once and skipped up to its IAC SE), so memory is
  bounded whatever arrives, and a malformed sequence (IAC SE with no SB, IAC + a non-command
  byte, IAC + a command inside SB) becomes a `Malformed` event instead of an exception.
* `ComPortServer` is one connection's server side: it answers option negotiations without
  loops (an answer only when an option's state changes, RFC 1143's rule), applies the
  COM-PORT-OPTION commands to a pyserial-like port, answers each with the value now in force
  (RFC 2217's way to refuse one) and turns every malformed command into one problem line.

Why not pyserial's `PortManager`: its filter raises on short or out-of-range values
(struct.error, KeyError, TypeError) in the middle of a chunk, which leaves its state
half-updated, and it keeps an unterminated SB without bound.  Guarding it would mean reading
and resetting its private state; this parser is about as long and can be tested on its own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

IAC, DONT, DO, WONT, WILL, SB, SE = 255, 254, 253, 252, 251, 250, 240
#: NOP, DM, BRK, IP, AO, AYT, EC, EL, GA: valid telnet commands that mean nothing on a serial
#: line; they are dropped silently.
PLAIN_COMMANDS = range(241, 250)
BINARY, ECHO, SGA, COM_PORT = 0, 1, 3, 44

#: Longest subnegotiation kept (RFC 2217's longest legitimate one is a SIGNATURE text).
MAX_SUBNEG = 256
SIGNATURE = b"stampgen virtual-stamp"
#: What a second client reads before the server closes (a telnet user sees it as text).
BUSY_BANNER = b"stampgen virtual-stamp: busy: another client is connected\r\n"

#: Options we perform (answer DO with WILL) and options we let the client perform.
OURS = frozenset({BINARY, ECHO, SGA, COM_PORT})
THEIRS = frozenset({BINARY, SGA, COM_PORT})

# COM-PORT-OPTION commands, client to server; the server answers with command + 100.
CP_NAMES = {
    0: "SIGNATURE",
    1: "SET-BAUDRATE",
    2: "SET-DATASIZE",
    3: "SET-PARITY",
    4: "SET-STOPSIZE",
    5: "SET-CONTROL",
    6: "NOTIFY-LINESTATE",
    7: "NOTIFY-MODEMSTATE",
    8: "FLOWCONTROL-SUSPEND",
    9: "FLOWCONTROL-RESUME",
    10: "SET-LINESTATE-MASK",
    11: "SET-MODEMSTATE-MASK",
    12: "PURGE-DATA",
}
PARITIES = {1: "N", 2: "O", 3: "E", 4: "M", 5: "S"}
STOPSIZES = {1: 1, 2: 2, 3: 1.5}


@dataclass(frozen=True)
class Data:
    data: bytes


@dataclass(frozen=True)
class Negotiation:
    command: int  # WILL, WONT, DO or DONT
    option: int


@dataclass(frozen=True)
class Subnegotiation:
    option: int
    payload: bytes


@dataclass(frozen=True)
class Malformed:
    reason: str


Event = Data | Negotiation | Subnegotiation | Malformed

_DATA, _IAC, _NEG, _SB, _SB_IAC = range(5)


class TelnetParser:
    """Bytes in, events out; any split of the stream into chunks gives the same events."""

    def __init__(self, max_subneg: int = MAX_SUBNEG) -> None:
        self.max_subneg = max_subneg
        self._state = _DATA
        self._command = 0
        self._sb = bytearray()
        self._skipping = False  # an oversized subnegotiation: drop up to its IAC SE
        self._run = bytearray()  # data bytes not yet made into a Data event

    def _event(self, events: list[Event], event: Event) -> None:
        """Events keep stream order: the data before `event` becomes one Data first."""
        if self._run:
            events.append(Data(bytes(self._run)))
            self._run.clear()
        events.append(event)

    def feed(self, data: bytes) -> list[Event]:
        events: list[Event] = []
        i, n = 0, len(data)
        while i < n:
            state = self._state
            if state == _DATA:
                j = data.find(b"\xff", i)
                end = n if j < 0 else j
                if end > i:
                    self._run += data[i:end]
                if j < 0:
                    break
                if data[j + 1 : j + 2] == b"\xff":  # an escaped 0xFF: stay in data
                    self._run.append(IAC)
                    i = j + 2
                    continue
                self._state = _IAC
                i = j + 1
            elif state == _SB:
                j = data.find(b"\xff", i)
                end = n if j < 0 else j
                self._collect(data[i:end], events)
                if j < 0:
                    break
                self._state = _SB_IAC
                i = j + 1
            else:
                self._byte(data[i], events)
                i += 1
        if self._run:
            events.append(Data(bytes(self._run)))
            self._run.clear()
        return events

    def _byte(self, byte: int, events: list[Event]) -> None:
        state = self._state
        if state == _IAC:
            self._after_iac(byte, events)
        elif state == _NEG:
            self._event(events, Negotiation(self._command, byte))
            self._state = _DATA
        else:  # _SB_IAC
            if byte == IAC:
                self._collect(b"\xff", events)
                self._state = _SB
            elif byte == SE:
                if not self._skipping:
                    if self._sb:
                        self._event(events, Subnegotiation(self._sb[0], bytes(self._sb[1:])))
                    else:
                        self._event(events, Malformed("IAC SB IAC SE with no option: dropped"))
                self._sb.clear()
                self._skipping = False
                self._state = _DATA
            else:
                reason = f"IAC {_name(byte)} inside a subnegotiation: the subnegotiation is dropped"
                self._event(events, Malformed(reason))
                self._sb.clear()
                self._skipping = False
                self._after_iac(byte, events)

    def _after_iac(self, byte: int, events: list[Event]) -> None:
        self._state = _DATA
        if byte == IAC:
            self._run.append(IAC)
        elif byte in (WILL, WONT, DO, DONT):
            self._command = byte
            self._state = _NEG
        elif byte == SB:
            self._sb.clear()
            self._skipping = False
            self._state = _SB
        elif byte == SE:
            self._event(events, Malformed("IAC SE without IAC SB: dropped"))
        elif byte not in PLAIN_COMMANDS:
            self._event(events, Malformed(f"IAC 0x{byte:02X} is not a telnet command: dropped"))

    def _collect(self, chunk: bytes, events: list[Event]) -> None:
        if self._skipping or not chunk:
            return
        room = self.max_subneg - len(self._sb)
        if len(chunk) <= room:
            self._sb += chunk
            return
        reason = f"subnegotiation longer than {self.max_subneg} bytes: dropped"
        self._event(events, Malformed(reason))
        self._sb.clear()
        self._skipping = True


def _name(byte: int) -> str:
    names = {WILL: "WILL", WONT: "WONT", DO: "DO", DONT: "DONT", SB: "SB", SE: "SE"}
    return names.get(byte, f"0x{byte:02X}")


def escape(data: bytes) -> bytes:
    """Serial bytes as telnet data: a 0xFF byte is sent twice."""
    return data.replace(b"\xff", b"\xff\xff")


def subnegotiation(command: int, value: bytes = b"") -> bytes:
    return bytes([IAC, SB, COM_PORT, command]) + escape(value) + bytes([IAC, SE])


class ComPortServer:
    """One client's RFC 2217 session on `port` (a pyserial port object; only its public
    attributes are used).  `receive` returns the bytes to send back; problems (one line each)
    collect in `problems` for the caller to log."""

    def __init__(self, port: Any, *, max_subneg: int = MAX_SUBNEG) -> None:
        self.port = port
        self.parser = TelnetParser(max_subneg)
        self.problems: list[str] = []
        self._us: dict[int, bool | None] = {}  # True: on, None: we asked, absent: off
        self._him: dict[int, bool | None] = {}
        self.modem_mask = 0xFF
        self.line_mask = 0
        self.suspended = False  # FLOWCONTROL-SUSPEND: the client wants no data for now
        self.agreed = False  # the client speaks COM-PORT-OPTION
        self._modem: int | None = None

    def greeting(self) -> bytes:
        """What the server says first: binary both ways, character at a time."""
        self._us[BINARY] = self._us[SGA] = None
        self._him[BINARY] = None
        return bytes([IAC, WILL, BINARY, IAC, DO, BINARY, IAC, WILL, SGA])

    def receive(self, data: bytes) -> bytes:
        out = bytearray()
        for event in self.parser.feed(data):
            if isinstance(event, Data):
                self._port(lambda event=event: self.port.write(event.data), "write")
            elif isinstance(event, Negotiation):
                out += self._negotiate(event.command, event.option)
            elif isinstance(event, Subnegotiation):
                out += self._subnegotiate(event.option, event.payload)
            else:
                self.problems.append(event.reason)
        return bytes(out)

    # ---- option negotiation ---------------------------------------------------------------------
    def _negotiate(self, command: int, option: int) -> bytes:
        mine = command in (DO, DONT)
        table, allowed = (self._us, OURS) if mine else (self._him, THEIRS)
        yes, no = (WILL, WONT) if mine else (DO, DONT)
        state = table.get(option, False)
        if command in (DO, WILL):
            if state is True:
                return b""
            if option not in allowed:
                return bytes([IAC, no, option])
            table[option] = True
            reply = b"" if state is None else bytes([IAC, yes, option])  # None: our request
            return reply + self._agreed(option)
        table.pop(option, None)
        return bytes([IAC, no, option]) if state is True else b""

    def _agreed(self, option: int) -> bytes:
        if option != COM_PORT or self.agreed:
            return b""
        self.agreed = True
        return self.modem_update(force=True)

    # ---- COM-PORT-OPTION ------------------------------------------------------------------------
    def _subnegotiate(self, option: int, payload: bytes) -> bytes:
        if option != COM_PORT:
            self.problems.append(f"subnegotiation for telnet option {option}: dropped")
            return b""
        if not payload:
            self.problems.append("COM-PORT-OPTION subnegotiation with no command: dropped")
            return b""
        command, value = payload[0], payload[1:]
        handler = _HANDLERS.get(command)
        if handler is None:
            self.problems.append(f"unknown COM-PORT-OPTION command {command}: dropped")
            return b""
        return handler(self, value)

    def _problem(self, command: int, text: str) -> None:
        self.problems.append(f"{CP_NAMES[command]} {text}")

    def _port(self, action: Callable[[], object], what: str) -> bool:
        try:
            action()
        except (ValueError, OSError) as exc:  # SerialException is an OSError
            self.problems.append(f"the port refused {what}: {exc}")
            return False
        return True

    def _one_byte(self, command: int, value: bytes) -> int | None:
        if len(value) == 1:
            return value[0]
        self._problem(command, f"with {len(value)} value bytes (needs 1): answered with the "
                               "setting in force")
        return None

    def _signature(self, value: bytes) -> bytes:
        return subnegotiation(100, SIGNATURE) if not value else b""  # theirs: nothing to say

    def _baudrate(self, value: bytes) -> bytes:
        if len(value) != 4:
            self._problem(1, f"with {len(value)} value bytes (needs 4): answered with the "
                             "speed in force")
        elif int.from_bytes(value, "big"):
            baud = int.from_bytes(value, "big")
            self._port(lambda: setattr(self.port, "baudrate", baud), f"{baud} baud")
        return subnegotiation(101, int(self.port.baudrate).to_bytes(4, "big"))

    def _datasize(self, value: bytes) -> bytes:
        size = self._one_byte(2, value)
        if size is not None and size:
            if 5 <= size <= 8:
                self._port(lambda: setattr(self.port, "bytesize", size), f"{size} data bits")
            else:
                self._problem(2, f"{size} is not 5..8: answered with the size in force")
        return subnegotiation(102, bytes([int(self.port.bytesize)]))

    def _parity(self, value: bytes) -> bytes:
        code = self._one_byte(3, value)
        if code is not None and code:
            if code in PARITIES:
                self._port(lambda: setattr(self.port, "parity", PARITIES[code]), "the parity")
            else:
                self._problem(3, f"{code} is not 1..5: answered with the parity in force")
        now = {v: k for k, v in PARITIES.items()}.get(self.port.parity, 1)
        return subnegotiation(103, bytes([now]))

    def _stopsize(self, value: bytes) -> bytes:
        code = self._one_byte(4, value)
        if code is not None and code:
            if code in STOPSIZES:
                self._port(lambda: setattr(self.port, "stopbits", STOPSIZES[code]), "stop bits")
            else:
                self._problem(4, f"{code} is not 1..3: answered with the stop bits in force")
        now = {v: k for k, v in STOPSIZES.items()}.get(self.port.stopbits, 1)
        return subnegotiation(104, bytes([now]))

    def _control(self, value: bytes) -> bytes:
        if len(value) != 1:
            self._problem(5, f"with {len(value)} value bytes (needs 1): dropped")
            return b""
        code = value[0]
        lines = {5: ("break_condition", True), 6: ("break_condition", False),
                 8: ("dtr", True), 9: ("dtr", False), 11: ("rts", True), 12: ("rts", False)}
        if code in lines:
            name, level = lines[code]
            self._port(lambda: setattr(self.port, name, level), f"{name} {level}")
        if code in (4, 5, 6):
            answer = 5 if self.port.break_condition else 6
        elif code in (7, 8, 9):
            answer = 8 if self.port.dtr else 9
        elif code in (10, 11, 12):
            answer = 11 if self.port.rts else 12
        elif code in (13, 14, 15, 16, 18):
            answer = 14  # inbound flow control: none (a Stamp has none)
        elif code <= 19:
            answer = 1  # outbound flow control: none
        else:
            self._problem(5, f"{code} is not 0..19: dropped")
            return b""
        # A line the client just changed may change ours (DSR follows RTS): say so first, so a
        # client that reads DSR right after its RTS answer sees the new level.
        return self.modem_update() + subnegotiation(105, bytes([answer]))

    def _notify_linestate(self, value: bytes) -> bytes:
        if value:
            self._problem(6, f"with {len(value)} value bytes (a request has none): answered")
        return subnegotiation(106, bytes([0]))  # no line errors on a virtual wire

    def _notify_modemstate(self, value: bytes) -> bytes:
        if value:
            self._problem(7, f"with {len(value)} value bytes (a request has none): answered")
        return self.modem_update(force=True)

    def _suspend(self, value: bytes) -> bytes:
        self.suspended = True
        return b""

    def _resume(self, value: bytes) -> bytes:
        self.suspended = False
        return b""

    def _linestate_mask(self, value: bytes) -> bytes:
        mask = self._one_byte(10, value)
        if mask is not None:
            self.line_mask = mask
        return subnegotiation(110, bytes([self.line_mask]))

    def _modemstate_mask(self, value: bytes) -> bytes:
        mask = self._one_byte(11, value)
        if mask is not None:
            self.modem_mask = mask
        return subnegotiation(111, bytes([self.modem_mask]))

    def _purge(self, value: bytes) -> bytes:
        if len(value) != 1 or value[0] not in (1, 2, 3):
            self._problem(12, f"{value.hex() or 'with no value'} is not 1, 2 or 3: dropped")
            return b""
        if value[0] & 1:  # the server's receive buffer: what came from the Stamp
            self._port(self.port.reset_input_buffer, "the purge")
        if value[0] & 2:
            self._port(self.port.reset_output_buffer, "the purge")
        return subnegotiation(112, value)

    def modem_update(self, force: bool = False) -> bytes:
        """NOTIFY-MODEMSTATE when a line changed (or `force`), once the client agreed."""
        if not self.agreed:
            return b""
        try:
            state = (
                0x10 * bool(self.port.cts)
                | 0x20 * bool(self.port.dsr)
                | 0x40 * bool(self.port.ri)
                | 0x80 * bool(self.port.cd)
            )
        except (ValueError, OSError):
            return b""
        last = state if self._modem is None else self._modem
        deltas = (
            0x01 * bool((state ^ last) & 0x10)
            | 0x02 * bool((state ^ last) & 0x20)
            | 0x04 * bool(last & 0x40 and not state & 0x40)
            | 0x08 * bool((state ^ last) & 0x80)
        )
        self._modem = state
        if not force and not deltas & self.modem_mask:
            return b""
        return subnegotiation(107, bytes([(state | deltas) & self.modem_mask]))


_HANDLERS: dict[int, Callable[[ComPortServer, bytes], bytes]] = {
    0: ComPortServer._signature,
    1: ComPortServer._baudrate,
    2: ComPortServer._datasize,
    3: ComPortServer._parity,
    4: ComPortServer._stopsize,
    5: ComPortServer._control,
    6: ComPortServer._notify_linestate,
    7: ComPortServer._notify_modemstate,
    8: ComPortServer._suspend,
    9: ComPortServer._resume,
    10: ComPortServer._linestate_mask,
    11: ComPortServer._modemstate_mask,
    12: ComPortServer._purge,
}


def refusal() -> bytes:
    """What a second client gets: the banner, then 'don't do COM-PORT-OPTION' (which ends a
    pyserial client's wait for the option at once instead of after its 3 s timeout)."""
    return BUSY_BANNER + bytes([IAC, DONT, COM_PORT])
