"""`stampgen tokenize`: files written, error format, several files, option checks."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main

HI = "' {$STAMP BS2}\nDEBUG \"HI\", CR\nSTOP\n"
# protocol.md §4.1 worked example: the one packet of this program
HI_PACKET = bytes.fromhex("FF 00 00 00 00 30 A0 C7 92 66 48 13 84 4C 35 07 C0 4B")
BAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\nx VAR Byte\nW0 = 1\nx = 5 +\n"


def _write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def test_image_and_packets(tmp_path: Path) -> None:
    src = _write(tmp_path, "hi.bs2", HI)
    image, tok = tmp_path / "hi.img", tmp_path / "hi.tok"
    args = ["tokenize", str(src), "-o", str(image), "--packets", str(tok)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    data = image.read_bytes()
    assert len(data) == 2048 and data[0x7F0:] == HI_PACKET[1:17]
    assert tok.read_bytes() == HI_PACKET


def test_default_output_beside_source_and_map(tmp_path: Path) -> None:
    src = _write(tmp_path, "hi.bs2", HI)
    result = CliRunner().invoke(main, ["tokenize", str(src), "--map"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "hi.bin").read_bytes()[0x7F0:] == HI_PACKET[1:17]
    assert "Program: 13 bytes" in result.output  # 13 program bytes in the worked example
    assert "RAM: 0 words, 0 bytes, 0 nibs, 0 bits" in result.output


def test_error_format_and_exit_code(tmp_path: Path) -> None:
    src = _write(tmp_path, "bad.bs2", BAD)
    result = CliRunner().invoke(main, ["tokenize", str(src)])
    assert result.exit_code == 1
    lines = result.output.splitlines()
    assert lines[0] == (f"{src}:5:8: error 141: "
                        "Expected a constant, variable, unary operator, or '('")
    assert lines[1] == "    x = 5 +"
    assert lines[2] == "           ^"  # under column 8
    assert not (tmp_path / "bad.bin").exists()  # nothing written for a failed program


def test_several_files_one_failing(tmp_path: Path) -> None:
    good = _write(tmp_path, "hi.bs2", HI)
    bad = _write(tmp_path, "bad.bs2", BAD)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["tokenize", str(bad), str(good), "--output-dir", str(out)])
    assert result.exit_code == 1
    assert (out / "hi.bin").stat().st_size == 2048
    assert (out / "hi.tok").read_bytes() == HI_PACKET
    assert not (out / "bad.bin").exists()


def test_option_errors(tmp_path: Path) -> None:
    a = _write(tmp_path, "a.bs2", HI)
    b = _write(tmp_path, "b.bs2", HI)
    result = CliRunner().invoke(main, ["tokenize", str(a), str(b), "-o", str(tmp_path / "x.bin")])
    assert result.exit_code == 2 and "--output-dir" in result.output
    result = CliRunner().invoke(main, ["tokenize", str(tmp_path / "missing.bs2")])
    assert result.exit_code == 2 and result.output.strip() == (
        f"stampgen: error: {tmp_path / 'missing.bs2'}: no such file")
    assert "Traceback" not in result.output


def test_family_target(tmp_path: Path) -> None:
    """A BS2sx program tokenizes (modules.md §4: END alone gives the BS2's image)."""
    src = _write(tmp_path, "sx.bs2", "' {$STAMP BS2SX}\nEND\n")
    bs2 = _write(tmp_path, "bs2.bs2", "' {$STAMP BS2}\nEND\n")
    for path in (src, bs2):
        result = CliRunner().invoke(main, ["tokenize", str(path)])
        assert result.exit_code == 0, result.output
    assert src.with_suffix(".bin").read_bytes() == bs2.with_suffix(".bin").read_bytes()


def test_map_shows_where_the_variables_live(tmp_path: Path) -> None:
    # tokens.md §6.4: 1 word, 3 bytes, 1 nib, 2 bits. The word is W0 (REG0); bytes start at
    # byte 2*(3+1) = 8, i.e. REG1 both halves and the low byte of REG2; nibs at 2*(8+3) = 22,
    # nib 2 of word 5 (REG2 bits 8-11); bits at 4*(22+1) = 92, word 5 bits 12-13.
    src = _write(tmp_path, "m.bs2", "' {$STAMP BS2}\n' {$PBASIC 2.5}\nw VAR Word\nb VAR Byte(3)\n"
                 "n VAR Nib\nt VAR Bit\nu VAR Bit\nw = 1\nTbl DATA 1, 2, (20)\n")
    result = CliRunner().invoke(main, ["tokenize", str(src), "--map"])
    assert result.exit_code == 0, result.output
    rows = {line.split()[0]: "".join(line.split()[1:]) for line in result.output.splitlines()
            if line.startswith("  REG") or line.startswith("  INS")}
    assert rows["REG0"] == "W" * 16
    assert rows["REG1"] == "B" * 16
    assert rows["REG2"] == ".." + "bb" + "NNNN" + "B" * 8
    assert rows["REG3"] == "." * 16 and rows["INS"] == "-" * 16
    assert "RAM: 1 word, 3 bytes, 1 nib, 2 bits = 46 bits" in result.output
    # EEPROM: 2 defined data bytes, 20 reserved ones (block $010 holds only reserved data, so
    # it is not downloaded: no '*'), 6 program bytes at the top
    assert "$000 *DD" + "d" * 14 + "  " + "d" * 6 + "." * 10 + " " in result.output
    totals = "Program: 6 bytes   Data: 2 bytes   Reserved data: 20 bytes   Free: 2020 bytes"
    assert totals in result.output


@pytest.mark.parametrize(("name", "pad"), [("BS2e", "64 bytes, 0-62 free, 63 = running slot"),
                                           ("BS2sx", "64 bytes, 0-62 free, 63 = running slot"),
                                           ("BS2p", "136 bytes, 0-126 free, 127 = running slot"),
                                           ("BS2pe", "136 bytes, 0-126 free, 127 = running slot")])
def test_map_shows_the_module_memory(tmp_path: Path, name: str, pad: str) -> None:
    """modules.md §1 (MAN22 Table 4.4): the scratchpad RAM and slots that the BS2 lacks."""
    src = _write(tmp_path, "m.bs2", f"' {{$STAMP {name}}}\nGET 0, B0\nEND\n")
    result = CliRunner().invoke(main, ["tokenize", str(src), "--map"])
    assert result.exit_code == 0, result.output
    assert f"EEPROM map ({name}, PBASIC 2.0)" in result.output
    assert f"Scratchpad RAM (GET/PUT): {pad}" in result.output
    assert "8 program slots of 2048 bytes" in result.output
    bs2 = _write(tmp_path, "b.bs2", "' {$STAMP BS2}\nEND\n")
    assert "Scratchpad" not in CliRunner().invoke(main, ["tokenize", str(bs2), "--map"]).output


def test_unreadable_source_does_not_stop_the_others(tmp_path: Path) -> None:
    good = _write(tmp_path, "hi.bs2", HI)
    result = CliRunner().invoke(main, ["tokenize", str(tmp_path / "gone.bs2"), str(good)])
    assert result.exit_code == 2  # a missing file is a bad argument; the others are still built
    assert "gone.bs2: no such file" in result.output
    assert (tmp_path / "hi.bin").read_bytes()[0x7F0:] == HI_PACKET[1:17]


def test_whole_program_errors_have_no_caret(tmp_path: Path) -> None:
    # 156 and 157 carry offset 0 and length 0 (tokens.md §7.1): no source line to point at
    src = _write(tmp_path, "n.bs2", "' {$STAMP BS2}\n' {$PBASIC 2.5}\nx VAR Byte\n")
    result = CliRunner().invoke(main, ["tokenize", str(src)])
    assert result.exit_code == 1
    assert result.output.splitlines() == [f"{src}:1:1: error 157: Nothing to tokenize"]
