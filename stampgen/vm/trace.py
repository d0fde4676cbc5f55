"""`emulate --trace`: every pin event streamed to a CSV file, with bounded memory.

A TOGGLE loop makes hundreds of thousands of events per wall second; they go to a temporary
file beside FILE in chunks and FILE appears only when the run ends (an END, the time limit, a
VM error: the events up to it). After Ctrl-C or a failed write the rows so far are kept as
FILE.partial, FILE is left as it was, and one note on stderr says so.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from stampgen.errors import StampgenError
from stampgen.files import AtomicStream, write_error
from stampgen.vm.devices import Device

HEADER = ("t_us", "pin", "event", "value", "detail")


class TraceRecorder(Device):
    """Streams every pin event as CSV rows (t_us, pin, event, value, detail) to `path`.

    Rows are written in chunks of `chunk`; a failed write is a StampgenError naming the file.
    """

    def __init__(self, path: str | Path, chunk: int = 4096) -> None:
        self._sink = AtomicStream(path)
        self.path = self._sink.path
        self._writer = csv.writer(self._sink.file, lineterminator="\n")
        self._chunk = chunk
        self.rows: list[tuple] = [HEADER]

    def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
        self.rows.append((t_us, pin, "level", value, "output" if output else "input"))
        if len(self.rows) >= self._chunk:
            self.flush()

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.rows.append((t_us, pin, "pulse", width_us, "width_us"))
        if len(self.rows) >= self._chunk:
            self.flush()

    def tone(self, t_us: float, pin: int, duration_us: float, freq1: int, freq2: int) -> None:
        self.rows.append((t_us, pin, "tone", duration_us, f"{freq1} {freq2}"))
        if len(self.rows) >= self._chunk:
            self.flush()

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        self.rows.append((t_us, pin, "serial", byte, str(baud)))
        if len(self.rows) >= self._chunk:
            self.flush()

    def pwm(self, t_us: float, pin: int, duration_us: float, duty: int) -> None:
        self.rows.append((t_us, pin, "pwm", duration_us, f"duty {duty}"))
        if len(self.rows) >= self._chunk:
            self.flush()

    def flush(self) -> None:
        """Write the pending rows out."""
        rows, self.rows = self.rows, []
        try:
            self._writer.writerows(rows)
        except OSError as exc:
            raise write_error(self.path, exc) from None

    def close(self, finished: bool) -> None:
        """Publish the trace of a run that ended; else keep it as FILE.partial and say so."""
        if finished:
            self.flush()
            self._sink.commit()
            return
        try:
            self.flush()
        except StampgenError:
            pass
        kept = self._sink.keep_partial()
        if kept is not None:
            print(f"stampgen: note: the run did not end: the trace so far is in {kept} "
                  f"({self.path} is as it was)", file=sys.stderr)
