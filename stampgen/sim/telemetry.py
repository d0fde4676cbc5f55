"""Telemetry: the firmware's DEBUG telemetry lines turned into CSV rows.

Firmware built with `stampgen build --telemetry N` sends one line over DEBUG every N loops and
one when it arrives. The format is documented in templates/_navigate.bs2.j2:

    T xxxx yyyy hh lll rrr s CR      (no spaces: "T" then 17 upper-case hex digits, then CR)

xxxx, yyyy = position estimate, signed 16-bit, in 1/pos_per_cm cm; hh = heading in brads;
lll, rrr = left and right PULSOUT widths (2 µs units); s = IR bits, 2 = left sees, 1 = right.

The same bytes come from a real Stamp through `stampgen monitor --csv` and from the virtual one
through `stampgen simulate --trace`, so both use `TelemetryParser`:

    parser = TelemetryParser(pos_per_cm=record["..."])      # pos_per_cm optional
    for chunk in chunks_of_debug_bytes:
        for row in parser.feed(chunk, t_s=host_or_virtual_time):
            ...                     # row: dict column -> number
    text = rows_to_csv(parser.columns(), rows)

Anything else on the DEBUG stream (a banner, user output, a line garbled by a reset or a noisy
cable) is not telemetry: it is skipped and counted in `parser.skipped`, never guessed at.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TextIO

from stampgen.vm.devices import Device

DEBUG_PIN = 16
_MAX_LINE = 200  # longer "lines" are noise (a telemetry line is 18 bytes)
_HEX = frozenset(b"0123456789ABCDEFabcdef")


@dataclass(frozen=True)
class Field:
    """One fixed-width hexadecimal field of a telemetry line."""

    name: str
    digits: int
    signed: bool = False


@dataclass(frozen=True)
class TelemetryFormat:
    """What a telemetry line looks like: a tag, then fixed-width hex fields, no separators."""

    tag: str
    fields: tuple[Field, ...]

    @property
    def length(self) -> int:
        return len(self.tag) + sum(f.digits for f in self.fields)


#: the format of templates/_navigate.bs2.j2 (its Telemetry subroutine)
DEFAULT_FORMAT = TelemetryFormat(
    tag="T",
    fields=(
        Field("x", 4, signed=True),
        Field("y", 4, signed=True),
        Field("heading_brad", 2),
        Field("pulse_left", 3),
        Field("pulse_right", 3),
        Field("ir", 1),
    ),
)

Row = dict[str, float]


class TelemetryParser:
    """Incremental: feed DEBUG bytes as they arrive, get the rows of completed lines back.

    With `pos_per_cm` (the firmware's position unit, in its build record) each row also gets
    x_cm, y_cm; heading_deg and the two IR bits are always decoded.
    """

    def __init__(
        self, fmt: TelemetryFormat = DEFAULT_FORMAT, pos_per_cm: float | None = None
    ) -> None:
        self.format = fmt
        self.pos_per_cm = pos_per_cm
        self._buf = bytearray()
        self._tag = fmt.tag.encode("ascii")
        self.skipped = 0
        self.timed = False
        # heading (brads) and the IR bits are decoded when the format carries them
        self._decodes = {"heading_brad", "ir"} <= {f.name for f in fmt.fields}

    def columns(self) -> list[str]:
        """CSV columns, in order: time (when times were given), raw fields, decoded values."""
        cols = ["t_s"] if self.timed else []
        cols += [f.name for f in self.format.fields]
        if self.pos_per_cm:
            cols += ["x_cm", "y_cm"]
        if self._decodes:
            cols += ["heading_deg", "ir_left", "ir_right"]
        return cols

    def feed(self, data: bytes, t_s: float | None = None) -> list[Row]:
        """Add bytes; return the rows of every line they complete (stamped with `t_s` if given)."""
        rows: list[Row] = []
        for b in data:
            if b == 13 or b == 10:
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

    def _line(self, line: bytes) -> Row | None:
        if not line:
            return None  # the LF of a CR LF pair, or an empty DEBUG CR
        fmt = self.format
        body = line[len(self._tag) :]
        if (
            not line.startswith(self._tag)
            or len(line) != fmt.length
            or not all(c in _HEX for c in body)
        ):
            self.skipped += 1
            return None
        row: Row = {}
        pos = 0
        for f in fmt.fields:
            value = int(body[pos : pos + f.digits], 16)
            pos += f.digits
            if f.signed and value >= 1 << (4 * f.digits - 1):
                value -= 1 << (4 * f.digits)
            row[f.name] = value
        if self.pos_per_cm:
            row["x_cm"] = round(row["x"] / self.pos_per_cm, 3)
            row["y_cm"] = round(row["y"] / self.pos_per_cm, 3)
        if self._decodes:
            row["heading_deg"] = round(row["heading_brad"] * 360.0 / 256.0, 3)
            ir = int(row["ir"])
            row["ir_left"], row["ir_right"] = ir >> 1 & 1, ir & 1
        return row


def parse_telemetry(data: bytes, pos_per_cm: float | None = None) -> list[Row]:
    """All telemetry rows in a complete DEBUG byte stream (a last line without CR counts too)."""
    return TelemetryParser(pos_per_cm=pos_per_cm).feed(data + b"\r")


def rows_to_csv(fields: Sequence[str], rows: Iterable[Row]) -> str:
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

    def telemetry(self, pos_per_cm: float | None = None) -> tuple[TelemetryParser, list[Row]]:
        """Parse the recorded bytes, stamping each row with the virtual time of its last byte."""
        parser = TelemetryParser(pos_per_cm=pos_per_cm)
        rows: list[Row] = []
        for b, t in zip(self.bytes, self.times_us, strict=True):
            rows.extend(parser.feed(bytes((b,)), t_s=t / 1e6))
        return parser, rows


class CsvRecorder:
    """Writes telemetry rows to an open text file as their lines complete (`monitor --csv`).

    A live log is appended to and flushed row by row rather than written atomically at the
    end: when the cable is pulled or the terminal closed, every complete line is already on disk.
    """

    def __init__(self, out: TextIO, pos_per_cm: float | None = None) -> None:
        self.parser = TelemetryParser(pos_per_cm=pos_per_cm)
        self._out = out
        self._writer: csv.DictWriter[str] | None = None
        self.rows = 0

    def feed(self, data: bytes, t_s: float) -> None:
        for row in self.parser.feed(data, t_s=t_s):
            if self._writer is None:
                self._writer = csv.DictWriter(
                    self._out, fieldnames=self.parser.columns(), lineterminator="\n",
                    extrasaction="ignore",
                )
                self._writer.writeheader()
            self._writer.writerow(row)
            self.rows += 1
        if data:
            self._out.flush()


def position_unit(record: dict[str, object]) -> float | None:
    """The firmware's position unit (per cm) from its build record, if it has one."""
    units = record.get("units")
    value = units.get("position_per_cm") if isinstance(units, dict) else None
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
        return float(value)
    return None
