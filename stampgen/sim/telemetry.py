"""Telemetry: the firmware's DEBUG telemetry lines turned into CSV rows.

Firmware built with `stampgen build --telemetry N` sends one line over DEBUG every N loops (the
format is documented in the templates; `DEFAULT_FORMAT` below is that format). The same bytes
come from a real Stamp through `stampgen monitor --csv` and from the virtual one through
`stampgen simulate --trace`, so both use `TelemetryParser`:

    parser = TelemetryParser()
    for chunk in chunks_of_debug_bytes:
        for row in parser.feed(chunk, t_s=host_or_virtual_time):
            ...                     # row: dict field -> int, plus "t_s" when a time was given
    text = rows_to_csv(parser.fields_with_time(), rows)

A line is `TAG` followed by signed decimal integers separated by `SEP`, ended by CR (DEBUG's CR,
13) or LF. Anything else on the DEBUG stream (a banner, user output, a line garbled by a
reset) is not telemetry: it is skipped and counted in `parser.skipped`, never guessed at.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from stampgen.vm.devices import Device

DEBUG_PIN = 16
_MAX_LINE = 200  # longer "lines" are noise (a real telemetry line is ~40 bytes)


@dataclass(frozen=True)
class TelemetryFormat:
    """What a telemetry line looks like: a tag, then one integer per field."""

    tag: str = "T"
    fields: tuple[str, ...] = (
        "loop",
        "x_mm",
        "y_mm",
        "theta_brad",
        "pulse_left",
        "pulse_right",
        "ir",
    )
    separator: str = ","


DEFAULT_FORMAT = TelemetryFormat()


class TelemetryParser:
    """Incremental: feed DEBUG bytes as they arrive, get complete rows back."""

    def __init__(self, fmt: TelemetryFormat = DEFAULT_FORMAT) -> None:
        self.format = fmt
        self._buf = bytearray()
        self._tag = fmt.tag.encode("ascii")
        self._sep = fmt.separator.encode("ascii")
        self.skipped = 0
        self.timed = False

    def fields_with_time(self) -> list[str]:
        """CSV columns: the time column (when times were given) then the format's fields."""
        return (["t_s"] if self.timed else []) + list(self.format.fields)

    def feed(self, data: bytes, t_s: float | None = None) -> list[dict[str, float]]:
        """Add bytes; return the rows of every line they complete (stamped with `t_s` if given)."""
        rows: list[dict[str, float]] = []
        for b in data:
            if b in (13, 10):
                row = self._line(bytes(self._buf))
                self._buf.clear()
                if row is not None:
                    if t_s is not None:
                        self.timed = True
                        row = {"t_s": round(t_s, 6), **row}
                    rows.append(row)
            elif len(self._buf) < _MAX_LINE:
                self._buf.append(b)
            else:
                self._buf.clear()
                self.skipped += 1
        return rows

    def _line(self, line: bytes) -> dict[str, float] | None:
        line = line.strip()
        if not line:
            return None
        if not line.startswith(self._tag):
            self.skipped += 1
            return None
        parts = line[len(self._tag) :].strip().split(self._sep)
        if len(parts) != len(self.format.fields):
            self.skipped += 1
            return None
        try:
            values = [int(p.strip()) for p in parts]
        except ValueError:
            self.skipped += 1
            return None
        return dict(zip(self.format.fields, values, strict=True))


def parse_telemetry(data: bytes, fmt: TelemetryFormat = DEFAULT_FORMAT) -> list[dict[str, float]]:
    """All telemetry rows in a complete DEBUG byte stream (a final line without CR counts too)."""
    parser = TelemetryParser(fmt)
    return parser.feed(data + b"\r")


def rows_to_csv(fields: Sequence[str], rows: Iterable[dict[str, float]]) -> str:
    """CSV text with a header line; missing values are left empty."""
    out = io.StringIO()
    writer = csv.DictWriter(
        out, fieldnames=list(fields), lineterminator="\n", extrasaction="ignore"
    )
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    return out.getvalue()


class SerialLog(Device):
    """Records every byte the virtual Stamp sends on the DEBUG port, with its virtual time."""

    def __init__(self) -> None:
        self.bytes = bytearray()
        self.times_us: list[float] = []

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        if pin == DEBUG_PIN:
            self.bytes.append(byte)
            self.times_us.append(t_us)

    def telemetry(
        self, fmt: TelemetryFormat = DEFAULT_FORMAT
    ) -> tuple[TelemetryParser, list[dict[str, float]]]:
        """Parse the recorded bytes, stamping each row with the virtual time of its last byte."""
        parser = TelemetryParser(fmt)
        rows: list[dict[str, float]] = []
        for b, t in zip(self.bytes, self.times_us, strict=True):
            rows.extend(parser.feed(bytes((b,)), t_s=t / 1e6))
        return parser, rows
