"""Links for testing the protocol without a port: scripted bytes, and a virtual Stamp in memory.

A documented testing API (docs/api.md, "Testing API"): shipped with the package so that code
built on stampgen can test its Stamp sessions without hardware or wall-clock waits.

`MemLink` runs on *virtual* time: a read that would wait jumps the clock to the moment the
Stamp's byte is due (or to the deadline), so paced sessions are exact and take no wall time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from stampgen.bridge.transport import ResetTiming
from stampgen.bridge.virtual import VirtualStamp


@dataclass
class ScriptedLink:
    """Replays (expected write, reply) steps; any write off the script fails the test.

    After each write the reply bytes become readable; `resets` counts reset() calls.
    """

    script: Sequence[tuple[bytes, bytes]]
    resets: int = 0
    written: bytearray = field(default_factory=bytearray)
    after_reset: bytes = b""
    _step: int = 0
    _rx: bytearray = field(default_factory=bytearray)

    def reset(self) -> None:
        self.resets += 1
        self._rx = bytearray(self.after_reset)

    def set_baud(self, baud: int) -> None:
        self.baud = baud

    def write(self, data: bytes) -> None:
        self.written += data
        if self._step >= len(self.script):
            raise AssertionError(f"unexpected write {data.hex()} after the end of the script")
        expected, reply = self.script[self._step]
        if data != expected:
            raise AssertionError(
                f"step {self._step}: wrote {data.hex()}, expected {expected.hex()}"
            )
        self._step += 1
        self._rx += reply

    def read(self, n: int, timeout: float) -> bytes:
        out = bytes(self._rx[:n])
        del self._rx[:n]
        return out

    @property
    def finished(self) -> bool:
        return self._step == len(self.script)


class MemLink:
    """protocol.Link wired straight to a VirtualStamp, on a virtual clock (see module doc)."""

    def __init__(
        self,
        stamp: VirtualStamp,
        timing: ResetTiming | None = None,
        modem_lines: bool = True,
        start: float = 0.0,
    ) -> None:
        self.stamp = stamp
        self.timing = timing or ResetTiming()
        self.modem_lines = modem_lines
        self.now = start
        self.written = bytearray()
        self._rx = bytearray()

    def _sleep(self, seconds: float) -> None:
        self.now += seconds

    def reset(self) -> None:
        """SerialLink's steps on the virtual clock; without modem lines (a pty) only the flush
        reaches the Stamp, and it is the reset (protocol.md 8)."""
        for step, value in self.timing.steps():
            if step == "sleep":
                self._sleep(float(value))
            elif step == "flush":
                if self.modem_lines:
                    self.stamp.discard_output(self.now)
                else:
                    self.stamp.reset(self.now)
            elif self.modem_lines and step == "dtr":
                self.stamp.set_dtr(bool(value), self.now)
            elif self.modem_lines:
                self.stamp.set_break(bool(value), self.now)
        self._rx.clear()

    def set_baud(self, baud: int) -> None:
        self.baud = baud

    def write(self, data: bytes) -> None:
        self.written += data
        self.stamp.receive(bytes(data), self.now)

    def read(self, n: int, timeout: float) -> bytes:
        deadline = self.now + timeout
        while True:
            self._rx += self.stamp.poll(self.now)
            if len(self._rx) >= n or self.now >= deadline or self.stamp.closed:
                break
            due = self.stamp.due_time(n - len(self._rx))
            if due is None:
                due = self.stamp.next_wakeup(self.now)
            self.now = deadline if due is None else min(max(due, self.now + 1e-9), deadline)
        out = bytes(self._rx[:n])
        del self._rx[:n]
        return out

    def run_for(self, seconds: float) -> bytes:
        """Let time pass (the program runs) and return what the Stamp sent meanwhile."""
        end = self.now + seconds
        out = bytearray()
        while self.now < end:
            wake = self.stamp.next_wakeup(self.now)
            self.now = end if wake is None else min(max(wake, self.now + 1e-4), end)
            out += self.stamp.poll(self.now)
        return bytes(out)
