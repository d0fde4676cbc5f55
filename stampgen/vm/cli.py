"""The `emulate` and `disasm` commands' logic (stampgen/cli.py only parses their options)."""

from __future__ import annotations

import io
import json
import math
import queue
import re
import sys
import threading
import time
from collections.abc import Callable
from typing import BinaryIO

from stampgen.errors import StampgenError, UsageError
from stampgen.files import read_input, refuse_same_file
from stampgen.verbosity import say, verbose
from stampgen.vm.devices import Device
from stampgen.vm.emulate import load_program, run_stats
from stampgen.vm.machine import Machine, StopReason, VMError
from stampgen.vm.trace import TraceRecorder

_ESCAPES = {"r": "\r", "n": "\n", "t": "\t", "\\": "\\", "0": "\0"}


def unescape(text: str) -> bytes:
    r"""`--input` text to bytes: \r \n \t \\ \0 and \xHH escapes, other characters as Latin-1."""

    def repl(m: re.Match[str]) -> str:
        s = m.group(1)
        if s is None:  # a typo like \xZZ must not be sent as the four characters it is
            shown = text[m.start():m.start() + 4]
            raise UsageError(f"--input: bad escape '{shown}' at character {m.start() + 1} "
                             r"(use \r \n \t \\ \0 or \xHH with two hex digits)")
        if s.startswith("x"):
            return chr(int(s[1:], 16))
        return _ESCAPES[s]

    try:
        return re.sub(r"\\(x[0-9A-Fa-f]{2}|[rnt\\0])?", repl, text).encode("latin-1")
    except UnicodeEncodeError:
        raise UsageError("--input: only characters 0..255 can be sent to the Stamp") from None


class StdoutDebug(Device):
    """Writes the bytes sent to the programming port (pin 16) to a binary stream as they come.

    `render`, if given, turns them into what is written (the DEBUG terminal's screen model,
    `stampgen.bridge.monitor.DebugRenderer`); without it the bytes go out unchanged (--raw).
    """

    def __init__(self, out: BinaryIO, render: Callable[[bytes], bytes] | None = None) -> None:
        self.out = out
        self.render = render

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        if pin == 16:
            data = bytes((byte,))
            self.out.write(data if self.render is None else self.render(data))
            if byte in (10, 13):
                self.out.flush()

    def finish(self, t_us: float) -> None:
        self.out.flush()


def _is_tty(stream: object) -> bool:
    try:
        return bool(stream.isatty())  # type: ignore[attr-defined]
    except (AttributeError, ValueError, OSError):
        return False


class Terminal:
    """`emulate` for a person: the keyboard as DEBUGIN, Ctrl-] to stop, rendered echo.

    Keys arrive on the keyboard thread and wait in a queue; the run loop (one thread, which
    also owns the renderer) feeds them to the machine at its current virtual time.
    """

    def __init__(self, out: BinaryIO, render: Callable[[bytes], bytes] | None) -> None:
        from stampgen.bridge.monitor import Keyboard

        self.out = out
        self.render = render
        self.keys: queue.Queue[bytes] = queue.Queue()
        self.quit = threading.Event()
        self._wake = threading.Event()  # a key, Ctrl-] or an error: the run loop looks now
        self.failed: list[BaseException] = []
        self.keyboard = Keyboard(sys.stdin.buffer, self._key, self._quit, self._fail)

    def _key(self, data: bytes) -> None:
        self.keys.put(data)
        self._wake.set()

    def _quit(self) -> None:
        self.quit.set()
        self._wake.set()

    def _fail(self, exc: BaseException) -> None:
        self.failed.append(exc)
        self._quit()

    def start(self) -> None:
        self.keyboard.start()

    def stop(self) -> None:
        self.keyboard.stop()

    def pump(self, m: Machine) -> None:
        """Typed keys to DEBUGIN now, and on screen as the Stamp's hardware echo shows them."""
        while True:
            try:
                data = self.keys.get_nowait()
            except queue.Empty:
                return
            m.feed_input(data, t_us=m.time_us)
            self.out.write(data if self.render is None else self.render(data))
            self.out.flush()

    def wait(self, seconds: float) -> None:
        """Sleep up to `seconds`, less if a key comes."""
        self._wake.wait(seconds)
        self._wake.clear()


def run_paced(m: Machine, limit_us: float, speed: float | None,
              terminal: Terminal | None) -> tuple[StopReason, bool]:
    """Run to `limit_us` virtual µs: `speed` virtual seconds per wall second (None: flat out),
    with typed keys fed as they come.  Returns (the last reason, stopped with Ctrl-]).

    Flat out without a keyboard is one `Machine.run`, as it always was.  Otherwise the run is
    cut in slices so that keys and Ctrl-] are seen at once and output keeps to the wall clock.
    """
    if speed is None and terminal is None:
        return m.run(until_us=limit_us), False
    start = time.perf_counter()
    while True:
        if terminal is not None:
            if terminal.failed:
                raise terminal.failed[0]
            if terminal.quit.is_set():
                return m.stop_reason or StopReason.TIME, True
            terminal.pump(m)
        if speed is None:
            target = m.time_us + 100_000  # 0.1 virtual s between looks at the keyboard
        else:
            target = (time.perf_counter() - start) * speed * 1e6
        target = min(target, limit_us)
        if target > m.time_us or m.time_us >= limit_us:
            reason = m.run(until_us=target)
            if reason in (StopReason.END, StopReason.STOP, StopReason.CRASH):
                return reason, False
            if m.time_us >= limit_us:
                return reason, False
            if reason is StopReason.INPUT and terminal is None:
                return reason, False  # input is closed: nothing more will come
        if speed is None:  # flat out: pause only while the program waits for a key
            pause = 0.05 if m.stop_reason is StopReason.INPUT else 0.0
        else:  # ahead of the wall clock (a PAUSE ran to its end): wait; at least a tick
            pause = min(max((m.time_us - target) / (speed * 1e6), 0.01), 0.05)
        if terminal is not None:
            terminal.wait(pause)
        elif pause > 0:
            time.sleep(pause)


def emulate_command(program: str, max_time: float | None, input_text: str | None,
                    input_file: str | None, trace_path: str | None, stats: bool,
                    raw: bool = False, fast: bool = False, speed: float | None = None,
                    as_json: bool = False, reference: bool = False) -> None:
    """Run PROGRAM; DEBUG to stdout; notes, stats and errors to stderr.

    On a terminal (stdin and stdout): real time unless --fast, the keyboard is DEBUGIN (when
    no --input is given), no time limit unless --max-time, Ctrl-] stops.  DEBUG goes through
    the monitor's screen model: ANSI on a terminal, lines on a pipe, bytes with --raw.
    With `as_json` the run is a script's: flat out, no keyboard, and one JSON object on stdout
    afterwards holds the DEBUG output with the run's outcome (`run_summary`).
    """
    if reference:
        given = [name for name, v in (("--input", input_text), ("--input-file", input_file),
                                      ("--trace", trace_path), ("--speed", speed),
                                      ("--json", as_json)) if v]
        if given:
            raise UsageError(f"--reference runs without {', '.join(given)} (the reference "
                             "interpreter has no DEBUGIN input, no trace and no pacing)")
        reference_command(program, 10.0 if max_time is None else max_time, stats, raw)
        return
    if input_text is not None and input_file is not None:
        raise UsageError("give --input or --input-file, not both")
    if fast and speed is not None:
        raise UsageError("give --fast or --speed X, not both")
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise UsageError(f"--speed: give a finite number of virtual seconds per second > 0, "
                         f"not {speed}")
    interactive = not as_json and _is_tty(sys.stdout) and _is_tty(sys.stdin)
    if max_time is None:
        max_time = math.inf if interactive else 10.0
    elif not (math.isfinite(max_time) and max_time > 0):  # as simulate refuses it
        raise UsageError(f"--max-time must be a positive number of seconds, got {max_time:g}")
    if speed is None and interactive and not fast:
        speed = 1.0
    refuse_same_file([("--trace", trace_path)], [program, input_file])
    data = b""
    if input_text is not None:
        data = unescape(input_text)
    elif input_file is not None:
        data = read_input(input_file)
    image = load_program(program)
    m = Machine(image)
    out: BinaryIO = io.BytesIO() if as_json else sys.stdout.buffer
    screen = "ansi" if _is_tty(sys.stdout) and not as_json else "text"
    render = None if raw else _renderer(screen)
    m.attach(StdoutDebug(out, render))
    trace = m.attach(TraceRecorder(trace_path)) if trace_path else None
    m.feed_input(data)
    keyboard = interactive and input_text is None and input_file is None
    terminal = Terminal(out, render) if keyboard else None
    if terminal is None:
        m.close_input()
    else:
        terminal.start()
        say("stampgen: note: DEBUGIN from the keyboard; Ctrl-] or Ctrl-C stops")
    start = time.perf_counter()
    quit_key = False
    try:
        reason, quit_key = run_paced(m, max_time * 1e6, speed, terminal)
    except BaseException as exc:  # a VM error ends the trace too; Ctrl-C: FILE.partial
        if trace is not None:
            trace.close(finished=isinstance(exc, VMError))
        if not isinstance(exc, VMError):
            raise
        # the DEBUG output until then is out already; say where it stopped
        if render is None and exc.debug and exc.debug[-1] != 10 and _is_tty(sys.stdout):
            out.write(b"\n")  # the error line must not overwrite the last one
        raise VMError(stopped_message(exc)) from None
    finally:
        if terminal is not None:
            terminal.stop()
        if render is not None and not as_json:
            out.write(render(None))  # on a terminal: the prompt on a fresh line
        sys.stdout.buffer.flush()
    if trace is not None:
        trace.close(finished=True)
    wall = time.perf_counter() - start
    if quit_key:
        say(f"stampgen: note: stopped with Ctrl-] at {m.time_us / 1e6:.6f} s")
    elif reason is StopReason.TIME:
        say(f"stampgen: note: stopped at the virtual time limit ({max_time:g} s); "
            "the program had not ended (use --max-time to run longer)")
    elif reason is StopReason.INPUT:
        say(f"stampgen: note: the program waits for more DEBUGIN/SERIN input (or a SEROUT "
            f"flow-control go) at {m.time_us / 1e6:.6f} s (give input with --input or "
            "--input-file)")
    if stats or verbose():  # -v: the run's numbers, as --stats gives them
        print(json.dumps(run_stats(m, wall, reason)), file=sys.stderr)
    if as_json:
        assert isinstance(out, io.BytesIO)
        print(json.dumps(run_summary(program, m, wall, reason, out.getvalue(), raw)))
        sys.stdout.flush()
    if reason is StopReason.CRASH:  # "the program will most likely crash" (M22 p.461)
        raise StampgenError(f"the program wrote over its own code with WRITE and crashed at "
                            f"{m.time_us / 1e6:.6f} s: {m.crash_message}")


def run_summary(program: str, m: Machine, wall_s: float, reason: StopReason, debug: bytes,
                raw: bool) -> dict[str, object]:
    """`emulate --json`'s object: the program, why and when it stopped, and its DEBUG output.

    `debug` is the text a pipe shows (CR as a line end, other control codes dropped), or with
    --raw the exact bytes as Latin-1 characters; the rest is `--stats`'s (`run_stats`).
    """
    return {"program": program, **run_stats(m, wall_s, reason),
            "crash": m.crash_message if reason is StopReason.CRASH else None,
            "debug": debug.decode("latin-1" if raw else "utf-8"),
            "debug_bytes": len(m.debug_output)}


def reference_command(program: str, max_time: float, stats: bool, raw: bool) -> None:
    """`emulate --reference`: PROGRAM on stampgen.vm.reference, DEBUG to stdout as it comes."""
    from stampgen.vm.reference import Reference

    if not math.isfinite(max_time):
        raise UsageError(f"--max-time: give a finite number of seconds, not {max_time}")
    ref = Reference(load_program(program))
    out = sys.stdout.buffer
    render = None if raw else _renderer("ansi" if _is_tty(sys.stdout) else "text")
    limit_us = max_time * 1e6
    start = time.perf_counter()
    sent = 0
    running = True
    try:
        while running and ref.t < limit_us:
            running = ref.step()
            if len(ref.debug) > sent:
                data = bytes(ref.debug[sent:])
                sent = len(ref.debug)
                out.write(data if render is None else render(data))
    finally:
        if render is not None:
            out.write(render(None))
        out.flush()
    wall = time.perf_counter() - start
    if running:
        print(f"stampgen: note: stopped at the virtual time limit ({max_time:g} s); "
              "the program had not ended (use --max-time to run longer)", file=sys.stderr)
    if stats:
        print(json.dumps({"statements": ref.count, "virtual_s": ref.t / 1e6,
                          "wall_s": round(wall, 6), "reason": "end" if not running else "time",
                          "interpreter": "reference"}), file=sys.stderr)


def _renderer(mode: str) -> Callable[[bytes | None], bytes]:
    """The monitor's screen model as bytes in, UTF-8 out; None ends the session (fresh line)."""
    from stampgen.bridge.monitor import DebugRenderer

    screen = DebugRenderer(mode)

    def render(data: bytes | None) -> bytes:
        text = screen.close() if data is None else screen.feed(data)
        return text.encode("utf-8")

    return render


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
