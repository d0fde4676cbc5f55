"""The whole chain through the bridge, for every DEBUG vector and every golden corpus program.

Vectors: tokenize the source, download it to a paced virtual Stamp (in memory, virtual clock),
sign off, and read the DEBUG stream back: it must be the vector's `expected_debug`, byte for byte.
Corpus: the packets the host puts on the wire are the corpus `packet_bytes`, exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stampgen.bridge import protocol
from stampgen.bridge.image import split_packets
from stampgen.bridge.testing import MemLink
from stampgen.bridge.virtual import State, VirtualStamp

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VECTORS = sorted((SHARED / "vectors").glob("*.json"))
CORPUS_OK = sorted(
    p for p in (SHARED / "corpus").glob("*.json") if json.loads(p.read_text()).get("ok")
)


def _session(stamp: VirtualStamp, packets: list[bytes]) -> MemLink:
    link = MemLink(stamp)
    identity = protocol.identify(link, target=protocol.BS2, attempts=1)
    protocol.download(link, identity, packets)
    assert protocol.sign_off(link)
    return link


@pytest.mark.parametrize("path", VECTORS, ids=lambda p: p.stem)
def test_vector_debug_output_streams_back(path: Path) -> None:
    pytest.importorskip("stampgen.vm.machine")
    from stampgen.pbasic import tokenize

    vector = json.loads(path.read_text())
    program = tokenize(vector["source"])
    stamp = VirtualStamp()  # paced at 9600 baud; the clock is virtual, so this costs nothing
    link = _session(stamp, [bytes(p) for p in program.packets])
    out = bytearray()
    for _ in range(120):  # at most 60 virtual seconds; every vector ends with END
        out += link.run_for(0.5)
        runner = stamp.runner
        if runner is None or runner.halted or runner.error:
            out += link.run_for(0.1)  # the last bytes still on the wire
            break
    assert stamp.runner is not None and stamp.runner.error is None
    assert bytes(out) == vector["expected_debug"].encode("latin-1")


def test_whole_corpus_goes_out_byte_identical() -> None:
    """Every compiling corpus program (one session per program, one test to stay fast)."""
    assert len(CORPUS_OK) > 100
    for path in CORPUS_OK:
        doc = json.loads(path.read_text())
        raw = bytes.fromhex(doc["packet_bytes"])
        stamp = VirtualStamp(paced=False, runner_factory=lambda image: None)
        link = _session(stamp, split_packets(raw))
        assert bytes(link.written) == b"BS2\x00" + raw + b"\x00", path.name
        assert b"".join(stamp.packets_received) == raw, path.name
        assert stamp.state is State.RUNNING


@pytest.mark.parametrize("model", protocol.MODELS, ids=lambda m: m.name)
def test_every_model_identifies_and_downloads_to_its_slot(model: protocol.Model) -> None:
    raw = bytes.fromhex(
        json.loads((SHARED / "corpus" / "debug_20.json").read_text())["packet_bytes"]
    )
    stamp = VirtualStamp(model, runner_factory=lambda image: None)
    link = MemLink(stamp)
    identity = protocol.identify(link, target=model, attempts=1)
    assert identity.model is model and identity.version == "1.0"
    slot = 5 if model.slots else 0
    protocol.download(link, identity, split_packets(raw), slot=slot)
    assert b"".join(stamp.packets_received) == raw
    assert bytes(stamp.eeprom[slot * 2048 + 0x7F0 : slot * 2048 + 0x800]) == raw[-17:-1]
