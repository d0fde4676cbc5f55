"""The virtual BS2's serial channel: DEBUG / DEBUGIN on the programming port (pin 16) and
SERIN / SEROUT on P0..P15, with their timeouts, parity, flow control and waits for input.

`SerialChannel` owns the bytes sent to the programming port, the input fed to DEBUGIN, the
bytes received on device pins, and the state of a SERIN or flow-controlled SEROUT that had to
wait (it is retried from its own address by the next run). The generated code calls `serout`,
`serout_flow` and `serin`; the Machine's `feed_input`, `close_input` and `debug_output` read
and write its state.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from stampgen.pbasic import opcodes as oc
from stampgen.vm.codegen import WAIT_PC
from stampgen.vm.decode import Instr, Item, is_number_input, serial_labels
from stampgen.vm.pins import PinIO

#: standard baud rates by their BS2 bit-period code (INT(1e6/baud) - 20, semantics.md §5.1)
_STANDARD_BAUD = {3313: 300, 1646: 600, 813: 1200, 396: 2400, 188: 4800, 84: 9600, 32: 19200,
                  6: 38400}

def _with_parity(b: int) -> int:
    """A 7E1 frame: the low 7 bits of b with an even-parity bit in bit 7."""
    b &= 0x7F
    return b | (b.bit_count() & 1) << 7



class _ParityError(Exception):
    """A 7E1 byte with odd parity reached a SERIN that has a parity label."""

    def __init__(self, t: int) -> None:
        super().__init__(t)
        self.t = t


def baud_of(mode: int) -> tuple[int, int, bool, bool]:
    """(nominal baud, bit period µs, 7E1, inverted) of a baud mode (semantics.md §5.1)."""
    code = mode & 0x1FFF
    period = code + 20
    baud = _STANDARD_BAUD.get(code, round(1_000_000 / period))
    return baud, period, bool(mode & 0x2000), bool(mode & 0x4000)


class SerialChannel:
    """DEBUG/DEBUGIN and SERIN/SEROUT of one Machine (see the module doc)."""

    def __init__(self, io: PinIO, words: list[int], executed: list[int],
                 instr: Callable[[int], Instr],
                 eval_items: Callable[[int, tuple[Item, ...]], list[int]],
                 store: Callable[[int, tuple[Item, ...], int], None],
                 write_var: Callable[[int, int, int, int], None],
                 ram: Callable[[], bytes]) -> None:
        self._io = io
        self._words = words  # RAM words, restored when a SERIN must wait
        self._executed = executed  # the instruction count (a waiting SERIN is not counted)
        self._instr = instr  # the decoded instruction at an address
        self._eval, self._store, self._write_var, self._ram = eval_items, store, write_var, ram
        self.debug = bytearray()  # every byte sent to the programming port
        self.rx16: list = [bytearray(), 0]  # DEBUGIN input fed so far, read position
        self.rx: dict[int, list] = {}  # the same for SERIN on pins 0..15, filled by devices
        self.resuming: int | None = None  # SERIN address being retried after a wait
        self.serout_sent = 0  # bytes a flow-controlled SEROUT sent before it had to wait
        self.wait_deadline: float | None = None
        self.input_closed = False
        self.input_time = 0
        self.wait_resume = 0  # the address of the SERIN waiting for input
        self.limit = math.inf  # the current run's time limit

    def serout(self, t: int, pin: int, mode: int, pace: int, data: bytes) -> int:
        """SEROUT / DEBUG: bytes leave one by one, 10 bit periods each (+ pace ms between).

        In 7E1 modes each byte goes out as its 8-bit frame: 7 data bits, even parity in bit 7.
        Open baud modes ($8000) drive only the active level; the idle level is left to the
        line's pull resistor, so the pin is an input between bits and after the SEROUT.
        """
        baud, period, seven, inverted = baud_of(mode)
        if seven:
            data = bytes(_with_parity(b) for b in data)
        if pin >= 16:
            self.debug.extend(data)
            p = 16
        elif mode & 0x8000:
            p = pin & 15
            self._io.set_pin(t, p, 0, None)
        else:
            p = pin & 15
            self._io.set_pin(t, p, 1, 0 if inverted else 1)  # the idle (stop-bit) level
        step = 10 * period + pace * 1000
        on_serial = self._io.on_serial
        for b in data:
            for serial in on_serial:
                serial(t, p, b, baud)
            t += step
        return t

    def serout_flow(self, t: int, addr: int, vals: tuple[int, ...],
                     data: bytes) -> tuple[int, int]:
        """SEROUT dpin\\fpin: each byte waits until the receiver holds fpin at "go" (M18 p.317:
        1 in inverted modes, 0 in true modes); with a timeout, waiting longer than it (ms, from
        the start of the statement) jumps to the timeout label. Returns (next address, t).

        A wait that reaches the run's time limit leaves the run (StopReason.INPUT) and goes on
        with the next unsent byte in the next run.
        """
        ins = self._instr(addr)
        mode, dpin, fpin = vals[-3], vals[-2] & 15, vals[-1] & 15
        _plabel, tlabel = serial_labels(ins)
        baud, period, seven, inverted = baud_of(mode)
        go = 1 if inverted else 0
        if self.resuming == addr:  # a retry: keep the bytes sent and the deadline
            sent, deadline = self.serout_sent, self.wait_deadline or math.inf
        else:
            sent = 0
            deadline = t + vals[-4] * 1000 if tlabel is not None else math.inf
        self.resuming = None
        self.wait_deadline = None
        self._io.set_pin(t, fpin, 0, None)
        self._io.set_pin(t, dpin, 1, 0 if inverted else 1)
        while sent < len(data):
            while self._io.sample(t, fpin) != go:
                t += period  # the line is watched once per bit time
                if t >= deadline:
                    return tlabel, t
                if t >= self.limit:
                    self.serout_sent = sent
                    return self.wait(addr, deadline, t)
            t = self.serout(t, dpin, mode, 0, data[sent:sent + 1])
            sent += 1
        return ins.end, t

    def receive(self, t: int, pin: int, baud: int) -> int | None:
        """Next received byte for SERIN on `pin`, or None if none is there (yet).

        Bytes are read through a buffer with a position, so an unfinished SERIN can put them
        back; a device pin's buffer is refilled by asking the devices for one more byte.
        """
        buf = self.rx_buffer(pin)
        data, pos = buf
        if pos >= len(data) and pin < 16:
            for receive in self._io.handlers["receive"]:
                b = receive(t, pin, baud)
                if b is not None:
                    data.append(b & 255)
                    break
        if pos < len(data):
            buf[1] = pos + 1
            return data[pos]
        return None

    def serin(self, t: int, addr: int, vals: tuple[int, ...]) -> tuple[int, int]:
        """SERIN / DEBUGIN: run the input items; returns (next address, t).

        The whole statement is atomic: if the input runs out part-way, RAM and the input position
        are restored, and the statement is retried when more input comes (WAIT_PC), or it times out.
        In 7E1 modes a received byte is its 8-bit frame: odd parity jumps to the parity label
        at once (items stored before it stay stored); without one the 7 data bits are taken.
        With a flow pin (SERIN rpin\\fpin), fpin is an output held at "go" (1 in inverted modes,
        0 in true modes, M18 p.317) from the start of the statement to its end, "stop" otherwise.
        """
        ins = self._instr(addr)
        flow = ins.op == oc.OP_SERIN_FLOW
        npins = 3 if flow else 2
        mode, pin = vals[-npins], vals[-npins + 1]
        extra = vals[:-npins]
        plabel, tlabel = serial_labels(ins)
        timeout_ms = extra[1] if tlabel is not None and len(extra) >= 2 else None
        if len(extra) == 3 and tlabel is not None:
            timeout_ms = extra[2]
        baud, period, seven, inverted = baud_of(mode)
        if pin < 16:
            self._io.set_pin(t, pin, 0, None)
        fpin = vals[-1] & 15 if flow else None
        if fpin is not None:
            self._io.set_pin(t, fpin, 1, 1 if inverted else 0)  # go

        def leave(target: int, t_end: float) -> tuple[int, int]:
            if fpin is not None:
                self._io.set_pin(t_end, fpin, 1, 0 if inverted else 1)  # stop
            return target, t_end

        saved_words = list(self._words)
        buf = self.rx_buffer(pin)
        saved_pos = buf[1]
        if self.resuming == addr and self.wait_deadline is not None:
            deadline = self.wait_deadline  # a retry keeps the timeout of the first attempt
        else:
            deadline = math.inf if timeout_ms is None else t + timeout_ms * 1000
        self.resuming = None
        self.wait_deadline = None
        while True:
            try:
                ok, t_done = self.serin_items(t, ins, pin, baud, period,
                                               seven, plabel is not None)
            except _ParityError as exc:
                ok, t_done, target = True, exc.t, plabel
            else:
                target = ins.end
            if ok:
                if pin < 16:  # drop the bytes consumed from a device
                    del buf[0][: buf[1]]
                    buf[1] = 0
                return leave(target, t_done)
            # not enough input: undo and wait
            self._words[:] = saved_words
            buf[1] = saved_pos
            if pin >= 16:
                if self.input_closed or self.limit == math.inf:
                    if timeout_ms is not None:
                        return leave(tlabel, max(t, deadline))
                    return self.wait(addr, deadline, t)
                if deadline <= self.limit:
                    return leave(tlabel, max(t, deadline))
                return self.wait(addr, deadline, max(t, self.limit))
            # a device pin: poll every ms in virtual time
            t += 1000
            if t >= deadline:
                return leave(tlabel, max(t - 1000, deadline))
            if t >= self.limit:
                return self.wait(addr, deadline, t)

    def wait(self, addr: int, deadline: float, t: int) -> tuple[int, int]:
        """Leave the run waiting for input at SERIN `addr` (retried by the next run)."""
        self.wait_resume = addr
        self.wait_deadline = deadline if deadline < math.inf else None
        self._executed[0] -= 1  # counted again when it is retried
        return WAIT_PC, math.ceil(t)  # whole µs, also when a float limit was reached

    def rx_buffer(self, pin: int) -> list:
        """[bytes received, read position] for SERIN on a pin (16 = the fed DEBUGIN input)."""
        if pin >= 16:
            return self.rx16
        return self.rx.setdefault(pin, [bytearray(), 0])

    def serin_items(self, t: int, ins: Instr, pin: int, baud: int, period: int,
                     seven: bool, check_parity: bool) -> tuple[bool, int]:
        """Try to run every input item with the bytes available; (False, t) if they run out.

        Raises _ParityError when `check_parity` and a 7E1 frame has odd parity.
        """
        byte_us = 10 * period

        def get() -> int | None:
            nonlocal t
            b = self.receive(t, pin, baud)
            if b is None:
                return None
            t += byte_us
            if not seven:
                return b
            if check_parity and b.bit_count() & 1:
                raise _ParityError(t)
            return b & 0x7F

        for expr, wr in ins.fields[0]:
            if expr is None:  # plain byte
                b = get()
                if b is None:
                    return False, t
                self._store(t, wr, b)
                continue
            vals = self._eval(t, expr)
            if is_number_input(expr):
                v = self._read_number(vals[-2], get)
                if v is None:
                    return False, t
                self._store(t, wr, v)
                continue
            mark = vals[-2]
            n = vals[-1]
            if mark == oc.WAIT_MARK:
                seq = list(reversed(vals[-2 - n:-2]))
                if not self._wait_for([c & 255 for c in seq], get):
                    return False, t
            elif mark & 0xF00 in (oc.WAITSTR_MARK, oc.WAITSTR_LEN_MARK):
                ram = self._ram()
                a = mark & 0xFF
                seq = [ram[(a + i) & 31] for i in range(n)]
                if mark & 0xF00 == oc.WAITSTR_MARK and 0 in seq:
                    seq = seq[: seq.index(0)]
                if not self._wait_for(seq, get):
                    return False, t
            elif mark == oc.SKIP_MARK:
                for _ in range(n):
                    if get() is None:
                        return False, t
            else:  # STR bv\n{\e}
                end_char = vals[-3] & 255 if mark & oc.STR_NO_LENGTH and len(vals) >= 3 else None
                a = mark & 0xFF
                got: list[int] = []
                ended = False
                for _ in range(n):
                    b = get()
                    if b is None:
                        return False, t
                    if end_char is not None and b == end_char:
                        ended = True
                        break
                    got.append(b)
                if ended:
                    got.extend([0] * (n - len(got)))
                for i, b in enumerate(got):
                    self._write_var(t, oc.SIZE_BYTE, a + i, b)
        return True, t

    @staticmethod
    def _wait_for(seq: list[int], get: Callable[[], int | None]) -> bool:
        """Consume input until `seq` has been received in a row (True) or the input runs out."""
        if not seq:
            return True
        window: list[int] = []
        while True:
            b = get()
            if b is None:
                return False
            window.append(b)
            if len(window) > len(seq):
                window.pop(0)
            if window == seq:
                return True

    @staticmethod
    def _read_number(fmt: int, get: Callable[[], int | None]) -> int | None:
        """DEC/HEX/BIN/NUM input: skip junk, read digits (n at most with a count), eat the end."""
        base = 16 - (fmt & 15) or 16
        maxd = 16 - ((fmt >> 4) & 15) if fmt & oc.FMT_FIXED else 99
        signed = bool(fmt & oc.FMT_SIGNED)
        indicated = bool(fmt & oc.FMT_INDICATED)
        anybase = bool(fmt & oc.FMT_ANY_BASE)
        prefix = {16: ord("$"), 2: ord("%")}.get(base)
        neg = False
        have_prefix = not indicated
        value = 0
        digits = 0
        while True:
            b = get()
            if b is None:
                return None
            c = chr(b).upper()
            if digits == 0:
                if signed and c == "-":
                    neg = True
                    continue
                if anybase and c in "$%":
                    base = 16 if c == "$" else 2
                    continue
                if not have_prefix:
                    if b == prefix:
                        have_prefix = True
                    continue
            d = int(c, 16) if c in "0123456789ABCDEF" else 99
            if d < base:
                value = (value * base + d) & 0xFFFF
                digits += 1
                if digits >= maxd:
                    break
            elif digits:
                break
            else:
                neg = False
        return (-value) & 0xFFFF if neg else value
