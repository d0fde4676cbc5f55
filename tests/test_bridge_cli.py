"""`stampgen flash/identify/monitor` in process, against `bs2sim://` virtual Stamps."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import serial
from click.testing import CliRunner
from conftest import wall

from stampgen.bridge.image import make_packet, split_packets
from stampgen.bridge.urlhandler import protocol_bs2sim
from stampgen.cli import main

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
# Successful sessions keep the default timeouts and retries (robust on a loaded machine); only
# the faults whose outcome *is* a timeout get short ones, via fault_options().
FAST = ["--no-progress"]
# Monitoring stops on the last text expected (--until), never after a guessed window; the
# --duration beside it is only the point where a test gives up (exit 50).
LIMIT = ["--duration", f"{wall(30):g}"]
DEBUG_20_END = "bA = 0\r"  # the last line debug_20.bs2 prints


def fault_options(fault: str) -> list[str]:
    if fault in ("noecho", "noreply"):
        return ["--retries", "1", "--id-timeout", "0.05"]
    if fault.startswith("noack"):
        return ["--packet-timeout", "0.5"]
    return []


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def golden_packets(name: str) -> list[bytes]:
    doc = json.loads((CORPUS / f"{name}.json").read_text())
    return split_packets(bytes.fromhex(doc["packet_bytes"]))


@pytest.mark.parametrize("name", ["boebot_maneuvers", "debug_20", "decl_data_at", "rand_1042"])
def test_flash_source_sends_the_golden_packets(name: str) -> None:
    """Acceptance: what the Stamp receives is byte-identical to the corpus packet_bytes."""
    url = f"bs2sim://golden-{name}?instant"
    code, _, err = run("flash", str(CORPUS / f"{name}.bs2"), "--port", url, *FAST)
    assert code == 0, err
    assert "every packet acknowledged" in err
    assert protocol_bs2sim.stamps.get(f"golden-{name}").packets_received == golden_packets(name)


def test_flash_packets_file_and_eeprom_image(tmp_path: Path) -> None:
    packets = golden_packets("boebot_maneuvers")
    pk = tmp_path / "prog.pkt"
    pk.write_bytes(b"".join(packets))
    code, _, err = run("flash", str(pk), "--port", "bs2sim://pk?instant", *FAST)
    assert code == 0, err
    assert protocol_bs2sim.stamps.get("pk").packets_received == packets
    doc = json.loads((CORPUS / "boebot_maneuvers.json").read_text())
    binf = tmp_path / "prog.bin"
    binf.write_bytes(bytes.fromhex(doc["eeprom"]))
    code, _, err = run("flash", str(binf), "--port", "bs2sim://bin?instant", *FAST)
    assert code == 0, err
    stamp = protocol_bs2sim.stamps.get("bin")
    assert len(stamp.packets_received) == 128  # a bare image is sent whole
    assert bytes(stamp.eeprom) == bytes.fromhex(doc["eeprom"])


@pytest.mark.parametrize(
    ("fault", "code", "text"),
    [
        ("noecho", 20, "nothing echoed"),
        ("noreply", 21, "does not answer"),
        ("model=BS2sx", 23, "is a BS2sx firmware 1.0, but"),
        ("nak1@2", 31, "packet 2/6 (EEPROM $7B0-$7BF): the Stamp reported a communication error"),
        ("nak2", 32, "EEPROM write error (NAK 0x02)"),
        ("noack@3", 34, "packet 3/6 (EEPROM $7C0-$7CF): echoed but not acknowledged"),
        ("close@2", 13, "vanished while in use"),
        # more line noise after every reset than a reflected break explains (8 bytes at most)
        ("garbage=12", 22, "BS2: unexpected bytes 00 30 FF 00 F8 80 00 30 instead of the echo"),
    ],
)
def test_flash_faults_message_and_exit_code(fault: str, code: int, text: str) -> None:
    url = f"bs2sim://?instant&fault={fault}"
    got, out, err = run(
        "flash", str(CORPUS / "boebot_maneuvers.json"), "--port", url, *FAST, *fault_options(fault)
    )
    assert got == code
    lines = err.strip().splitlines()
    errors_ = [line for line in lines if line.startswith("stampgen: error: ")]
    assert errors_ == [lines[-1]] and text in lines[-1], err
    assert "acknowledged" not in out + err.replace("not acknowledged", "")


def test_garbage_after_reset_is_tolerated() -> None:
    url = "bs2sim://?instant&fault=garbage=4"
    code, _, err = run("flash", str(CORPUS / "debug_20.json"), "--port", url, *FAST)
    assert code == 0, err


def test_identify_reports_model_and_version() -> None:
    code, out, _ = run("identify", "--port", "bs2sim://?instant")
    assert code == 0 and out.startswith("BS2 firmware 1.0 on bs2sim://")
    code, out, _ = run(
        "identify", "--port", "bs2sim://?instant&model=BS2pe", "--id-timeout", "0.05"
    )
    assert code == 0 and out.startswith("BS2pe40 firmware 1.0")


def test_identify_and_ports_speak_json() -> None:
    code, out, _ = run("identify", "--port", "bs2sim://?instant&model=BS2pe", "--json",
                       "--id-timeout", "0.05")
    assert code == 0
    # a BS2pe40 v1.0 answers its 'I' with 'I' (protocol.md 3.2: 'I'..'K' = BS2pe40 v1.0-1.2)
    assert json.loads(out) == {"port": "bs2sim://?instant&model=BS2pe", "model": "BS2pe",
                               "variant": "BS2pe40", "firmware": "1.0", "reply": ord("I")}
    code, out, _ = run("ports", "--json")
    assert code == 0
    listed = json.loads(out)
    assert isinstance(listed, list)
    assert all(set(p) == {"device", "description", "vid", "pid", "manufacturer",
                          "likely_stamp"} for p in listed)


def test_monitor_help_lists_the_exit_codes_as_flash_does() -> None:
    code, out, _ = run("monitor", "--help")
    assert code == 0 and "Exit codes:" in out and " 13  " in out


def test_identification_is_retried() -> None:
    code, _, err = run(
        "identify",
        "--port",
        "bs2sim://?instant&fault=noecho",
        "--retries",
        "3",
        "--id-timeout",
        "0.02",
    )
    assert code == 20
    assert err.count("retrying") == 2  # attempts 1 and 2 failed and were retried


def test_too_large_and_bad_images(tmp_path: Path) -> None:
    big = tmp_path / "big.pkt"
    big.write_bytes(b"".join(make_packet(n % 128, bytes(16)) for n in range(129)))
    code, _, err = run("flash", str(big), "--port", "bs2sim://?instant")
    assert code == 40 and "program too large: 129 packets (2322 bytes)" in err
    odd = tmp_path / "odd.pkt"
    odd.write_bytes(bytes(20))
    code, _, err = run("flash", str(odd), "--port", "bs2sim://?instant")
    assert code == 41 and "neither a multiple of 18" in err
    bad = tmp_path / "bad.pkt"
    bad.write_bytes(make_packet(127, bytes(16))[:-1] + b"\x00")
    code, _, err = run("flash", str(bad), "--port", "bs2sim://?instant")
    assert code == 41 and "checksum 0x00 is wrong (expected 0x01)" in err
    code, _, err = run("flash", str(tmp_path / "missing.bs2"), "--port", "bs2sim://")
    assert code == 2 and "no such file" in err


def test_source_error_is_reported_as_tokenize_does_before_touching_the_port(
    tmp_path: Path,
) -> None:
    """Issue 9 section 7: FILE:LINE:COL: error N: text, the line and a caret, like tokenize
    (flash used to print the bare message); the port is never opened (no exit 10)."""
    src = tmp_path / "broken.bs2"
    src.write_text("' {$STAMP BS2}\n' {$PBASIC 2.5}\nx VAR Word\nx = 5 +\n")
    code, _, err = run("flash", str(src), "--port", "/dev/does-not-exist")
    assert code == 1
    # x = 5 + : the missing operand is at the end of line 4, column 8 (error 141)
    assert err.splitlines() == [
        f"{src}:4:8: error 141: Expected a constant, variable, unary operator, or '('",
        "    x = 5 +",
        "           ^",
    ]
    tokenized, _, tokenize_err = run("tokenize", str(src))
    assert (tokenized, tokenize_err) == (1, err)
    assert not src.with_suffix(".bin").exists()


def test_an_image_the_vm_cannot_decode_is_flashed_with_a_warning(tmp_path: Path) -> None:
    """Issue 9 section 7: random bytes were flashed with nothing but "every packet
    acknowledged".  Now one warning line first (the image is still the user's to flash)."""
    import random

    rnd = tmp_path / "random.bin"
    rnd.write_bytes(random.Random(3).randbytes(2048))
    code, _, err = run("flash", str(rnd), "--port", "bs2sim://rnd?instant", *FAST)
    assert code == 0, err
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert len(warnings) == 1, err
    # the decoder's own message (stampgen.vm.decode) inside the one line
    assert warnings[0].startswith(
        f"stampgen: warning: {rnd}: the virtual BS2 cannot decode this image (cannot decode "
        "the program at bit address 0: start address "
    ) and warnings[0].endswith("); flashing it anyway"), err
    assert len(protocol_bs2sim.stamps.get("rnd").packets_received) == 128
    good = tmp_path / "good.bin"
    doc = json.loads((CORPUS / "boebot_maneuvers.json").read_text())
    good.write_bytes(bytes.fromhex(doc["eeprom"]))
    code, _, err = run("flash", str(good), "--port", "bs2sim://?instant", *FAST)
    assert code == 0 and "warning" not in err, err


def test_missing_port_and_busy_port(tmp_path: Path) -> None:
    code, _, err = run("flash", str(CORPUS / "debug_20.json"), "--port", "/dev/nonexistent-tty9")
    assert code == 10 and "no such port" in err
    pty = pytest.importorskip("pty")
    master, slave = pty.openpty()
    import os

    path = os.ttyname(slave)
    holder = serial.Serial(path, exclusive=True)
    try:
        code, _, err = run("flash", str(CORPUS / "debug_20.json"), "--port", path)
        assert code == 11 and "is busy: another program" in err
    finally:
        holder.close()
        os.close(master)
        os.close(slave)


def test_permission_denied_names_the_dialout_group(monkeypatch: pytest.MonkeyPatch) -> None:
    """Root cannot be refused a device file, so the OS error is injected at serial_for_url."""

    def refuse(port: str, **kwargs: object) -> None:
        raise serial.SerialException(
            13, f"could not open port {port}: [Errno 13] Permission denied: '{port}'"
        )

    monkeypatch.setattr(serial, "serial_for_url", refuse)
    monkeypatch.setattr("sys.platform", "linux")
    code, _, err = run("identify", "--port", "/dev/ttyUSB0")
    assert code == 12 and "dialout" in err and "usermod" in err


def test_flash_then_monitor_shows_debug_output() -> None:
    pytest.importorskip("stampgen.vm.machine")
    code, out, err = run(
        "flash",
        str(CORPUS / "debug_20.bs2"),
        "--port",
        "bs2sim://mon?instant",
        "--monitor",
        "--until",
        DEBUG_20_END,
        *LIMIT,
        *FAST,
    )
    assert code == 0, err
    assert out == "Value: 0\nbA = 0\n"
    # A second open of the same Stamp with --reset: the program runs again from EEPROM.
    code, out, _ = run("monitor", "--port", "bs2sim://mon", "--until", DEBUG_20_END, *LIMIT,
                       "--reset")
    assert code == 0 and out == "Value: 0\nbA = 0\n"


def test_a_slowly_loaded_image_still_shows_its_first_output(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Issue 9: `image=prog.bs2` is tokenized when the port opens; on a loaded machine that took
    longer than the 0.3 s boot window, the program ran inside the open's RX flush and its first
    lines were lost (the e2e terminal test then waited out its limit).  The Stamp now powers up
    once its image is loaded.  The slow load is a sleep, which never returns early."""
    pytest.importorskip("stampgen.vm.machine")
    import time

    from stampgen.bridge import image
    from stampgen.bridge.virtual import BOOT_WINDOW_S

    fast_load = image.load

    def slow_load(*args: object, **kwargs: object) -> image.FlashImage:
        time.sleep(2 * BOOT_WINDOW_S)
        return fast_load(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(image, "load", slow_load)
    url = f"bs2sim://?instant&image={CORPUS / 'debug_20.json'}"
    code, out, err = run("monitor", "--port", url, "--until", DEBUG_20_END, *LIMIT)
    assert code == 0 and out == "Value: 0\nbA = 0\n", err


def test_monitor_until_text_that_never_comes_is_exit_50() -> None:
    pytest.importorskip("stampgen.vm.machine")
    url = f"bs2sim://?instant&image={CORPUS / 'debug_20.json'}"
    # the program ENDs after its two lines, so "bA = 1" cannot come, however long we wait; what
    # did come is shown (all of it, unless a loaded machine was slower than the 2 s)
    code, out, err = run("monitor", "--port", url, "--until", "bA = 1", "--duration", "2")
    assert code == 50 and "Value: 0\nbA = 0\n".startswith(out), err
    assert err.strip() == (
        "stampgen: error: --until 'bA = 1': not in the Stamp's output within 2 s "
        f"({len(out)} bytes received)"
    )
    code, _, err = run("monitor", "--port", url, "--until", "")
    assert code == 2 and "--until: the text is empty" in err
    code, _, err = run("monitor", "--port", url, "--until", "\u20ac")
    assert code == 2 and "beyond latin-1" in err


def test_monitor_raw_keeps_bytes(tmp_path: Path) -> None:
    pytest.importorskip("stampgen.vm.machine")
    ee = tmp_path / "ee.bin"
    code, _, err = run(
        "flash", str(CORPUS / "debug_20.bs2"), "--port", f"bs2sim://?instant&eeprom={ee}", *FAST
    )
    assert code == 0 and ee.stat().st_size == 2048, err
    # A new Stamp from the saved EEPROM powers up and runs the program (no BREAK at boot).
    code, out, _ = run(
        "monitor", "--port", f"bs2sim://?eeprom={ee}", "--raw", "--until", DEBUG_20_END, *LIMIT
    )
    assert code == 0 and out == "Value: 0\rbA = 0\r"


def test_env_port_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STAMPGEN_PORT", "bs2sim://?instant")
    code, out, _ = run("identify")
    assert code == 0 and "on bs2sim://?instant" in out


def test_virtual_stamp_needs_exactly_one_transport() -> None:
    code, _, err = run("virtual-stamp")
    assert code == 2 and "exactly one of --pty or --rfc2217" in err
    code, _, err = run("virtual-stamp", "--pty", "--fault", "bogus")
    assert code == 2 and "unknown fault 'bogus'" in err


def test_multi_slot_model_download_goes_to_the_slot() -> None:
    """A BS2sx image: identify with 'X', slot byte (echo only), then the packets."""
    code, _, err = run(
        "flash",
        str(CORPUS / "debug_20.json"),
        "--stamp",
        "BS2sx",
        "--slot",
        "2",
        "--port",
        "bs2sim://sx?instant&model=BS2sx",
        *FAST,
    )
    assert code == 0, err
    stamp = protocol_bs2sim.stamps.get("sx")
    packets = golden_packets("debug_20")
    assert stamp.packets_received == packets
    last = packets[-1]  # block 0x7F of slot 2 lives at 2 * 2048 + 0x7F0
    assert bytes(stamp.eeprom[2 * 2048 + 0x7F0 : 2 * 2048 + 0x800]) == last[1:17]


def test_slot_for_a_bs2_is_a_usage_error() -> None:
    code, _, err = run("flash", str(CORPUS / "debug_20.json"), "--slot", "2", "--port", "bs2sim://")
    assert code == 2 and "--slot 2: the BS2 has no program slots" in err


def test_wrong_model_for_an_image_target() -> None:
    code, _, err = run(
        "flash",
        str(CORPUS / "debug_20.json"),
        "--stamp",
        "BS2e",
        "--port",
        "bs2sim://?instant",
        *FAST,
    )
    assert code == 23 and "is a BS2 firmware 1.0, but" in err and "for the BS2e" in err


def test_host_at_the_wrong_baud_gets_echo_but_no_reply() -> None:
    from stampgen.bridge.transport import register_url_handlers

    register_url_handlers()
    port = serial.serial_for_url("bs2sim://?instant", baudrate=19200, timeout=0.2)
    try:
        port.dtr = False
        port.write(b"B")
        assert port.read(2) == b"B"  # the echo is a resistor; the BS2 heard garbage
        assert "19200 baud" in port.stamp.log[-1]
    finally:
        port.close()


def test_trace_and_progress(monkeypatch: pytest.MonkeyPatch) -> None:
    code, _, err = run(
        "flash",
        str(CORPUS / "debug_20.json"),
        "--port",
        "bs2sim://?instant",
        "--trace",
        "--retries",
        "1",
    )
    assert code == 0
    assert "TRACE" in err and "write 18: FD 00" in err and "read 19/19:" in err
    import io

    from stampgen.bridge.session import ProgressBar

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Tty()
    bar = ProgressBar(stream, width=10)
    bar(64, 128, 1152, 2304)
    bar(128, 128, 2304, 2304)
    bar.done()
    assert stream.getvalue().endswith("\r[##########] 128/128 packets  2304/2304 bytes\n")
    assert "[#####.....] 64/128 packets  1152/2304 bytes" in stream.getvalue()


def test_ports_command_runs() -> None:
    code, out, err = run("ports", "--all")
    assert code == 0 and (out or "no serial ports found" in err)


def _fake_comports(monkeypatch: pytest.MonkeyPatch, *ports: tuple[str, int | None, str]) -> None:
    from serial.tools import list_ports
    from serial.tools.list_ports_common import ListPortInfo

    infos = []
    for device, vid, description in ports:
        info = ListPortInfo(device, skip_link_detection=True)
        info.vid, info.pid, info.description = vid, 0x6001 if vid else None, description
        infos.append(info)
    monkeypatch.setattr(list_ports, "comports", lambda *a, **k: infos)


def test_port_omitted_picks_the_one_likely_adapter(monkeypatch: pytest.MonkeyPatch) -> None:
    """The FTDI adapter (VID 0403) is chosen over an Arduino; its "device" is a virtual Stamp."""
    monkeypatch.delenv("STAMPGEN_PORT", raising=False)
    _fake_comports(
        monkeypatch,
        ("/dev/ttyACM0", 0x2341, "Arduino Uno"),
        ("bs2sim://auto?instant", 0x0403, "FT232R USB UART"),
    )
    code, out, _ = run("identify")
    assert code == 0 and out.startswith("BS2 firmware 1.0 on bs2sim://auto?instant")
    code, _, err = run("flash", str(CORPUS / "debug_20.json"), *FAST)
    assert code == 0 and "on bs2sim://auto?instant" in err
    # --port beats $STAMPGEN_PORT, which beats the adapter search.
    monkeypatch.setenv("STAMPGEN_PORT", "/dev/nonexistent-tty8")
    code, _, err = run("identify")
    assert code == 10 and "/dev/nonexistent-tty8: no such port" in err
    code, out, _ = run("identify", "--port", "bs2sim://?instant")
    assert code == 0 and "on bs2sim://?instant" in out


def test_port_omitted_with_two_or_no_adapters_is_a_usage_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("STAMPGEN_PORT", raising=False)
    _fake_comports(
        monkeypatch, ("/dev/ttyUSB0", 0x0403, "FT232R"), ("/dev/ttyUSB1", 0x0403, "FT232R")
    )
    code, _, err = run("identify")
    assert code == 2
    assert "several likely Stamp ports (/dev/ttyUSB0, /dev/ttyUSB1); choose one with --port" in err
    _fake_comports(monkeypatch, ("/dev/ttyACM0", 0x2341, "Arduino Uno"))
    code, _, err = run("flash", str(CORPUS / "debug_20.json"))
    assert code == 2 and "no Parallax/FTDI adapter found (serial ports: /dev/ttyACM0)" in err


def test_flash_source_refuses_a_stamp_that_is_not_its_target() -> None:
    """{$STAMP BS2} source against a Stamp answering as a BS2e: refused before any packet."""
    code, _, err = run(
        "flash", str(CORPUS / "debug_20.bs2"), "--port", "bs2sim://e?instant&model=BS2e", *FAST
    )
    assert (
        code == 23 and "is a BS2e firmware 1.0, but" in err and "debug_20.bs2 is for the BS2" in err
    )
    assert protocol_bs2sim.stamps.get("e").packets_received == []


def test_no_echo_adds_the_missing_dsr_rts_loopback(monkeypatch: pytest.MonkeyPatch) -> None:
    """protocol.md 5's last row: no loopback as well = not a Parallax board / no cable."""
    args = ["identify", "--port", "bs2sim://?instant&fault=noecho", "--retries", "1"]
    code, _, err = run(*args, "--id-timeout", "0.02")
    assert code == 20 and "DSR-RTS loopback of Parallax boards is missing too" in err
    # A board whose loopback works but whose Stamp does not echo: the plain diagnosis.
    monkeypatch.setattr(protocol_bs2sim.Serial, "dsr", property(lambda self: bool(self._rts_state)))
    code, _, err = run(*args, "--id-timeout", "0.02")
    assert code == 20 and "nothing echoed" in err and "loopback" not in err


def test_monitor_talks_at_the_models_speed(tmp_path: Path) -> None:
    """DEBUGIN on a BS2px needs 19200 baud (protocol.md 7): at 9600 its UART hears garbage."""
    pytest.importorskip("stampgen.vm.machine")
    src = tmp_path / "keys.bs2"
    src.write_text(
        "' {$STAMP BS2}\n' {$PBASIC 2.5}\nkey VAR Byte\n"
        'DO\n  DEBUGIN key\n  DEBUG "key ", DEC key, CR\nLOOP\n'
    )
    url = f"bs2sim://?instant&model=BS2px&image={src}"
    # The input is held past bs2sim's 0.3 s boot window, so no byte is eaten by the boot.
    args = ["monitor", "--port", url, "--no-echo", "--hold-input", "0.6"]
    right = CliRunner().invoke(
        main, [*args, "--stamp", "BS2px", "--until", "key 66\r", *LIMIT], input=b"AB"
    )
    assert right.exit_code == 0 and right.stdout == "key 65\nkey 66\n", right.stderr
    # The default, a BS2's 9600 baud: nothing may come.  An absence has no event to wait on,
    # so this one keeps a window (a slow machine can only make it pass more easily).
    wrong = CliRunner().invoke(main, [*args, "--duration", "0.8"], input=b"AB")
    assert wrong.exit_code == 0 and wrong.stdout == ""


def test_a_slow_image_load_does_not_eat_the_first_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """bs2sim:// powered its Stamp up before tokenizing `image=`; on a busy machine the load
    outlasted the 0.3 s boot window, the program "ran" during it, and the port's opening
    flush threw its first DEBUG output away (a monitor then showed nothing)."""
    pytest.importorskip("stampgen.vm.machine")
    import time

    from stampgen.bridge import image
    from stampgen.bridge.transport import SerialLink

    real_load = image.load

    def slow_load(*args: object, **kwargs: object) -> image.FlashImage:
        time.sleep(0.5)  # a busy machine: longer than the boot window
        return real_load(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(image, "load", slow_load)
    src = tmp_path / "hi.bs2"
    src.write_text("' {$STAMP BS2}\n' {$PBASIC 2.5}\nDEBUG \"xy\"\nEND\n")
    got = b""
    with SerialLink(f"bs2sim://?instant&image={src}") as link:
        deadline = time.monotonic() + 20
        while got != b"xy" and time.monotonic() < deadline:
            got += link.read_available(0.05)
    assert got == b"xy"
