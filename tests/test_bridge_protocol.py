"""The host side of the download protocol, driven by scripted bytes (no port, no timing)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stampgen.bridge import errors, protocol
from stampgen.bridge.image import checksum, make_packet
from stampgen.bridge.testing import ScriptedLink
from stampgen.cli_errors import exit_code

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"

# protocol.md 3.1: each ID byte comes back echoed, then the reply (256 - byte) & 0xFF.
BS2_ID = [
    (b"B", b"B\xbe"),  # 256 - 0x42 = 0xBE
    (b"S", b"S\xad"),  # 256 - 0x53 = 0xAD
    (b"2", b"2\xce"),  # 256 - 0x32 = 0xCE
    (b"\x00", b"\x00\x10"),  # version request, BCD 0x10 = firmware 1.0
]
# protocol.md 4.1 worked example: DEBUG "HI", CR / STOP is this single packet.
HI_PACKET = bytes.fromhex("FF00000000 30A0C792 66481384 4C3507C0 4B".replace(" ", ""))


def test_worked_example_packet_checksum() -> None:
    assert len(HI_PACKET) == 18
    assert sum(HI_PACKET) % 256 == 0
    assert make_packet(0x7F, HI_PACKET[1:17]) == HI_PACKET
    # An all-zero block n has checksum (-(0x80 + n)) & 0xFF: block 0 -> 0x80 (protocol.md 4.1).
    assert checksum(0x80, bytes(16)) == 0x80
    assert make_packet(0, bytes(16))[-1] == 0x80


def test_identify_bs2_sends_exactly_the_challenge() -> None:
    link = ScriptedLink(BS2_ID)
    identity = protocol.identify(link, target=protocol.BS2)
    assert (identity.model, identity.version, identity.reply) == (protocol.BS2, "1.0", 0x10)
    assert bytes(link.written) == b"BS2\x00"
    assert link.resets == 1 and link.finished


def test_identify_skips_reflected_break_before_first_echo() -> None:
    link = ScriptedLink(BS2_ID, after_reset=b"\x00\x00\x30")
    assert protocol.identify(link, target=protocol.BS2).version == "1.0"


@pytest.mark.parametrize(
    ("model", "query", "reply", "variant", "version"),
    [
        (protocol.BS2E, b"e", b"f", "BS2e", "1.1"),
        (protocol.BS2SX, b"X", b"Y", "BS2sx", "1.1"),
        (protocol.BS2SX, b"X", b"[", "BS2sx", "1.3"),
        (protocol.BS2P, b"P", b"q", "BS2p24", "1.1"),  # lowercase = 24-pin module
        (protocol.BS2P, b"P", b"R", "BS2p40", "1.2"),
        (protocol.BS2PE, b"I", b"k", "BS2pe24", "1.2"),
        (protocol.BS2PX, b"T", b"t", "BS2px24", "1.0"),
    ],
)
def test_identify_other_models(model, query, reply, variant, version) -> None:  # type: ignore[no-untyped-def]
    link = ScriptedLink([(query, query + reply)])
    identity = protocol.identify(link, target=model, models=[model])
    assert (identity.model, identity.variant, identity.version) == (model, variant, version)
    assert link.baud == model.baud


def test_probe_order_puts_target_first() -> None:
    order = protocol.probe_order(protocol.BS2SX)
    assert order[0] is protocol.BS2SX and len(order) == len(protocol.MODELS)


def test_no_echo_stops_after_first_model_and_retries() -> None:
    link = ScriptedLink([(b"B", b"")] * 3)
    with pytest.raises(errors.NoEcho) as exc:
        protocol.identify(link, attempts=3)
    assert exit_code(exc.value) == 20 and "nothing echoed" in exc.value.message
    assert link.resets == 3  # one probe per round: no echo for one model means none for any


def test_echo_without_reply_probes_every_model() -> None:
    script = [(b"B", b"B")] + [(m.id_bytes[:1], m.id_bytes[:1]) for m in protocol.MODELS[1:]]
    link = ScriptedLink(script)
    with pytest.raises(errors.NoReply) as exc:
        protocol.identify(link, attempts=1)
    assert exit_code(exc.value) == 21 and "power" in exc.value.message
    assert link.resets == len(protocol.MODELS) and link.finished


def test_wrong_replies_everywhere_is_unidentified() -> None:
    script = [(b"B", b"B\x41")] + [
        (m.id_bytes[:1], m.id_bytes[:1] + b"\x01") for m in protocol.MODELS[1:]
    ]
    with pytest.raises(errors.Unidentified) as exc:
        protocol.identify(ScriptedLink(script), attempts=1)
    assert exit_code(exc.value) == 22
    assert "'B' (0x42) got reply 0x41" in exc.value.message


def test_bs2_version_not_bcd_is_unknown_firmware() -> None:
    script = BS2_ID[:3] + [(b"\x00", b"\x00\x1f")]
    script += [(m.id_bytes[:1], m.id_bytes[:1]) for m in protocol.MODELS[1:]]
    with pytest.raises(errors.UnknownFirmware) as exc:
        protocol.identify(ScriptedLink(script), attempts=1)
    assert exit_code(exc.value) == 24 and "0x1F" in exc.value.message


def _bs2() -> protocol.Identity:
    return protocol.Identity(protocol.BS2, "BS2", "1.0", 0x10)


@pytest.mark.parametrize(
    ("reply", "error", "code", "text"),
    [
        (HI_PACKET + b"\x01", errors.NakChecksum, 31, "NAK 0x01"),
        (HI_PACKET + b"\x02", errors.NakEeprom, 32, "NAK 0x02"),
        (HI_PACKET + b"\x07", errors.NakUnknown, 33, "0x07"),
        (HI_PACKET, errors.MissingAck, 34, "not acknowledged"),
        (b"", errors.PacketNoEcho, 35, "no echo"),
        (HI_PACKET[:5], errors.PacketNoEcho, 35, "after 5 of 18"),
        (HI_PACKET[:3] + b"\x55" + HI_PACKET[4:] + b"\x00", errors.LineError, 30, "byte 3"),
    ],
)
def test_download_failures(reply, error, code, text) -> None:  # type: ignore[no-untyped-def]
    link = ScriptedLink([(HI_PACKET, reply)])
    with pytest.raises(error) as exc:
        protocol.download(link, _bs2(), [HI_PACKET])
    assert exit_code(exc.value) == code and text in exc.value.message
    assert "EEPROM $7F0-$7FF" in exc.value.message


class _LateLink:
    """A link on a virtual clock: after each write, its reply bytes arrive at the given delays
    (seconds after the write), e.g. a virtual Stamp descheduled on a loaded machine."""

    def __init__(self, arrivals: list[tuple[float, bytes]]) -> None:
        self.arrivals, self.now, self.due = arrivals, 0.0, bytearray()
        self.queue: list[tuple[float, int]] = []

    def write(self, data: bytes) -> None:
        self.queue = [(self.now + t, b) for t, chunk in self.arrivals for b in chunk]

    def read(self, n: int, timeout: float) -> bytes:
        ready = [(t, b) for t, b in self.queue if t <= self.now + timeout][:n]
        del self.queue[: len(ready)]
        # n bytes: the clock stops at the last one; fewer: the whole timeout passed
        self.now = ready[-1][0] if len(ready) == n and ready else self.now + timeout
        return bytes(b for _, b in ready)


def test_a_slow_but_talking_line_is_not_a_fault() -> None:
    """Issue 9: the first echo byte at 0.9 s, the rest at 1.5 s.  One 1 s limit for the whole
    packet called that "echo stopped after 1 of 18 bytes"; the limit is on silence (1 s)."""
    link = _LateLink([(0.9, HI_PACKET[:1]), (1.5, HI_PACKET[1:] + b"\x00")])
    protocol.download(link, _bs2(), [HI_PACKET], timeout=1.0)
    assert link.now == 1.5
    # A line that really stops: 1 byte, then 1 s of nothing, is still the fault (the rest at
    # 2.5 s is too late), and the message says how long it was quiet.
    link = _LateLink([(0.9, HI_PACKET[:1]), (2.5, HI_PACKET[1:] + b"\x00")])
    with pytest.raises(errors.PacketNoEcho, match=r"after 1 of 18 bytes \(then nothing for 1 s"):
        protocol.download(link, _bs2(), [HI_PACKET], timeout=1.0)
    # Echo complete, ACK never: MissingAck after the silence, as before.
    link = _LateLink([(0.5, HI_PACKET)])
    with pytest.raises(errors.MissingAck, match="nothing for 1 s after the echo"):
        protocol.download(link, _bs2(), [HI_PACKET], timeout=1.0)


def test_flash_waits_for_a_late_sign_off_echo_like_for_a_packet() -> None:
    """Issue 9: the sign-off echo 0.5 s late (a loaded virtual Stamp) was reported as "not
    echoed; the program may not have started" after the 250 ms ID timeout; it is not retried,
    so it gets the packet timeout (1 s).  Virtual clock: no wall time, no flakiness."""
    from stampgen.bridge import session
    from stampgen.bridge.image import load
    from stampgen.bridge.testing import MemLink
    from stampgen.bridge.virtual import State, VirtualStamp

    class LateSignOff(MemLink):
        delay = 0.5

        def write(self, data: bytes) -> None:
            stamp = self.stamp
            if data == b"\x00" and stamp.state is State.WAIT_PKT and stamp.packets_received:
                self.written += data
                stamp.receive(data, self.now + self.delay)  # reaches the Stamp this much later
            else:
                super().write(data)

    image = load(CORPUS / "debug_20.json")
    stamp = VirtualStamp(paced=False, runner_factory=lambda image: None)
    result = session.flash_on(LateSignOff(stamp), image)  # type: ignore[arg-type]
    assert result.signed_off and stamp.state is State.RUNNING
    # An echo that does not come within the 1 s is still reported as missing.
    LateSignOff.delay = 1.5
    stamp = VirtualStamp(paced=False, runner_factory=lambda image: None)
    assert not session.flash_on(LateSignOff(stamp), image).signed_off  # type: ignore[arg-type]


def test_download_golden_packets_stop_and_wait_with_progress() -> None:
    doc = json.loads((CORPUS / "boebot_maneuvers.json").read_text())
    raw = bytes.fromhex(doc["packet_bytes"])
    packets = [raw[i : i + 18] for i in range(0, len(raw), 18)]
    link = ScriptedLink([(p, p + b"\x00") for p in packets])
    seen: list[tuple[int, int, int, int]] = []
    protocol.download(link, _bs2(), packets, progress=lambda *a: seen.append(a))
    assert bytes(link.written) == raw and link.finished
    assert seen[-1] == (len(packets), len(packets), len(raw), len(raw))


def test_multi_slot_model_gets_slot_byte_without_reply() -> None:
    bs2e = protocol.Identity(protocol.BS2E, "BS2e", "1.0", ord("e"))
    link = ScriptedLink([(b"\x03", b"\x03"), (HI_PACKET, HI_PACKET + b"\x00")])
    protocol.download(link, bs2e, [HI_PACKET], slot=3)
    assert link.finished


def test_sign_off_is_one_zero_byte() -> None:
    link = ScriptedLink([(b"\x00", b"\x00")])
    assert protocol.sign_off(link) is True and bytes(link.written) == b"\x00"


def test_reply_in_the_models_family_but_not_the_table_is_unknown_firmware() -> None:
    # BS2sx replies 'X'..'[' for v1.0-1.3; ']' (0x5D) = 'X' + 5 would be an unknown v1.5.
    script = [(b"B", b"B"), (b"e", b"e"), (b"X", b"X]")]
    script += [(m.id_bytes[:1], m.id_bytes[:1]) for m in protocol.MODELS[3:]]
    with pytest.raises(errors.UnknownFirmware) as exc:
        protocol.identify(ScriptedLink(script), attempts=1)
    assert exit_code(exc.value) == 24
    assert "'X' (0x58) with ']' (0x5D): a BS2sx" in exc.value.message


def test_more_bytes_than_one_reply_during_identification_is_a_failure() -> None:
    """protocol.md 5 (IDE#328): surplus bytes are the ordinary "did not respond" kind of failure,
    reported with the bytes, never a match and never a crash."""
    link = ScriptedLink([(b"B", b"B\xbe\xbe\x00")])
    with pytest.raises(errors.Unidentified) as exc:
        protocol.identify(link, models=[protocol.BS2], attempts=1)
    assert exit_code(exc.value) == 22
    assert "'B' (0x42) got more than one reply byte (BE then BE 00)" in exc.value.message


@pytest.mark.parametrize("surplus", [b"\x00", b"\x00\x00\x10"])
def test_bytes_after_the_ack_are_a_line_error_not_a_success(surplus: bytes) -> None:
    # The last packet's ACK followed by surplus: before this check the download "succeeded".
    link = ScriptedLink([(HI_PACKET, HI_PACKET + b"\x00" + surplus)])
    with pytest.raises(errors.LineError) as exc:
        protocol.download(link, _bs2(), [HI_PACKET])
    assert exit_code(exc.value) == 30
    assert f"{len(surplus)} unexpected byte(s) {protocol.hexb(surplus)} after the ACK" in (
        exc.value.message
    )
