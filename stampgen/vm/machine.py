"""The virtual BS2: RAM, EEPROM, pins, a virtual microsecond clock and the instruction helpers.

`Machine(eeprom)` runs a 2048-byte image. Blocks of instructions are compiled to Python once
(`codegen.py`) and cached by bit address; a WRITE into the program's bytes drops the cache. The
generated code calls the helpers defined here for everything that is not plain arithmetic: pins,
pulses, serial I/O, EEPROM writes, GOSUB/RETURN.
"""

from __future__ import annotations

import enum
import math
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from stampgen.errors import StampgenError
from stampgen.pbasic import opcodes as oc
from stampgen.vm import ops
from stampgen.vm.codegen import (
    CRASH_PC,
    END_PC,
    N_ADDRESSES,
    N_PCS,
    STOP_PC,
    WAIT_PC,
    BlockCompiler,
)
from stampgen.vm.decode import (
    EEPROM_SIZE,
    DecodeError,
    Instr,
    Item,
    Stream,
    decode_at,
    header,
    is_number_input,
    reachable,
    serial_labels,
)
from stampgen.vm.devices import Device

#: the Device methods the machine calls, and their do-nothing defaults
_EVENTS = ("level", "pulse", "tone", "serial", "sample", "pwm", "receive", "finish")
_DEFAULTS = {name: getattr(Device, name) for name in _EVENTS}
GOSUB_DEPTH = 4  # BS2: 4 nested GOSUBs (M22 p.209)
_GLITCH_US = 18_000  # outputs float while the watchdog resets the chip (NAP, SLEEP)
#: standard baud rates by their BS2 bit-period code (INT(1e6/baud) - 20, semantics.md §5.1)
_STANDARD_BAUD = {3313: 300, 1646: 600, 813: 1200, 396: 2400, 188: 4800, 84: 9600, 32: 19200,
                  6: 38400}
#: DTMF tones (low, high) for keys 0-9, 10 = '*', 11 = '#', 12-15 = A-D
_DTMF = {
    1: (697, 1209), 2: (697, 1336), 3: (697, 1477), 12: (697, 1633),
    4: (770, 1209), 5: (770, 1336), 6: (770, 1477), 13: (770, 1633),
    7: (852, 1209), 8: (852, 1336), 9: (852, 1477), 14: (852, 1633),
    10: (941, 1209), 0: (941, 1336), 11: (941, 1477), 15: (941, 1633),
}


#: compiled block code by image content and bit address, shared by all machines (a sweep or a
#: test suite runs the same image many times); the least recently used images are dropped
_CODE_CACHE: OrderedDict[bytes, dict[int, tuple]] = OrderedDict()
_CODE_CACHE_IMAGES = 32


def _code_cache(image: bytes) -> dict:
    """The cache entry of one image: block code by address, plus 'stream' and 'low' keys."""
    blocks = _CODE_CACHE.get(image)
    if blocks is None:
        blocks = _CODE_CACHE[image] = {}
        while len(_CODE_CACHE) > _CODE_CACHE_IMAGES:
            _CODE_CACHE.popitem(last=False)
    else:
        _CODE_CACHE.move_to_end(image)
    return blocks


def _stream_of(image: bytes) -> Stream:
    """The (immutable) bit stream of an image, shared through the cache."""
    entry = _code_cache(image)
    stream = entry.get("stream")
    if stream is None:
        stream = entry["stream"] = Stream(image)
    return stream


def _program_low_of(image: bytes, start: int) -> int:
    """Lowest EEPROM byte of the code reachable in the image as loaded (cached)."""
    entry = _code_cache(image)
    low = entry.get("low")
    if low is None:
        try:
            last = max(ins.end for ins in reachable(image).values())
        except DecodeError:
            last = start
        low = entry["low"] = 2047 - (last - 1) // 8
    return low


def _with_parity(b: int) -> int:
    """A 7E1 frame: the low 7 bits of b with an even-parity bit in bit 7."""
    b &= 0x7F
    return b | (b.bit_count() & 1) << 7


class VMError(StampgenError):
    """The program cannot go on (an undecodable instruction was reached).

    Raised by `Machine.run` with where and when it stopped, so that nothing the program did
    before is lost: `address` (the bit address it could not run), `time_us`, `statements`, and
    `debug`, every byte sent to the programming port until then. A VMError from `Machine(...)`
    itself (an undecodable header) has address 0 and no output.
    """

    address: int = 0
    time_us: int = 0
    statements: int = 0
    debug: bytes = b""


class StopReason(str, enum.Enum):
    """Why `Machine.run` returned."""

    END = "end"  # END instruction (or the final END the tokenizer appends)
    STOP = "stop"  # STOP instruction
    TIME = "time"  # the virtual time limit was reached
    INPUT = "input"  # waiting for serial input (or a flow-control "go") that has not come yet
    CRASH = "crash"  # the program overwrote its own code with WRITE and ran into garbage


class _ParityError(Exception):
    """A 7E1 byte with odd parity reached a SERIN that has a parity label."""

    def __init__(self, t: int) -> None:
        super().__init__(t)
        self.t = t


class _Halt(Exception):
    """Raised by the sentinel entries of the block table to leave the run loop."""


@dataclass(frozen=True)
class Pins:
    """A snapshot of the 16 I/O pins: DIRS (1 = output) and OUTS latches."""

    dirs: int
    outs: int

    def is_output(self, pin: int) -> bool:
        return bool(self.dirs >> pin & 1)

    def level(self, pin: int) -> int | None:
        """The level the Stamp drives on `pin`, or None when the pin is an input."""
        return (self.outs >> pin & 1) if self.is_output(pin) else None


def baud_of(mode: int) -> tuple[int, int, bool, bool]:
    """(nominal baud, bit period µs, 7E1, inverted) of a baud mode (semantics.md §5.1)."""
    code = mode & 0x1FFF
    period = code + 20
    baud = _STANDARD_BAUD.get(code, round(1_000_000 / period))
    return baud, period, bool(mode & 0x2000), bool(mode & 0x4000)


class Machine:
    """A BASIC Stamp 2 running one EEPROM image on a virtual clock.

    >>> m = Machine(image)          # 2048 bytes, e.g. stampgen.pbasic.tokenize(src).eeprom
    >>> m.attach(my_device)         # a stampgen.vm.devices.Device
    >>> m.run(until_us=1_000_000)   # -> StopReason.END / STOP / TIME / INPUT
    >>> m.debug_output              # bytes sent by DEBUG / SEROUT 16 so far

    `run` executes whole instructions; `time_us` may pass `until_us` by the duration of the last one
    (a PAUSE 1000 is not cut short). Input for DEBUGIN / SERIN 16 is given with `feed_input`, at
    any time; `close_input()` says no more will come, so a SERIN with a timeout times out at once
    and one without a timeout stops the run with StopReason.INPUT.
    """

    def __init__(self, eeprom: bytes | bytearray) -> None:
        if len(eeprom) != EEPROM_SIZE:
            raise StampgenError(
                f"a BS2 EEPROM image is {EEPROM_SIZE} bytes, this one has {len(eeprom)}"
            )
        self.eeprom = bytearray(eeprom)
        #: how many times each EEPROM byte was written by WRITE
        self.eeprom_writes = [0] * EEPROM_SIZE
        self._devices: list[Device] = []
        # per event kind, the bound methods of the attached devices that handle it (a device
        # that keeps Device's do-nothing default is left out): bound once, at attach time,
        # because these are called once per pin event in the closed loop's hot path
        self._handlers: dict[str, list[Callable]] = {name: [] for name in _EVENTS}
        self._on_level = self._handlers["level"]
        self._on_pulse = self._handlers["pulse"]
        self._on_tone = self._handlers["tone"]
        self._on_serial = self._handlers["serial"]
        self._on_sample = self._handlers["sample"]
        self._words = [0] * 16
        self._ldirs = 0  # pin state last reported to devices
        self._louts = 0
        self._debug = bytearray()
        self._rx16: list = [bytearray(), 0]  # DEBUGIN input fed so far, read position
        self._rx: dict[int, list] = {}  # the same for SERIN on pins 0..15, filled by devices
        self._resuming: int | None = None  # SERIN address being retried after a wait
        self._serout_sent = 0  # bytes a flow-controlled SEROUT sent before it had to wait
        self._wait_deadline: float | None = None
        self._input_closed = False
        self._input_time = 0
        self._stack = [0] * GOSUB_DEPTH  # GOSUB IDs, a circular buffer
        self._sp = [0]  # its pointer (only the low 2 bits matter), shared with generated code
        self._slots: list[int] = []  # return slot addresses by GOSUB ID (256 entries)
        self._t = 0
        self._executed = [0]  # instructions executed, counted by the generated code
        self._limit = math.inf
        self._lim = [math.inf]  # the run's time limit, seen by the generated code
        self._stream_dirty = False
        self._instr_cache: dict[int, Instr] = {}
        self._wait_resume = 0
        self.stop_reason: StopReason | None = None
        #: why the program crashed (StopReason.CRASH): the decode error at the bad address
        self.crash_message: str | None = None
        self._code_modified = False
        self._loaded = bytes(eeprom)  # the image as loaded, whose code a WRITE may overwrite
        #: lowest byte of the program as loaded (reachable code), to tell a WRITE into code;
        #: found at the first WRITE that changes a byte (most programs never write)
        self._program_low: int | None = None
        self._fns: list = [None] * N_PCS
        self._code_low = EEPROM_SIZE
        self._env = self._make_env()
        self._compiler = BlockCompiler(self._env)
        self._load_program()
        for sentinel in (END_PC, STOP_PC, WAIT_PC, CRASH_PC):
            self._fns[sentinel] = self._halt

    # ---- public state ----------------------------------------------------------------------

    @property
    def time_us(self) -> int:
        """Virtual time since reset, in µs."""
        return self._t

    @property
    def statements(self) -> int:
        """Instructions executed since reset (each opcode counts once; LET is one)."""
        return self._executed[0]

    @property
    def ram(self) -> bytes:
        """The 32 RAM bytes (byte 2k = low byte of word k; 0-1 INS, 2-3 OUTS, 4-5 DIRS, 6 B0)."""
        words = list(self._words)
        words[0] = self._ins_value(self._t)
        return b"".join(w.to_bytes(2, "little") for w in words)

    @property
    def words(self) -> list[int]:
        """The 16 RAM words (W0 is word 3); a copy."""
        return list(self._words)

    @property
    def pins(self) -> Pins:
        """Directions and output latches of P0..P15."""
        return Pins(self._words[2], self._words[1])

    @property
    def debug_output(self) -> bytes:
        """Every byte sent to the programming port (DEBUG, SEROUT 16) since reset."""
        return bytes(self._debug)

    @property
    def devices(self) -> tuple[Device, ...]:
        """The attached devices, in the order they were attached (and are told of events)."""
        return tuple(self._devices)

    def attach(self, device: Device) -> Device:
        """Plug a device into the pins; it sees every event from now on. Returns the device."""
        self._devices.append(device)
        for name, handlers in self._handlers.items():
            method = getattr(device, name, None)
            if method is not None and getattr(method, "__func__", None) is not _DEFAULTS[name]:
                handlers.append(method)
        return device

    def feed_input(self, data: bytes | str, t_us: int | None = None) -> None:
        """Queue bytes for DEBUGIN / SERIN on pin 16 (str is sent as Latin-1).

        `t_us`, if given, is when they arrive: a program waiting for them resumes no earlier.
        """
        if isinstance(data, str):
            data = data.encode("latin-1")
        self._rx16[0].extend(data)
        if t_us is not None:
            self._input_time = max(self._input_time, int(t_us))

    def close_input(self) -> None:
        """No more input will be fed: waits without a timeout end the run (StopReason.INPUT)."""
        self._input_closed = True

    @property
    def pending_input(self) -> int:
        """Fed bytes not yet read by the program."""
        return len(self._rx16[0]) - self._rx16[1]

    @property
    def input_wait_until_us(self) -> float | None:
        """While the program waits for input (the last run returned StopReason.INPUT): when
        that wait's timeout expires (µs; inf without one). None when it is not waiting.

        Until then, or until input comes, running it again changes nothing: a test bench may
        let the clock jump there.
        """
        if self._pc != WAIT_PC:
            return None
        return math.inf if self._wait_deadline is None else float(self._wait_deadline)

    # ---- running ---------------------------------------------------------------------------

    def run(self, until_us: float | None = None) -> StopReason:
        """Execute until END/STOP, until virtual time `until_us`, or until input is missing.

        With `until_us=None` there is no time limit: a program that loops for ever never
        returns, so give a limit unless the program is known to end or wait for input.
        """
        if self.stop_reason in (StopReason.END, StopReason.STOP, StopReason.CRASH):
            return self.stop_reason
        limit = math.inf if until_us is None else until_us
        self._limit = limit
        self._lim[0] = limit
        fns = self._fns
        pc, t = self._pc, self._t
        if pc == WAIT_PC:
            pc = self._wait_resume
            self._resuming = pc
            t = max(t, self._input_time)
        compile_block = self._compile
        try:
            while t < limit:
                f = fns[pc]
                if f is None:
                    self._t = t
                    f = compile_block(pc)
                pc, t = f(t)
        except _Halt:
            pass
        except VMError as exc:  # where it stopped, and the output until then
            exc.address, exc.time_us, exc.statements = pc, t, self._executed[0]
            exc.debug = bytes(self._debug)
            raise
        finally:
            self._pc, self._t = pc, t
        if pc == END_PC:
            reason = StopReason.END
        elif pc == STOP_PC:
            reason = StopReason.STOP
        elif pc == WAIT_PC:
            reason = StopReason.INPUT
        elif pc == CRASH_PC:
            reason = StopReason.CRASH
        else:
            reason = StopReason.TIME
        self.stop_reason = reason
        for finish in self._handlers["finish"]:
            finish(t)
        return reason

    @staticmethod
    def _halt(t: int) -> tuple[int, int]:
        raise _Halt

    def _compile(self, pc: int) -> Callable[[int], tuple[int, int]]:
        """Compile the block at bit address pc (VMError if it cannot be decoded)."""
        if not 0 <= pc < N_ADDRESSES:
            raise VMError(f"the program jumped to bit address {pc}, outside the EEPROM")
        if self._stream_dirty:
            self._image_key = bytes(self.eeprom)
            self._stream = _stream_of(self._image_key)
            self._stream_dirty = False
        cached = _code_cache(self._image_key).get(pc)
        if cached is not None:  # another machine compiled this block of this image already
            code, low_byte = cached
            fn = self._compiler.bind(code)
            self._fns[pc] = fn
            self._code_low = min(self._code_low, low_byte)
            return fn
        try:
            block = self._compiler.compile_block(self._stream, pc, self._slots)
        except DecodeError as exc:
            if not self._code_modified:
                raise VMError(exc.message) from None
            # "the program will most likely crash" (M22 p.461): it halts, with the reason kept
            self.crash_message = exc.message

            def crashed(t: int) -> tuple[int, int]:
                return CRASH_PC, t

            self._fns[pc] = crashed
            return crashed
        self._fns[pc] = block.fn
        self._code_low = min(self._code_low, block.low_byte)
        _code_cache(self._image_key)[pc] = (block.code, block.low_byte)
        return block.fn

    def block_source(self, pc: int) -> str:
        """The generated Python of the block at `pc` (for debugging the VM)."""
        return self._compiler.compile_block(self._stream, pc, self._slots).source

    def _load_program(self) -> None:
        """(Re)read the header and drop every compiled block (after reset or a WRITE into code)."""
        self._image_key = bytes(self.eeprom)
        self._stream = _stream_of(self._image_key)
        self._stream_dirty = False
        self._instr_cache.clear()
        if not hasattr(self, "_start"):  # the header is checked once, at reset
            try:
                self._start, _slots = header(self._stream)
            except DecodeError as exc:
                raise VMError(exc.message) from None
        start = self._start
        # RETURN reads slot ID at bit 14·ID; IDs above the GOSUB count (only from damaged code)
        # read whatever the stream holds there, as the firmware would
        entry = _code_cache(self._image_key)
        slots = entry.get("slots")
        if slots is None:
            slots = entry["slots"] = self._stream.addresses(0, 256)
        self._slots[:] = slots
        self._fns[:N_ADDRESSES] = [None] * N_ADDRESSES  # in place: run() holds the list
        self._code_low = min(EEPROM_SIZE, 2047 - (start - 1) // 8)
        if not hasattr(self, "_pc"):
            self._pc = start

    # ---- environment of the generated code --------------------------------------------------

    def _make_env(self) -> dict:
        return {
            "__builtins__": {"max": max, "min": min},  # MIN / MAX; nothing else is reachable
            "r": self._words,
            "LIM": self._lim,
            "N": self._executed,
            "S": self._stack,
            "SP": self._sp,
            "EW": self.eeprom_writes,
            "ee": self.eeprom,
            "isqrt": math.isqrt,
            "SIN": ops.SIN_TABLE,
            "COS": ops.COS_TABLE,
            "ABS": ops.op_abs,
            "DIV": ops.op_div,
            "MOD": ops.op_mod,
            "SHL": ops.op_shl,
            "SHR": ops.op_shr,
            "DIG": ops.op_dig,
            "REV": ops.op_rev,
            "HYP": ops.op_hyp,
            "ATN": ops.op_atn,
            "RND": ops.random_next,
            "FMT": ops.format_number,
            "BYTE1": lambda v: bytes((v & 255,)),
            "STRB": self._str_bytes,
            "INS": self._ins_value,
            "INB": self._in_bit,
            "SYNC": self._sync,
            "RD": self._read_var,
            "WR": self._write_var,
            "RET": self._return,
            "WRITE": self._eeprom_write,
            "PINOP": self._pin_op,
            "PULSOUT": self._pulsout,
            "PULSIN": self._pulsin,
            "RCTIME": self._rctime,
            "COUNT": self._count,
            "FREQOUT": self._freqout,
            "DTMF": self._dtmfout,
            "XOUT": self._xout,
            "PWM": self._pwm,
            "NAP": self._nap,
            "SLEEP": self._sleep,
            "SEROUT": self._serout,
            "SEROUTF": self._serout_flow,
            "SHIFTOUT": self._shiftout,
            "SHIFTIN": self._shiftin,
            "BUTTON": self._button,
            "SERIN": self._serin,
        }

    # ---- RAM access with addresses computed at run time -------------------------------------

    def _read_var(self, t: int, size: int, addr: int) -> int:
        """Indexed read: the address wraps inside the 32-byte RAM."""
        addr %= (256, 64, 32, 16)[size]
        bits = oc.SIZE_BITS[size]
        bitpos = addr * bits
        w, s = bitpos >> 4, bitpos & 15
        word = self._ins_value(t) if w == 0 else self._words[w]
        return (word >> s) & ((1 << bits) - 1)

    def _write_var(self, t: int, size: int, addr: int, value: int) -> None:
        """Indexed write: the address wraps inside the RAM; stores into INS are lost."""
        addr %= (256, 64, 32, 16)[size]
        bits = oc.SIZE_BITS[size]
        bitpos = addr * bits
        w, s = bitpos >> 4, bitpos & 15
        if w == 0:
            return
        m = ((1 << bits) - 1) << s
        self._words[w] = (self._words[w] & ~m & 0xFFFF) | ((value << s) & m)
        if w in (1, 2):
            self._sync(t)

    def _str_bytes(self, addr_flags: int, n: int) -> bytes:
        """STR output: n RAM bytes from a byte address, stopping at a 0 when flagged 0x200."""
        stop_at_zero = bool(addr_flags & oc.STR_NO_LENGTH)
        addr = addr_flags & 0xFF
        out = bytearray()
        ram = self.ram
        for i in range(n):
            b = ram[(addr + i) & 31]
            if stop_at_zero and b == 0:
                break
            out.append(b)
        return bytes(out)

    # ---- pins --------------------------------------------------------------------------------

    def _sample(self, t: int, pin: int) -> int:
        """Level of an input pin at time t: the first device that drives it, else 0."""
        for sample in self._on_sample:
            v = sample(t, pin)
            if v is not None:
                return v & 1
        return 0

    def _ins_value(self, t: int) -> int:
        """INS: output pins read their own latch, inputs read the devices."""
        dirs, outs = self._words[2], self._words[1]
        value = outs & dirs
        if self._on_sample:  # else every input reads 0
            for p in range(16):
                if not dirs >> p & 1 and self._sample(t, p):
                    value |= 1 << p
        return value

    def _in_bit(self, t: int, pin: int) -> int:
        """One pin read (IN9, ...): an output reads its latch, an input asks the devices."""
        w = self._words
        if w[2] >> pin & 1:
            return w[1] >> pin & 1
        for sample in self._on_sample:  # _sample, inlined: this is the sensor loop's read
            v = sample(t, pin)
            if v is not None:
                return v & 1
        return 0

    def _sync(self, t: int) -> None:
        """Tell the devices about every pin whose direction or driven level changed."""
        dirs, outs = self._words[2], self._words[1]
        ld, lo = self._ldirs, self._louts
        changed = (dirs ^ ld) | ((outs ^ lo) & dirs)
        self._ldirs, self._louts = dirs, outs
        if changed and self._on_level:
            for p in range(16):
                if changed >> p & 1:
                    out = bool(dirs >> p & 1)
                    v = outs >> p & 1
                    for level in self._on_level:
                        level(t, p, v, out)

    def _set_pin(self, t: int, pin: int, direction: int | None, out: int | None) -> None:
        pin &= 15
        bit = 1 << pin
        w = self._words
        if direction is not None:
            w[2] = (w[2] | bit) if direction else (w[2] & ~bit & 0xFFFF)
        if out is not None:
            w[1] = (w[1] | bit) if out else (w[1] & ~bit & 0xFFFF)
        if w[2] != self._ldirs or w[1] != self._louts:  # else _sync has nothing to tell
            self._sync(t)

    def _pin_op(self, t: int, pin: int, what: str) -> None:
        """HIGH LOW TOGGLE INPUT OUTPUT REVERSE (pin numbers above 15 use their low 4 bits)."""
        p = pin & 15
        if what == "HIGH":
            self._set_pin(t, p, 1, 1)
        elif what == "LOW":
            self._set_pin(t, p, 1, 0)
        elif what == "TOGGLE":
            self._set_pin(t, p, 1, (self._words[1] >> p & 1) ^ 1)
        elif what == "INPUT":
            self._set_pin(t, p, 0, None)
        elif what == "OUTPUT":
            self._set_pin(t, p, 1, None)
        else:  # REVERSE
            self._set_pin(t, p, (self._words[2] >> p & 1) ^ 1, None)

    def _pulsout(self, t: int, pin: int, d: int) -> int:
        """PULSOUT: pin made an output, inverted for d × 2 µs, restored."""
        p = pin & 15
        w = self._words
        w[2] |= 1 << p  # the pin becomes an output (in a servo loop it is one already)
        if w[2] != self._ldirs or w[1] != self._louts:
            self._sync(t)
        width = 2 * d
        if width:
            for pulse in self._on_pulse:
                pulse(t, p, width)
        return t + width

    def _wait_level(self, t: int, pin: int, level: int, limit_us: int, step: int = 2) -> int | None:
        """First time ≥ t (in `step` µs) at which the pin reads `level`, or None within limit_us."""
        if not self._on_sample:  # no device drives any pin: all read 0
            return t if level == 0 else None
        end = t + limit_us
        while t <= end:
            if self._sample(t, pin) == level:
                return t
            t += step
        return None

    def _pulsin(self, t: int, pin: int, state: int) -> tuple[int, int]:
        """PULSIN: wait for an edge into `state`, time the pulse in 2 µs units; 0 after 131 ms."""
        p = pin & 15
        self._set_pin(t, p, 0, None)
        s = state & 1
        limit = 131_070
        # the start edge: the pin must first be in the other state, then change to s
        t0 = self._wait_level(t, p, 1 - s, limit)
        if t0 is None:
            return t + limit, 0
        t1 = self._wait_level(t0, p, s, limit - (t0 - t))
        if t1 is None:
            return t + limit, 0
        t2 = self._wait_level(t1, p, 1 - s, limit)
        if t2 is None:
            return t1 + limit, 0
        return t2, min((t2 - t1) // 2, 0xFFFF)

    def _rctime(self, t: int, pin: int, state: int) -> tuple[int, int]:
        """RCTIME: 2 µs units while the pin stays in `state`; 1 if it is not in it; 0 past 65535."""
        p = pin & 15
        self._set_pin(t, p, 0, None)
        s = state & 1
        level = self._sample(t, p) if self._on_sample else 0
        if level != s:
            return t + 2, 1
        t1 = self._wait_level(t, p, 1 - s, 131_070)
        if t1 is None:
            return t + 131_072, 0
        return t1, max(1, (t1 - t) // 2)

    def _count(self, t: int, pin: int, ms: int) -> tuple[int, int]:
        """COUNT: full cycles seen on the pin during ms milliseconds (sampled every 4 µs)."""
        p = pin & 15
        self._set_pin(t, p, 0, None)
        end = t + ms * 1000
        if not self._on_sample:
            return end, 0
        cycles = 0
        first = last = self._sample(t, p)
        edges = 0
        tt = t + 4
        while tt < end:
            v = self._sample(tt, p)
            if v != last:
                edges += 1
                last = v
                if v == first and edges % 2 == 0:
                    cycles += 1
            tt += 4
        return end, min(cycles, 0xFFFF)

    def _freqout(self, t: int, pin: int, ms: int, f1: int, f2: int) -> int:
        """FREQOUT: a tone burst event; the pin is an output (left low) for ms milliseconds."""
        p = pin & 15
        bit = 1 << p
        w = self._words
        w[2] |= bit  # an output (in a sensor loop it is one already) ...
        w[1] &= ~bit & 0xFFFF  # ... left low
        if w[2] != self._ldirs or w[1] != self._louts:
            self._sync(t)
        dur = ms * 1000
        for tone in self._on_tone:
            tone(t, p, dur, f1, f2)
        return t + dur

    def _dtmfout(self, t: int, pin: int, on: int, off: int, keys: Iterable[int]) -> int:
        """DTMFOUT: each key a two-tone burst of `on` ms, then `off` ms of silence; pin -> input."""
        p = pin & 15
        self._set_pin(t, p, 1, 0)
        for k in keys:
            lo, hi = _DTMF[k & 15]
            for tone in self._on_tone:
                tone(t, p, on * 1000, lo, hi)
            t += (on + off) * 1000
        self._set_pin(t, p, 0, None)
        return t

    def _xout(self, t: int, mpin: int, zpin: int, items: Iterable[tuple[int, int]]) -> int:
        """XOUT: mpin a low output, zpin an input; assumes 60 Hz mains, 11 cycles per code sent."""
        self._set_pin(t, mpin, 1, 0)
        self._set_pin(t, zpin, 0, None)
        for _code, inv_cycles in items:
            cycles = inv_cycles ^ 0xFFFF  # each item carries ~cycles (tokens.md §4.1)
            t += cycles * 11 * 16_667
        return t

    def _pwm(self, t: int, pin: int, duty: int, cycles: int) -> int:
        """PWM: `cycles` × 1.152 ms of output, then the pin becomes an input (EME-PWM)."""
        p = pin & 15
        self._set_pin(t, p, 1, None)
        dur = (cycles & 255) * 1152
        for pwm in self._handlers["pwm"]:
            pwm(t, p, dur, duty & 255)
        t += dur
        self._set_pin(t, p, 0, None)
        return t

    def _nap(self, t: int, n: int) -> int:
        """NAP n: (2^n) x 18 ms of low power, ended by a watchdog reset (M22 p.285-286)."""
        return self._watchdog_sleep(t, 1, 18_000 << (n & 7))

    def _sleep(self, t: int, s: int) -> int:
        """SLEEP: seconds rounded up to 2.304 s periods, one watchdog wake each (M22 p.441)."""
        return self._watchdog_sleep(t, -(-s * 1000 // 2304), 2_304_000)

    def _watchdog_sleep(self, t: int, naps: int, period_us: int) -> int:
        """`naps` watchdog periods of low power. Each ends with the reset's output glitch: for
        the last 18 ms of the period every output pin is an input, then the outputs come back
        (M22 p.286: "all pins are inputs for ~18 ms, then restored")."""
        w = self._words
        for _ in range(naps):
            t += period_us - _GLITCH_US
            dirs = w[2]
            if dirs:
                w[2] = 0
                self._sync(t)
                w[2] = dirs
                self._sync(t + _GLITCH_US)
            t += _GLITCH_US
        return t

    def _shiftout(self, t: int, dpin: int, cpin: int, mode: int,
                  items: Iterable[tuple[int, int]]) -> int:
        """SHIFTOUT: clock and data outputs; per bit: data set, clock high 14 µs, low 46 µs."""
        self._set_pin(t, cpin, 1, 0)
        self._set_pin(t, dpin, 1, None)
        for bits, value in items:
            bits = bits & 31 or 16
            order = range(bits - 1, -1, -1) if mode & 1 else range(bits)
            for i in order:
                self._set_pin(t, dpin, 1, value >> i & 1)
                self._set_pin(t, cpin, 1, 1)
                t += 14
                self._set_pin(t, cpin, 1, 0)
                t += 46
        return t

    def _shiftin(self, t: int, dpin: int, cpin: int, mode: int,
                 counts: Iterable[int]) -> tuple[int, list[int]]:
        """SHIFTIN: MSBPRE 0, LSBPRE 1, MSBPOST 2, LSBPOST 3; bits land in the low end."""
        self._set_pin(t, cpin, 1, 0)
        self._set_pin(t, dpin, 0, None)
        out = []
        for bits in counts:
            bits = bits & 31 or 16
            value = 0
            for i in range(bits):
                if mode & 2:  # POST: clock, then sample
                    self._set_pin(t, cpin, 1, 1)
                    t += 14
                    self._set_pin(t, cpin, 1, 0)
                    b = self._in_bit(t, dpin & 15)
                    t += 46
                else:
                    b = self._in_bit(t, dpin & 15)
                    self._set_pin(t, cpin, 1, 1)
                    t += 14
                    self._set_pin(t, cpin, 1, 0)
                    t += 46
                if mode & 1:  # LSB first
                    value |= b << i
                else:
                    value = (value << 1) | b
            out.append(value & 0xFFFF)
        return t, out

    def _button(self, t: int, pin: int, down: int, delay: int, rate: int, ws: int,
                target: int) -> tuple[int, int, bool]:
        """BUTTON (workspace algorithm chosen, see stampgen.vm): returns (t, new ws, branch)."""
        p = pin & 15
        self._set_pin(t, p, 0, None)
        pressed = self._in_bit(t, p) == (down & 1)
        delay &= 255
        ws &= 255
        if not pressed:
            act, ws = False, 0
        elif delay == 0:
            act = True
        elif ws == 0:
            act, ws = True, delay
        elif delay == 255:
            act = False
        else:
            ws -= 1
            act = ws == 0
            if act:
                ws = max(1, rate & 255)
        return t, ws, act == bool(target & 1)

    # ---- EEPROM and GOSUB ---------------------------------------------------------------------

    def _eeprom_write(self, loc: int, value: int) -> bool:
        """WRITE of a changed byte (the generated code counts the write and masks loc to 11
        bits); True when it changed compiled code, which is then dropped for recompilation."""
        self.eeprom[loc] = value
        self._stream_dirty = True  # blocks compiled from now on see the new byte
        if self._program_low is None:
            self._program_low = _program_low_of(self._loaded, self._start)
        if loc >= self._program_low:
            self._code_modified = True
        if loc >= self._code_low:
            self._load_program()
            return True
        return False

    def _return(self) -> int:
        """Pop a GOSUB ID from the 4-entry circular stack (GOSUB pushes inline: a 5th nested
        GOSUB overwrites the oldest) and go to its return slot; a never-used entry holds ID 0,
        whose slot is the start address."""
        self._sp[0] -= 1
        return self._slots[self._stack[self._sp[0] & 3]]

    # ---- serial ---------------------------------------------------------------------------------

    def _serout(self, t: int, pin: int, mode: int, pace: int, data: bytes) -> int:
        """SEROUT / DEBUG: bytes leave one by one, 10 bit periods each (+ pace ms between).

        In 7E1 modes each byte goes out as its 8-bit frame: 7 data bits, even parity in bit 7.
        Open baud modes ($8000) drive only the active level; the idle level is left to the
        line's pull resistor, so the pin is an input between bits and after the SEROUT.
        """
        baud, period, seven, inverted = baud_of(mode)
        if seven:
            data = bytes(_with_parity(b) for b in data)
        if pin >= 16:
            self._debug.extend(data)
            p = 16
        elif mode & 0x8000:
            p = pin & 15
            self._set_pin(t, p, 0, None)
        else:
            p = pin & 15
            self._set_pin(t, p, 1, 0 if inverted else 1)  # the idle (stop-bit) level
        step = 10 * period + pace * 1000
        on_serial = self._on_serial
        for b in data:
            for serial in on_serial:
                serial(t, p, b, baud)
            t += step
        return t

    def _serout_flow(self, t: int, addr: int, vals: tuple[int, ...],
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
        if self._resuming == addr:  # a retry: keep the bytes sent and the deadline
            sent, deadline = self._serout_sent, self._wait_deadline or math.inf
        else:
            sent = 0
            deadline = t + vals[-4] * 1000 if tlabel is not None else math.inf
        self._resuming = None
        self._wait_deadline = None
        self._set_pin(t, fpin, 0, None)
        self._set_pin(t, dpin, 1, 0 if inverted else 1)
        while sent < len(data):
            while self._sample(t, fpin) != go:
                t += period  # the line is watched once per bit time
                if t >= deadline:
                    return tlabel, t
                if t >= self._limit:
                    self._serout_sent = sent
                    return self._wait(addr, deadline, t)
            t = self._serout(t, dpin, mode, 0, data[sent:sent + 1])
            sent += 1
        return ins.end, t

    def _receive(self, t: int, pin: int, baud: int) -> int | None:
        """Next received byte for SERIN on `pin`, or None if none is there (yet).

        Bytes are read through a buffer with a position, so an unfinished SERIN can put them
        back; a device pin's buffer is refilled by asking the devices for one more byte.
        """
        buf = self._rx_buffer(pin)
        data, pos = buf
        if pos >= len(data) and pin < 16:
            for receive in self._handlers["receive"]:
                b = receive(t, pin, baud)
                if b is not None:
                    data.append(b & 255)
                    break
        if pos < len(data):
            buf[1] = pos + 1
            return data[pos]
        return None

    def _instr(self, addr: int) -> Instr:
        """The decoded instruction at `addr` (for the helpers that read their own fields)."""
        ins = self._instr_cache.get(addr)
        if ins is None:
            ins = self._instr_cache[addr] = decode_at(self._stream, addr)
        return ins

    def _serin(self, t: int, addr: int, vals: tuple[int, ...]) -> tuple[int, int]:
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
            self._set_pin(t, pin, 0, None)
        fpin = vals[-1] & 15 if flow else None
        if fpin is not None:
            self._set_pin(t, fpin, 1, 1 if inverted else 0)  # go

        def leave(target: int, t_end: float) -> tuple[int, int]:
            if fpin is not None:
                self._set_pin(t_end, fpin, 1, 0 if inverted else 1)  # stop
            return target, t_end

        saved_words = list(self._words)
        buf = self._rx_buffer(pin)
        saved_pos = buf[1]
        if self._resuming == addr and self._wait_deadline is not None:
            deadline = self._wait_deadline  # a retry keeps the timeout of the first attempt
        else:
            deadline = math.inf if timeout_ms is None else t + timeout_ms * 1000
        self._resuming = None
        self._wait_deadline = None
        while True:
            try:
                ok, t_done = self._serin_items(t, ins, pin, baud, period,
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
                if self._input_closed or self._limit == math.inf:
                    if timeout_ms is not None:
                        return leave(tlabel, max(t, deadline))
                    return self._wait(addr, deadline, t)
                if deadline <= self._limit:
                    return leave(tlabel, max(t, deadline))
                return self._wait(addr, deadline, max(t, self._limit))
            # a device pin: poll every ms in virtual time
            t += 1000
            if t >= deadline:
                return leave(tlabel, max(t - 1000, deadline))
            if t >= self._limit:
                return self._wait(addr, deadline, t)

    def _wait(self, addr: int, deadline: float, t: int) -> tuple[int, int]:
        """Leave the run waiting for input at SERIN `addr` (retried by the next run)."""
        self._wait_resume = addr
        self._wait_deadline = deadline if deadline < math.inf else None
        self._executed[0] -= 1  # counted again when it is retried
        return WAIT_PC, math.ceil(t)  # whole µs, also when a float limit was reached

    def _rx_buffer(self, pin: int) -> list:
        """[bytes received, read position] for SERIN on a pin (16 = the fed DEBUGIN input)."""
        if pin >= 16:
            return self._rx16
        return self._rx.setdefault(pin, [bytearray(), 0])

    def _serin_items(self, t: int, ins: Instr, pin: int, baud: int, period: int,
                     seven: bool, check_parity: bool) -> tuple[bool, int]:
        """Try to run every input item with the bytes available; (False, t) if they run out.

        Raises _ParityError when `check_parity` and a 7E1 frame has odd parity.
        """
        byte_us = 10 * period

        def get() -> int | None:
            nonlocal t
            b = self._receive(t, pin, baud)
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
                ram = self.ram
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

    def _eval(self, t: int, items: tuple[Item, ...]) -> list[int]:
        """Interpret an inline expression (slow path used by SERIN) and return its values."""
        stack: list = []
        lines: list[str] = []
        self._compiler.run_items(items, stack, lines)
        env = dict(self._env)
        env["t"] = t
        for line in lines:
            exec(line, env)
        return [eval(self._compiler.val(n), env) for n in stack]

    def _store(self, t: int, wr: tuple[Item, ...], value: int) -> None:
        """Store a value through a Wr field (slow path used by SERIN)."""
        lines: list[str] = []
        self._compiler.store(wr, str(value & 0xFFFF), lines)
        env = dict(self._env)
        env["t"] = t
        for line in lines:
            exec(line, env)
