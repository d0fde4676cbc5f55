"""`stampgen emulate` and `stampgen disasm` from the command line (click's CliRunner)."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from stampgen.cli import main

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"


def invoke(*args: str) -> tuple[int, bytes, str]:
    # click < 8.2 mixes stderr into stdout unless told not to; 8.2+ always keeps them apart
    separate = "mix_stderr" in CliRunner.__init__.__code__.co_varnames
    runner = CliRunner(mix_stderr=False) if separate else CliRunner()
    res = runner.invoke(main, list(args), catch_exceptions=False)
    return res.exit_code, res.stdout_bytes, res.stderr


def test_emulate_source_prints_debug_and_stats(tmp_path: Path) -> None:
    src = tmp_path / "p.bs2"
    src.write_text(HEAD + 'x VAR Word\nDEBUGIN DEC x\nDEBUG "x*2=", DEC x * 2, CR\nEND\n')
    code, out, err = invoke("emulate", str(src), "--input", r"21\r", "--stats")
    assert code == 0
    assert out == b"x*2=42\n"  # piped: DEBUG's CR ends a line
    code, raw, _ = invoke("emulate", str(src), "--input", r"21\r", "--raw")
    assert code == 0 and raw == b"x*2=42\r"  # --raw: the bytes the Stamp sends
    stats = json.loads(err.strip().splitlines()[-1])
    assert stats["statements"] == 3 and stats["reason"] == "end"
    assert stats["virtual_s"] > 0 and stats["wall_s"] > 0


def test_emulate_image_with_trace_and_time_limit(tmp_path: Path) -> None:
    image = tmp_path / "servo.bin"
    doc = json.loads((CORPUS / "boebot_forward.json").read_text())
    image.write_bytes(bytes.fromhex(doc["eeprom"]))
    trace = tmp_path / "pins.csv"
    code, out, err = invoke("emulate", str(image), "--max-time", "2.5", "--trace", str(trace))
    assert code == 0 and out == b""
    assert "time limit" in err  # the runaway-style note
    rows = trace.read_text().splitlines()
    assert rows[0] == "t_us,pin,event,value,detail"
    assert "380,4,tone,2000000,3000 0" in rows  # FREQOUT 4, 2000, 3000 after its fetch
    assert any(",13,pulse,1700," in r for r in rows) and any(",12,pulse,1300," in r for r in rows)


def test_emulate_input_file_and_exclusive_options(tmp_path: Path) -> None:
    src = tmp_path / "echo.bs2"
    src.write_text(HEAD + "c VAR Byte\nDO\n DEBUGIN c\n DEBUG c\nLOOP\n")
    data = tmp_path / "in.txt"
    data.write_bytes(b"abc")
    code, out, err = invoke("emulate", str(src), "--input-file", str(data))
    assert code == 0 and out == b"abc"
    assert "waits for more DEBUGIN" in err
    code, _, err = invoke("emulate", str(src), "--input", "x", "--input-file", str(data))
    assert code == 2 and "not both" in err
    for value in ("nan", "inf"):  # a runaway program would never stop
        code, out, err = invoke("emulate", str(src), "--max-time", value)
        assert code == 2 and out == b""
        assert f"--max-time must be a positive number of seconds, got {value}" in err


def test_emulate_bad_inputs_give_one_line_errors(tmp_path: Path) -> None:
    short = tmp_path / "short.bin"
    short.write_bytes(bytes(100))
    code, out, err = invoke("emulate", str(short))
    assert code == 1 and out == b""
    assert err.strip() == (
        f"stampgen: error: {short}: a BS2 EEPROM image is 2048 bytes, this file has 100"
    )
    bad = tmp_path / "bad.bs2"
    bad.write_text(HEAD + "x = 5 +\n")
    code, _, err = invoke("emulate", str(bad))
    assert code == 1 and err.startswith(f"stampgen: error: {bad}:3:")
    assert "Traceback" not in err
    crash = tmp_path / "crash.bs2"  # overwrites its first instruction, then loops back to it
    crash.write_text(HEAD + "DO\n WRITE 2046, 255\n WRITE 2045, 255\nLOOP\n")
    code, _, err = invoke("emulate", str(crash), "--stats")
    assert code == 1 and json.loads(err.splitlines()[0])["reason"] == "crash"
    assert err.splitlines()[1].startswith("stampgen: error: the program wrote over its own code")
    assert "bit address 14" in err
    corrupt = tmp_path / "corrupt.bin"
    corrupt.write_bytes(b"\xff" * 2048)
    code, _, err = invoke("emulate", str(corrupt))
    assert code == 1 and "bit address" in err


def test_disasm_lists_instructions_with_bit_addresses() -> None:
    code, out, _ = invoke("disasm", str(CORPUS / "boebot_forward.json"))
    assert code == 0
    lines = out.decode().splitlines()
    # source: FREQOUT 4, 2000, 3000 / FOR counter = 1 TO 122 / PULSOUT 13, 850 /
    # PULSOUT 12, 650 / PAUSE 20 / NEXT / END; counter is W0 (the only word variable)
    assert lines[0] == "start 14; GOSUB return slots: none"
    assert lines[1] == "00014  FREQOUT1 4, 2000, 3000"
    assert lines[2] == "00066  LET      W0 = 1"
    assert lines[3] == "00092  PULSOUT  13, 850"
    assert lines[6].startswith("00181  NEXT     W0 = W0 +/- 1 in [1..122] -> 92")
    assert lines[-1] == "00254  END"


def test_disasm_items_shows_the_raw_postfix() -> None:
    code, out, _ = invoke("disasm", str(CORPUS / "boebot_forward.json"), "--items")
    lines = out.decode().splitlines()
    # PULSOUT 13, 850 is P(850) P(13) OP(Pulsout) (tokens.md §4.1): (1+6+10) + (1+6+4) + (1+6) bits
    i = lines.index("00092  PULSOUT  13, 850")
    assert lines[i + 1] == "       ; #850 #13 | PULSOUT |  (35 bits)"


def test_help_texts_have_examples() -> None:
    for cmd in ("emulate", "disasm"):
        code, out, _ = invoke(cmd, "--help")
        assert code == 0 and b"Examples:" in out


def test_disasm_shows_serial_and_shift_arguments_in_source_order(tmp_path: Path) -> None:
    # the stack holds `{labels, timeout} baud pin {fpin}` (tokens.md §4.1); the listing puts
    # them back as they are written, labels as jump targets, modes by name
    src = tmp_path / "io.bs2"
    src.write_text(HEAD + "b VAR Byte\n"
                   "SEROUT 1\\0, 16468, 50, Done, [\"A\"]\n"
                   "SEROUT 3, 84, 10, [\"x\"]\n"
                   "SERIN 1, 24660, Done, 100, Done, [DEC b]\n"
                   "SHIFTOUT 1, 2, MSBFIRST, [b\\4]\n"
                   "XOUT 1, 0, [2\\UNITON\\3]\n"
                   "Done: END\n")
    code, out, _ = invoke("disasm", str(src))
    assert code == 0
    body = [line[7:] for line in out.decode().splitlines()[1:]]
    done = out.decode().splitlines()[-1][:5].lstrip("0")
    assert body[:-1] == [
        f'SEROUT   1\\0, 16468, ["A"] timeout 50 -> {done}',
        'SEROUT   3, 84, pace 10, ["x"]',
        f"SERIN    1, 24660, [DEC B0] timeout 100 -> {done} parity -> {done}",
        "SHIFTOUT 1, 2, MSBFIRST, [B0\\4]",
        "XOUT     1, 0, [2\\18\\3]",  # UNITON = %10010
    ]


def test_trace_is_written_up_to_a_vm_error(tmp_path: Path) -> None:
    from stampgen.pbasic import tokenize
    from stampgen.vm.decode import reachable

    image = bytearray(tokenize(HEAD + "HIGH 1\nLOW 2\nEND\n").eeprom)
    end = max(reachable(bytes(image)))  # the END's bit address: '0' + opcode 000000
    for k in range(1, 7):  # turn its opcode into the reserved $3F
        bit = end + k
        image[2047 - bit // 8] |= 0x80 >> (bit % 8)
    path = tmp_path / "bad_end.bin"
    path.write_bytes(bytes(image))
    trace = tmp_path / "t.csv"
    code, _, err = invoke("emulate", str(path), "--trace", str(trace))
    assert code == 1 and f"bit address {end}: opcode 0x3f" in err
    rows = trace.read_text().splitlines()
    assert [r.split(",")[1:4] for r in rows[1:]] == [["1", "level", "1"], ["2", "level", "0"]]


# ---- issue 12 section 4: emulate for a person at a terminal, and for pipes ---------------------

SCREEN_SRC = HEAD + (
    'DEBUG CLS, "a", CR, "b", CR, LF\n'  # CR ends each line; CLS and the LF dropped when piped
    'DEBUG HOME, "c", CRSRXY, 3, 4, TAB, BKSP, "d", CR\n'  # cursor codes and their args dropped
    'DEBUG 27, "[31m", 233, 128, 127, CR\n'  # ESC and DEL as placeholders, cp1252 for 233, 128
    "END\n"
)


def test_emulate_piped_renders_lines_like_monitor(tmp_path: Path) -> None:
    """Piped, DEBUG goes through monitor's screen model (text mode); --raw keeps the bytes."""
    src = tmp_path / "screen.bs2"
    src.write_text(SCREEN_SRC)
    code, out, _ = invoke("emulate", str(src))
    assert code == 0
    assert out.decode("utf-8") == "a\nb\nc\td\n\u241b[31m\u00e9\u20ac\u2421\n"
    code, raw, _ = invoke("emulate", str(src), "--raw")
    assert code == 0
    assert raw == (b"\x00a\rb\r\n" b"\x01c\x02\x03\x04\x09\x08d\r" b"\x1b[31m\xe9\x80\x7f\r")


def test_emulate_pace_options(tmp_path: Path) -> None:
    src = tmp_path / "tick.bs2"
    src.write_text(HEAD + 'PAUSE 600\nDEBUG "tick", CR\nEND\n')
    code, _, err = invoke("emulate", str(src), "--fast", "--speed", "2")
    assert code == 2 and "--fast or --speed X, not both" in err
    for bad in ("0", "-1", "inf", "nan"):
        code, _, err = invoke("emulate", str(src), "--speed", bad)
        assert code == 2 and "--speed: give a finite number" in err, err
    import time

    start = time.monotonic()
    code, out, _ = invoke("emulate", str(src), "--speed", "2")  # 0.6 virtual s at 2x
    assert code == 0 and out == b"tick\n"
    assert time.monotonic() - start >= 0.3  # paced: never earlier than the wall clock allows
