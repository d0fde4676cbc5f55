"""The `emulate` and `disasm` commands' logic (stampgen/cli.py only parses their options)."""

from __future__ import annotations

import csv
import io
import json
import math
import re
import sys
import time
from pathlib import Path
from typing import BinaryIO

from stampgen.errors import StampgenError, UsageError
from stampgen.files import write_atomic
from stampgen.vm.devices import Device
from stampgen.vm.emulate import load_program, run_stats
from stampgen.vm.machine import Machine, StopReason, VMError

_ESCAPES = {"r": "\r", "n": "\n", "t": "\t", "\\": "\\", "0": "\0"}


def unescape(text: str) -> bytes:
    r"""`--input` text to bytes: \r \n \t \\ \0 and \xHH escapes, other characters as Latin-1."""

    def repl(m: re.Match[str]) -> str:
        s = m.group(1)
        if s.startswith("x"):
            return chr(int(s[1:], 16))
        return _ESCAPES[s]

    try:
        return re.sub(r"\\(x[0-9A-Fa-f]{2}|[rnt\\0])", repl, text).encode("latin-1")
    except UnicodeEncodeError:
        raise UsageError("--input: only characters 0..255 can be sent to the Stamp") from None


class StdoutDebug(Device):
    """Writes the bytes sent to the programming port (pin 16) to a binary stream as they come."""

    def __init__(self, out: BinaryIO) -> None:
        self.out = out

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        if pin == 16:
            self.out.write(bytes((byte,)))
            if byte in (10, 13):
                self.out.flush()

    def finish(self, t_us: float) -> None:
        self.out.flush()


class TraceRecorder(Device):
    """Records every pin event for `--trace` (CSV: t_us, pin, event, value, detail)."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
        self.rows.append((t_us, pin, "level", value, "output" if output else "input"))

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.rows.append((t_us, pin, "pulse", width_us, "width_us"))

    def tone(self, t_us: float, pin: int, duration_us: float, freq1: int, freq2: int) -> None:
        self.rows.append((t_us, pin, "tone", duration_us, f"{freq1} {freq2}"))

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        self.rows.append((t_us, pin, "serial", byte, str(baud)))

    def pwm(self, t_us: float, pin: int, duration_us: float, duty: int) -> None:
        self.rows.append((t_us, pin, "pwm", duration_us, f"duty {duty}"))

    def csv_text(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["t_us", "pin", "event", "value", "detail"])
        w.writerows(self.rows)
        return buf.getvalue()


def emulate_command(program: str, max_time: float, input_text: str | None,
                    input_file: str | None, trace_path: str | None, stats: bool) -> None:
    """Run PROGRAM; DEBUG to stdout; notes, stats and errors to stderr."""
    if input_text is not None and input_file is not None:
        raise UsageError("give --input or --input-file, not both")
    if not math.isfinite(max_time):
        raise UsageError(f"--max-time: give a finite number of seconds, not {max_time}")
    data = b""
    if input_text is not None:
        data = unescape(input_text)
    elif input_file is not None:
        try:
            data = Path(input_file).read_bytes()
        except OSError as exc:
            raise StampgenError(f"{input_file}: cannot read ({exc.strerror or exc})") from None
    image = load_program(program)
    m = Machine(image)
    m.attach(StdoutDebug(sys.stdout.buffer))
    trace = m.attach(TraceRecorder()) if trace_path else None
    m.feed_input(data)
    m.close_input()
    start = time.perf_counter()
    try:
        reason = m.run(until_us=max_time * 1e6)
    except VMError as exc:  # the DEBUG output until then is out already; say where it stopped
        sys.stdout.buffer.flush()
        if exc.debug and exc.debug[-1] != 10 and sys.stdout.isatty():
            sys.stdout.buffer.write(b"\n")  # the error line must not overwrite the last one
            sys.stdout.buffer.flush()
        raise VMError(stopped_message(exc)) from None
    finally:
        sys.stdout.buffer.flush()
        if trace is not None:  # also when the VM stops with an error: the events up to it
            write_atomic(trace_path, trace.csv_text())
    wall = time.perf_counter() - start
    if reason is StopReason.TIME:
        print(f"stampgen: note: stopped at the virtual time limit ({max_time:g} s); "
              "the program had not ended (use --max-time to run longer)", file=sys.stderr)
    elif reason is StopReason.INPUT:
        print(f"stampgen: note: the program waits for more DEBUGIN/SERIN input (or a SEROUT "
              f"flow-control go) at {m.time_us / 1e6:.6f} s (give input with --input or "
              "--input-file)", file=sys.stderr)
    if stats:
        print(json.dumps(run_stats(m, wall, reason)), file=sys.stderr)
    if reason is StopReason.CRASH:  # "the program will most likely crash" (M22 p.461)
        raise StampgenError(f"the program wrote over its own code with WRITE and crashed at "
                            f"{m.time_us / 1e6:.6f} s: {m.crash_message}")


def stopped_message(exc: VMError) -> str:
    """The one line for a run that stopped with a VMError: when, after how many statements, and
    why (the reason names the bit address, as `stampgen disasm` lists it; its EEPROM byte too)."""
    where = f" (EEPROM byte ${2047 - exc.address // 8:03X})" if 0 <= exc.address < 16384 else ""
    n = exc.statements
    return (f"the program stopped at {exc.time_us / 1e6:.6f} s after {n} "
            f"statement{'' if n == 1 else 's'}: {exc.message}{where}")


def disasm_command(program: str, items: bool = False) -> None:
    """Print the listing of PROGRAM's decoded instructions."""
    from stampgen.vm.disasm import disassemble

    image = load_program(program)
    for line in disassemble(image, items=items):
        print(line)
