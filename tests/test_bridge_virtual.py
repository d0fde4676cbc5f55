"""The virtual Stamp's firmware side, and the host against it, in memory on a virtual clock."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stampgen.bridge import errors, protocol
from stampgen.bridge.image import split_packets
from stampgen.bridge.testing import MemLink
from stampgen.bridge.virtual import EEPROM_WRITE_S, Faults, State, VirtualStamp
from stampgen.cli_errors import exit_code

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
GOLDEN = [
    "boebot_maneuvers",
    "debug_20",
    "decl_data_at",
    "decl_data_basic",
    "io_serout",
    "rand_1000",
    "rand_1042",
    "boebot_polar_control",
]
BYTE_S = 10 / 9600  # one 8N1 byte at 9600 baud


def golden(name: str) -> dict:
    return json.loads((CORPUS / f"{name}.json").read_text())


def flash(
    stamp: VirtualStamp, packets: list[bytes], modem_lines: bool = True, attempts: int = 1
) -> MemLink:
    link = MemLink(stamp, modem_lines=modem_lines)
    identity = protocol.identify(link, target=protocol.BS2, attempts=attempts, timeout=0.25)
    protocol.download(link, identity, packets)
    assert protocol.sign_off(link)
    return link


@pytest.mark.parametrize("name", GOLDEN)
@pytest.mark.parametrize("modem_lines", [True, False], ids=["dtr-break", "pty-flush"])
def test_golden_packets_arrive_byte_identical(name: str, modem_lines: bool) -> None:
    doc = golden(name)
    packets = split_packets(bytes.fromhex(doc["packet_bytes"]))
    stamp = VirtualStamp(runner_factory=lambda image: None)
    link = flash(stamp, packets, modem_lines)
    assert stamp.packets_received == packets
    # The host sent the ID sequence, the golden packets and the sign-off, nothing else.
    assert bytes(link.written) == b"BS2\x00" + bytes.fromhex(doc["packet_bytes"]) + b"\x00"
    # Every flagged (defined/program) byte of the golden EEPROM is now in the Stamp's EEPROM.
    eeprom, flags = bytes.fromhex(doc["eeprom"]), bytes.fromhex(doc["flags"])
    for addr in range(2048):
        if flags[addr] & 0x02:
            assert stamp.eeprom[addr] == eeprom[addr], addr
    assert stamp.state is State.RUNNING


def test_paced_download_takes_the_wire_time() -> None:
    # 128 packets: each 18 bytes out (echo completes with them), 5 ms EEPROM write, 1 ACK byte.
    packets = [bytes([0x80 + n]) + bytes(16) + bytes([(-(0x80 + n)) & 0xFF]) for n in range(128)]
    stamp = VirtualStamp(runner_factory=lambda image: None)
    link = MemLink(stamp)
    identity = protocol.identify(link, target=protocol.BS2)
    start = link.now
    protocol.download(link, identity, packets)
    expected = 128 * (19 * BYTE_S + EEPROM_WRITE_S)  # = 128 * 24.79 ms = 3.173 s
    assert link.now - start == pytest.approx(expected, rel=1e-9)


def test_bs2_replies_and_echo_timing() -> None:
    stamp = VirtualStamp(runner_factory=lambda image: None, now=0.0)
    stamp.set_dtr(True, 0.0)
    stamp.set_break(True, 0.0)
    stamp.set_dtr(False, 0.002)
    stamp.set_break(False, 0.040)
    stamp.discard_output(0.060)
    stamp.receive(b"B", 0.1)
    # Echo completes with the byte (0.1 + 1 byte), the reply one byte later.
    assert stamp.poll(0.1 + BYTE_S) == b"B"
    assert stamp.poll(0.1 + 2 * BYTE_S) == b"\xbe"


def test_bad_checksum_gets_nak_01_and_stays_in_download() -> None:
    stamp = VirtualStamp(paced=False, runner_factory=lambda image: None)
    link = MemLink(stamp)
    identity = protocol.identify(link, target=protocol.BS2)
    bad = bytes([0xFF]) + bytes(16) + b"\x00"  # checksum should be 0x01
    with pytest.raises(errors.NakChecksum):
        protocol.download(link, identity, [bad])
    assert stamp.state is State.WAIT_PKT and stamp.packets_received == []


@pytest.mark.parametrize(
    ("spec", "error", "code"),
    [
        ("noecho", errors.NoEcho, 20),
        ("noreply", errors.NoReply, 21),
        ("nak1@2", errors.NakChecksum, 31),
        ("nak2", errors.NakEeprom, 32),
        ("noack@3", errors.MissingAck, 34),
    ],
)
def test_faults_give_their_errors(spec: str, error: type, code: int) -> None:
    packets = split_packets(bytes.fromhex(golden("boebot_maneuvers")["packet_bytes"]))
    stamp = VirtualStamp(paced=False, faults=Faults.parse([spec]), runner_factory=lambda i: None)
    with pytest.raises(error) as exc:
        flash(stamp, packets)
    assert exit_code(exc.value) == code


def test_another_models_reply_is_identified_as_that_model() -> None:
    stamp = VirtualStamp(paced=False, faults=Faults.parse(["model=BS2sx"]))
    identity = protocol.identify(MemLink(stamp), target=protocol.BS2, attempts=1)
    assert identity.model is protocol.BS2SX and identity.version == "1.0"


def test_garbage_after_reset_is_skipped() -> None:
    packets = split_packets(bytes.fromhex(golden("debug_20")["packet_bytes"]))
    stamp = VirtualStamp(faults=Faults.parse(["garbage=3"]), runner_factory=lambda i: None)
    flash(stamp, packets, modem_lines=False)
    assert stamp.packets_received == packets


def test_endless_garbage_is_line_noise() -> None:
    stamp = VirtualStamp(paced=False, faults=Faults.parse(["garbage=12"]))
    with pytest.raises(errors.Unidentified) as exc:
        protocol.identify(MemLink(stamp), target=protocol.BS2, attempts=1)
    assert "unexpected bytes" in exc.value.message


def test_close_fault_closes_the_stamp() -> None:
    packets = split_packets(bytes.fromhex(golden("boebot_maneuvers")["packet_bytes"]))
    closed: list[bool] = []
    stamp = VirtualStamp(
        paced=False, faults=Faults.parse(["close@2"]), on_close=lambda: closed.append(True)
    )
    with pytest.raises(errors.PacketNoEcho):
        flash(stamp, packets)  # MemLink has no OS port to vanish; SerialLink raises PortLost
    assert closed == [True] and stamp.closed and len(stamp.packets_received) == 1


@pytest.mark.parametrize("bad", ["nak3", "noack@0", "garbage=x", "model=BS9", "close=2"])
def test_bad_fault_specs_are_usage_errors(bad: str) -> None:
    with pytest.raises(errors.BridgeError) as exc:
        Faults.parse([bad])
    assert exit_code(exc.value) == 2


def test_reset_without_break_boots_the_program_after_the_window() -> None:
    started: list[bytes] = []

    def runner(image: bytes) -> None:
        started.append(image)

    eeprom = bytes(2047) + b"\x01"
    stamp = VirtualStamp(paced=False, eeprom=eeprom, runner_factory=runner, now=0.0)
    stamp.reset(1.0)  # e.g. a pty flush when a monitor opens the port
    stamp.poll(1.2)
    assert stamp.state is State.WAIT_ID
    stamp.poll(1.31)
    assert stamp.state is State.RUNNING and started[-1] == eeprom


def test_break_at_reset_keeps_the_stamp_waiting_for_identification() -> None:
    stamp = VirtualStamp(paced=False, now=0.0)
    stamp.set_break(True, 1.0)
    stamp.set_dtr(True, 1.0)
    stamp.set_dtr(False, 1.002)
    stamp.set_break(False, 1.04)
    stamp.poll(5.0)
    assert stamp.state is State.WAIT_ID


def test_signoff_starts_program_and_persists_eeprom() -> None:
    saved: list[bytes] = []
    doc = golden("debug_20")
    stamp = VirtualStamp(paced=False, on_download=saved.append, runner_factory=lambda i: None)
    flash(stamp, split_packets(bytes.fromhex(doc["packet_bytes"])))
    assert len(saved) == 1 and saved[0][0x7D0:0x800] == bytes.fromhex(doc["eeprom"])[0x7D0:0x800]


def test_debug_output_streams_after_sign_off() -> None:
    pytest.importorskip("stampgen.vm.machine")
    doc = golden("debug_20")  # DEBUG "Value: ", DEC wA, CR / DEBUG ? bA / END
    stamp = VirtualStamp(paced=False)
    link = flash(stamp, split_packets(bytes.fromhex(doc["packet_bytes"])))
    assert link.run_for(1.0) == b"Value: 0\rbA = 0\r"


LOOPING_SRC = """' {$STAMP BS2}
' {$PBASIC 2.5}
DO
  DEBUG "tick", CR
LOOP
"""


@pytest.mark.parametrize("modem_lines", [True, False], ids=["dtr-break", "pty-flush"])
def test_reflash_while_debug_output_is_streaming(modem_lines: bool) -> None:
    """protocol.md 8's last fault: a reset arrives while the program floods DEBUG output."""
    pytest.importorskip("stampgen.vm.machine")
    from stampgen.pbasic import tokenize

    looping = [bytes(p) for p in tokenize(LOOPING_SRC).packets]
    stamp = VirtualStamp()  # paced
    link = flash(stamp, looping, modem_lines)
    streamed = link.run_for(0.2)
    assert streamed.startswith(b"tick\rtick\r") and len(streamed) > 50
    # Flash again with output still coming: the reset stops it, the flush discards it.
    other = split_packets(bytes.fromhex(golden("debug_20")["packet_bytes"]))
    identity = protocol.identify(link, target=protocol.BS2, attempts=1)
    protocol.download(link, identity, other)
    assert protocol.sign_off(link)
    assert stamp.packets_received[-len(other) :] == other
    assert link.run_for(0.5) == b"Value: 0\rbA = 0\r"


def test_break_alone_enters_the_download_monitor() -> None:
    stamp = VirtualStamp(paced=False, runner_factory=lambda image: None, now=0.0)
    stamp.poll(1.0)
    assert stamp.state is State.RUNNING  # powered up, no BREAK: the EEPROM program runs
    stamp.set_break(True, 2.0)  # a host that forgets DTR
    stamp.set_break(False, 2.04)
    stamp.discard_output(2.06)
    stamp.receive(b"B", 2.1)
    assert stamp.poll(2.1) == b"B\xbe"


def test_pty_boot_window_waits_for_a_slow_downloader() -> None:
    stamp = VirtualStamp(paced=False, boot_window_s=1.0, runner_factory=lambda i: None, now=0.0)
    stamp.reset(5.0)  # the flush at the end of the host's reset sequence
    stamp.poll(5.9)
    assert stamp.state is State.WAIT_ID
    stamp.receive(b"B", 5.95)
    assert stamp.poll(5.95) == b"B\xbe"


def test_download_without_sign_off_is_kept_and_runs_after_idle() -> None:
    """stampbc (SBL) never sends the 0x00: the EEPROM is written anyway, and the program runs."""
    saved: list[bytes] = []
    packets = split_packets(bytes.fromhex(golden("debug_20")["packet_bytes"]))
    stamp = VirtualStamp(paced=False, on_download=saved.append, runner_factory=lambda i: None)
    link = MemLink(stamp)
    protocol.download(link, protocol.identify(link, target=protocol.BS2), packets)
    assert stamp.state is State.WAIT_PKT
    link.run_for(2.5)
    assert stamp.state is State.RUNNING and len(saved) == 1
    stamp2 = VirtualStamp(paced=False, on_download=saved.append, runner_factory=lambda i: None)
    link2 = MemLink(stamp2)
    protocol.download(link2, protocol.identify(link2, target=protocol.BS2), packets)
    link2.reset()  # the next session resets before the idle timeout: still saved once
    assert len(saved) == 2 and saved[1] == saved[0]


def test_break_is_reflected_as_one_zero_byte_a_character_into_it() -> None:
    """protocol.md 1: the echo resistor reflects the BREAK; the host's UART reads a 0x00 one
    character time (10 / 9600 s) after the break starts, long before the reset's final flush."""
    stamp = VirtualStamp(runner_factory=lambda image: None, now=0.0)
    stamp.set_dtr(True, 0.0)  # SBL's order: ATN and BREAK together
    stamp.set_break(True, 0.0)
    assert stamp.poll(0.9 * BYTE_S) == b""
    assert stamp.poll(BYTE_S) == b"\x00"
    stamp.set_dtr(False, 0.002)
    stamp.set_break(False, 0.038)
    assert stamp.poll(0.058) == b""  # nothing at the break's end
    stamp.receive(b"B", 0.06)
    assert stamp.poll(0.07) == b"B\xbe"


def test_sign_off_echo_is_handed_over_before_the_program_is_built() -> None:
    """Building the virtual BS2 takes real time; the echo (a resistor) must not wait for it,
    or a host reading the sign-off echo within 250 ms times out (seen: 0.5 s on a pty)."""
    built: list[bytes] = []
    stamp = VirtualStamp(paced=False, runner_factory=lambda image: built.append(image))
    link = MemLink(stamp)
    identity = protocol.identify(link, target=protocol.BS2)
    protocol.download(
        link, identity, split_packets(bytes.fromhex(golden("debug_20")["packet_bytes"]))
    )
    stamp.receive(b"\x00", link.now)
    assert stamp.poll(link.now) == b"\x00" and built == []
    stamp.poll(link.now)
    assert len(built) == 1 and stamp.state is State.RUNNING


def test_debugin_bytes_before_the_program_is_built_are_kept() -> None:
    """The sign-off and a keystroke in one write: the key reaches DEBUGIN once the machine is up."""

    class FakeRunner:
        error = None
        halted = False

        def __init__(self, image: bytes) -> None:
            self.fed: list[tuple[float, bytes]] = []

        def advance(self, t_rel: float) -> list[tuple[float, int]]:
            return []

        def feed(self, t_rel: float, data: bytes) -> None:
            self.fed.append((t_rel, data))

    stamp = VirtualStamp(paced=False, runner_factory=FakeRunner)
    link = MemLink(stamp)
    identity = protocol.identify(link, target=protocol.BS2)
    protocol.download(
        link, identity, split_packets(bytes.fromhex(golden("debug_20")["packet_bytes"]))
    )
    stamp.receive(b"\x007", link.now)
    assert stamp.poll(link.now) == b"\x007"  # both echoes, before the machine is built
    assert stamp.runner is None
    assert stamp.poll(link.now) == b""
    assert isinstance(stamp.runner, FakeRunner) and stamp.runner.fed == [(0.0, b"7")]
