"""Telemetry lines (templates/_navigate.bs2.j2's format) from DEBUG bytes to CSV rows."""

from __future__ import annotations

from stampgen.pbasic import tokenize
from stampgen.sim.telemetry import SerialLog, TelemetryParser, parse_telemetry, rows_to_csv
from stampgen.vm.machine import Machine

# x = 400 (0190), y = -200 (FF38), heading 64 brads = 90° (40), left 850 (352), right 650 (28A),
# IR 2 = only the left receiver sees something
LINE = b"T0190FF3840352" + b"28A2\r"


def test_one_line_decoded() -> None:
    (row,) = parse_telemetry(LINE, pos_per_cm=4)
    assert row == {
        "x": 400,
        "y": -200,
        "heading_brad": 64,
        "pulse_left": 850,
        "pulse_right": 650,
        "ir": 2,
        "x_cm": 100.0,
        "y_cm": -50.0,
        "heading_deg": 90.0,
        "ir_left": 1,
        "ir_right": 0,
    }


def test_other_output_is_skipped_and_counted() -> None:
    stream = b"stampgen ready\r" + LINE + b"T0190FF38\r" + b"T0190FF3840352ZZZ2\r\n" + LINE + b"\n"
    parser = TelemetryParser()
    rows = parser.feed(stream)
    assert len(rows) == 2
    assert parser.skipped == 3  # the banner, a short line, a line with non-hex digits
    assert "x_cm" not in rows[0]  # no position unit given: raw values only


def test_feeding_in_pieces_gives_the_same_rows() -> None:
    stream = (LINE * 3)[:-1]
    parser = TelemetryParser(pos_per_cm=4)
    rows = []
    for i in range(len(stream)):
        rows += parser.feed(stream[i : i + 1], t_s=i / 1000)
    rows += parser.feed(b"\r", t_s=1.0)
    assert [r["x_cm"] for r in rows] == [100.0] * 3
    assert rows[0]["t_s"] == (len(LINE) - 1) / 1000  # time of the line's CR
    assert parser.columns()[:2] == ["t_s", "x"]


def test_csv_text() -> None:
    parser = TelemetryParser(pos_per_cm=4)
    rows = parser.feed(LINE, t_s=0.5)
    text = rows_to_csv(parser.columns(), rows)
    header, line, end = text.split("\n")
    assert header == (
        "t_s,x,y,heading_brad,pulse_left,pulse_right,ir,x_cm,y_cm,heading_deg,ir_left,ir_right"
    )
    assert line == "0.5,400,-200,64,850,650,2,100.0,-50.0,90.0,1,0" and end == ""


def test_virtual_stamp_debug_bytes() -> None:
    """The real DEBUG formatters (HEX4 of a negative word, HEX3, HEX1) through the VM."""
    source = """' {$STAMP BS2}
' {$PBASIC 2.5}
x VAR Word
y VAR Word
x = 400
y = -200
DEBUG "T", HEX4 x, HEX4 y, HEX2 64, HEX3 850, HEX3 650, HEX1 2, CR
END
"""
    machine = Machine(tokenize(source).eeprom)
    log = machine.attach(SerialLog())
    machine.run(until_us=1e6)
    assert isinstance(log, SerialLog)
    assert bytes(log.bytes) == LINE
    parser, rows = log.telemetry(pos_per_cm=4)
    assert [(r["x_cm"], r["y_cm"], r["ir_left"]) for r in rows] == [(100.0, -50.0, 1)]
    # 18 bytes at 9600 baud: the CR goes out about 17 × 1.04 ms after the T
    assert rows[0]["t_s"] - log.times_us[0] / 1e6 > 0.017
