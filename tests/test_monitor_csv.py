"""`stampgen monitor --csv`: the firmware's telemetry lines recorded live as CSV rows."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import wall

import stampgen
from stampgen.cli import main
from stampgen.sim.telemetry import CsvRecorder, position_unit


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), prog_name="stampgen")
    return result.exit_code, result.stdout, result.stderr


def test_recorder_writes_rows_as_lines_complete() -> None:
    out = io.StringIO()
    rec = CsvRecorder(out, pos_per_cm=32.0)
    # "T" + x=0x0040 (64 = 2 cm at 32/cm) + y=0xFFE0 (-32 = -1 cm) + heading 0x40 (64 brads = 90°)
    #     + left 0x352 (850) + right 0x28A (650) + IR 2 (left sees)
    rec.feed(b"banner\rT0040FFE0403522", t_s=0.5)
    assert rec.rows == 0 and out.getvalue() == ""  # the banner is skipped, the line not done yet
    rec.feed(b"8A2\r", t_s=0.75)
    rows = list(csv.DictReader(io.StringIO(out.getvalue())))
    assert rows == [{
        "t_s": "0.75", "x": "64", "y": "-32", "heading_brad": "64", "pulse_left": "850",
        "pulse_right": "650", "ir": "2", "x_cm": "2.0", "y_cm": "-1.0", "heading_deg": "90.0",
        "ir_left": "1", "ir_right": "0",
    }]


def test_position_unit_from_a_build_record() -> None:
    assert position_unit({"units": {"position_per_cm": 32}}) == 32.0
    assert position_unit({"units": {}}) is None and position_unit({}) is None


def test_monitor_records_telemetry_from_a_flashed_virtual_stamp(tmp_path: Path) -> None:
    pytest.importorskip("stampgen.vm.machine")
    code, _, err = run("build", "--k1", "1", "--k2", "10", "--telemetry", "2", "-o", str(tmp_path),
                       "--name", "tlm")
    assert code == 0, err
    code, _, err = run("flash", str(tmp_path / "tlm.bs2"), "--port", "bs2sim://tlm-csv?instant",
                       "--no-progress")
    assert code == 0, err
    log = tmp_path / "run.csv"
    record = tmp_path / "tlm.json"
    # The firmware beeps for 2 s at start, then sends a line every two control periods (~92 ms).
    # The virtual BS2 on virtual time says what its third line is: monitoring stops on it
    # (--until) rather than after a guessed window.
    lines = stampgen.emulate((tmp_path / "tlm.bs2").read_text(), max_time=5).debug.split(b"\r")
    assert len(lines) > 3 and all(line.startswith(b"T") for line in lines[:3])
    third = lines[2].decode() + "\r"
    code, out, err = run("monitor", "--port", "bs2sim://tlm-csv?instant", "--reset",
                         "--until", third, "--duration", f"{wall(60):g}",
                         "--csv", str(log), "--record", str(record))
    assert code == 0, err
    rows = list(csv.DictReader(log.open()))
    assert len(rows) >= 3, (out, err)
    x0 = int(lines[0][1:5], 16)  # HEX4 x of the emulator's first line, a signed word
    assert int(rows[0]["x"]) == (x0 ^ 0x8000) - 0x8000
    assert f"{len(rows)} telemetry rows written" in err
    per_cm = json.loads(record.read_text())["units"]["position_per_cm"]
    times = [float(r["t_s"]) for r in rows]
    assert times == sorted(times) and times[0] > 1.5  # after the start-up beep
    for r in rows:
        assert abs(float(r["x_cm"]) - int(r["x"]) / per_cm) < 1e-3
        assert 650 <= int(r["pulse_left"]) <= 850 and 650 <= int(r["pulse_right"]) <= 850
    # driving towards (100, 50) cm: the dead-reckoned x grows
    assert int(rows[-1]["x"]) > int(rows[0]["x"]) > 0


def test_monitor_csv_bad_record_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    code, _, err = run("monitor", "--port", "bs2sim://?instant", "--duration", "0.1",
                       "--csv", str(tmp_path / "o.csv"), "--record", str(bad))
    assert code == 1 and err.count("\n") == 1 and "bad.json: not a build record" in err
    assert not (tmp_path / "o.csv").exists()
