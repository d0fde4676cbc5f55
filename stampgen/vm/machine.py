"""The virtual BS2: RAM, EEPROM, a virtual microsecond clock and the run loop.

`Machine(eeprom)` runs a 2048-byte image. Blocks of instructions are compiled to Python once
(`codegen.py`) and cached by bit address; a WRITE into the program's bytes drops the cache. The
generated code calls helpers for everything that is not plain arithmetic. The machine is three
named parts: this module's run loop (block table, compilation, EEPROM writes, GOSUB/RETURN,
RAM at computed addresses), the pins and their devices (`pins.PinIO`) and the serial channel,
DEBUG/DEBUGIN and SERIN/SEROUT (`serial.SerialChannel`).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable

from stampgen.errors import StampgenError
from stampgen.pbasic import opcodes as oc
from stampgen.vm import ops
from stampgen.vm.cache import DEFAULT_CACHE, CodeCache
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
    decode_at,
    header,
)
from stampgen.vm.devices import Device
from stampgen.vm.pins import PinIO, Pins
from stampgen.vm.serial import SerialChannel, baud_of

GOSUB_DEPTH = 4  # BS2: 4 nested GOSUBs (M22 p.209)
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


class _Halt(Exception):
    """Raised by the sentinel entries of the block table to leave the run loop."""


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

    `cache` holds the compiled code of blocks for the machines that run the same image
    (stampgen.vm.cache; default the bounded process-wide DEFAULT_CACHE).
    """

    def __init__(self, eeprom: bytes | bytearray, cache: CodeCache | None = None) -> None:
        if len(eeprom) != EEPROM_SIZE:
            raise StampgenError(
                f"a BS2 EEPROM image is {EEPROM_SIZE} bytes, this one has {len(eeprom)}"
            )
        self.eeprom = bytearray(eeprom)
        #: compiled code shared with the machines that run the same image
        self.cache = DEFAULT_CACHE if cache is None else cache
        #: how many times each EEPROM byte was written by WRITE
        self.eeprom_writes = [0] * EEPROM_SIZE
        self._words = [0] * 16
        #: the pins and the devices attached to them
        self._io = PinIO(self._words)
        self._handlers = self._io.handlers
        self._executed = [0]  # instructions executed, counted by the generated code
        #: DEBUG / DEBUGIN and SERIN / SEROUT
        self._serial = SerialChannel(self._io, self._words, self._executed, self._instr,
                                     self._eval, self._store, self._write_var, lambda: self.ram)
        self._stack = [0] * GOSUB_DEPTH  # GOSUB IDs, a circular buffer
        self._sp = [0]  # its pointer (only the low 2 bits matter), shared with generated code
        self._slots: list[int] = []  # return slot addresses by GOSUB ID (256 entries)
        self._t = 0
        self._limit = math.inf
        self._lim = [math.inf]  # the run's time limit, seen by the generated code
        self._stream_dirty = False
        self._instr_cache: dict[int, Instr] = {}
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
        words[0] = self._io.ins_value(self._t)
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
        return bytes(self._serial.debug)

    @property
    def devices(self) -> tuple[Device, ...]:
        """The attached devices, in the order they were attached (and are told of events)."""
        return tuple(self._io.devices)

    def attach(self, device: Device) -> Device:
        """Plug a device into the pins; it sees every event from now on. Returns the device."""
        return self._io.attach(device)

    def feed_input(self, data: bytes | str, t_us: int | None = None) -> None:
        """Queue bytes for DEBUGIN / SERIN on pin 16 (str is sent as Latin-1).

        `t_us`, if given, is when they arrive: a program waiting for them resumes no earlier.
        """
        if isinstance(data, str):
            data = data.encode("latin-1")
        self._serial.rx16[0].extend(data)
        if t_us is not None:
            self._serial.input_time = max(self._serial.input_time, int(t_us))

    def close_input(self) -> None:
        """No more input will be fed: waits without a timeout end the run (StopReason.INPUT)."""
        self._serial.input_closed = True

    @property
    def pending_input(self) -> int:
        """Fed bytes not yet read by the program."""
        return len(self._serial.rx16[0]) - self._serial.rx16[1]

    @property
    def input_wait_until_us(self) -> float | None:
        """While the program waits for input (the last run returned StopReason.INPUT): when
        that wait's timeout expires (µs; inf without one). None when it is not waiting.

        Until then, or until input comes, running it again changes nothing: a test bench may
        let the clock jump there.
        """
        if self._pc != WAIT_PC:
            return None
        deadline = self._serial.wait_deadline
        return math.inf if deadline is None else float(deadline)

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
        self._serial.limit = limit
        self._lim[0] = limit
        fns = self._fns
        pc, t = self._pc, self._t
        if pc == WAIT_PC:
            pc = self._serial.wait_resume
            self._serial.resuming = pc
            t = max(t, self._serial.input_time)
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
            exc.debug = bytes(self._serial.debug)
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
            self._stream = self.cache.stream(self._image_key)
            self._stream_dirty = False
        cached = self.cache.block(self._image_key, pc)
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
        self.cache.put_block(self._image_key, pc, block.code, block.low_byte)
        return block.fn

    def block_source(self, pc: int) -> str:
        """The generated Python of the block at `pc` (for debugging the VM)."""
        return self._compiler.compile_block(self._stream, pc, self._slots).source

    def _load_program(self) -> None:
        """(Re)read the header and drop every compiled block (after reset or a WRITE into code)."""
        self._image_key = bytes(self.eeprom)
        self._stream = self.cache.stream(self._image_key)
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
        self._slots[:] = self.cache.slots(self._image_key, self._stream)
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
            "INS": self._io.ins_value,
            "INB": self._io.in_bit,
            "SYNC": self._io.sync,
            "RD": self._read_var,
            "WR": self._write_var,
            "RET": self._return,
            "WRITE": self._eeprom_write,
            "PINOP": self._io.pin_op,
            "PULSOUT": self._io.pulsout,
            "PULSIN": self._io.pulsin,
            "RCTIME": self._io.rctime,
            "COUNT": self._io.count,
            "FREQOUT": self._io.freqout,
            "DTMF": self._io.dtmfout,
            "XOUT": self._io.xout,
            "PWM": self._io.pwm,
            "NAP": self._io.nap,
            "SLEEP": self._io.sleep,
            "SEROUT": self._serial.serout,
            "SEROUTF": self._serial.serout_flow,
            "SHIFTOUT": self._io.shiftout,
            "SHIFTIN": self._io.shiftin,
            "BUTTON": self._io.button,
            "SERIN": self._serial.serin,
        }

    # ---- RAM access with addresses computed at run time -------------------------------------

    def _read_var(self, t: int, size: int, addr: int) -> int:
        """Indexed read: the address wraps inside the 32-byte RAM."""
        addr %= (256, 64, 32, 16)[size]
        bits = oc.SIZE_BITS[size]
        bitpos = addr * bits
        w, s = bitpos >> 4, bitpos & 15
        word = self._io.ins_value(t) if w == 0 else self._words[w]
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
            self._io.sync(t)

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

    # ---- EEPROM and GOSUB ---------------------------------------------------------------------

    def _eeprom_write(self, loc: int, value: int) -> bool:
        """WRITE of a changed byte (the generated code counts the write and masks loc to 11
        bits); True when it changed compiled code, which is then dropped for recompilation."""
        self.eeprom[loc] = value
        self._stream_dirty = True  # blocks compiled from now on see the new byte
        if self._program_low is None:
            self._program_low = self.cache.program_low(self._loaded, self._start)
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

    def _instr(self, addr: int) -> Instr:
        """The decoded instruction at `addr` (for the helpers that read their own fields)."""
        ins = self._instr_cache.get(addr)
        if ins is None:
            ins = self._instr_cache[addr] = decode_at(self._stream, addr)
        return ins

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


__all__ = ["GOSUB_DEPTH", "Machine", "Pins", "StopReason", "VMError", "baud_of"]
