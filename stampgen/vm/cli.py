"""The `emulate` and `disasm` commands' logic (stampgen/cli.py only parses their options)."""

from __future__ import annotations

import json
import math
import re
import sys
import time
from pathlib import Path
from typing import BinaryIO

from stampgen.errors import StampgenError, UsageError
from stampgen.files import refuse_same_file
from stampgen.vm.devices import Device
from stampgen.vm.emulate import load_program, run_stats
from stampgen.vm.machine import Machine, StopReason, VMError
from stampgen.vm.trace import TraceRecorder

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


def emulate_command(program: str, max_time: float, input_text: str | None,
                    input_file: str | None, trace_path: str | None, stats: bool) -> None:
    """Run PROGRAM; DEBUG to stdout; notes, stats and errors to stderr."""
    if input_text is not None and input_file is not None:
        raise UsageError("give --input or --input-file, not both")
    if not math.isfinite(max_time):
        raise UsageError(f"--max-time: give a finite number of seconds, not {max_time}")
    refuse_same_file([("--trace", trace_path)], [program, input_file])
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
    trace = m.attach(TraceRecorder(trace_path)) if trace_path else None
    m.feed_input(data)
    m.close_input()
    start = time.perf_counter()
    try:
        reason = m.run(until_us=max_time * 1e6)
    except BaseException as exc:  # a VM error ends the trace too; Ctrl-C: FILE.partial
        if trace is not None:
            trace.close(finished=isinstance(exc, VMError))
        raise
    finally:
        sys.stdout.buffer.flush()
    if trace is not None:
        trace.close(finished=True)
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


def disasm_command(program: str, items: bool = False) -> None:
    """Print the listing of PROGRAM's decoded instructions."""
    from stampgen.vm.disasm import disassemble

    image = load_program(program)
    for line in disassemble(image, items=items):
        print(line)
