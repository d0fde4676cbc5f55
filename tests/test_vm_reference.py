"""Whole programs on the compiled VM agree with a slow, direct interpreter of the same tokens.

The VM compiles traces of instructions into Python (stampgen.vm.codegen): GOTO and GOSUB are
followed inline, RETURNs matched at compile time, loops become `while`, fetch costs are summed
and added only where time is observed. This test runs the golden corpus's 400 random programs
(../shared/corpus/rand_*.json: LET, IF, GOTO, GOSUB/RETURN, FOR/NEXT, LOOKUP, LOOKDOWN, READ,
WRITE, DEBUG, PULSOUT, PAUSE, pin instructions), the corpus's feature snippets and the behaviour
vectors that use only those instructions (plus BRANCH, RANDOM, REVERSE) a second way, one
decoded instruction at a time with nothing folded, and compares everything observable: DEBUG
bytes, every pin event with its virtual time, and for programs that end the RAM, EEPROM,
statement count and final time.

The interpreter (stampgen.vm.reference, also `stampgen emulate --reference`) follows tokens.md
§4/§8 and semantics.md §2-§5 directly; it shares with the VM only the instruction table
(decoding and base costs), the number formatter (tested against the manuals in test_vm_ops.py)
and the operator helpers.
"""

from __future__ import annotations

import json
from pathlib import Path

from stampgen.vm import Device, Machine, StopReason
from stampgen.vm.decode import DecodeError, reachable
from stampgen.vm.reference import Reference, supported

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
LIMIT_US = 300_000


class Events(Device):
    """Every output event, as comparable tuples."""

    def __init__(self) -> None:
        self.log: list[tuple] = []

    def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
        self.log.append(("level", t_us, pin, value, output))

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.log.append(("pulse", t_us, pin, width_us))

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        self.log.append(("serial", t_us, pin, byte, baud))


def _runs_on_the_reference(image: bytes) -> bool:
    return all(supported(ins) for ins in reachable(image).values())


def compare(name: str, image: bytes, limit_us: int = LIMIT_US) -> str:
    """Run both ways for `limit_us` of virtual time and compare; 'end', 'time' or 'crash'."""
    ref = Reference(image)
    running, crash = True, None
    while running and ref.t < limit_us:
        try:
            running = ref.step()
        except DecodeError as exc:  # it WROTE over its own code, then ran into garbage
            running, crash = False, exc.message
    m = Machine(image)
    events = m.attach(Events())
    reason = m.run(until_us=limit_us)
    if crash is not None:
        assert reason is StopReason.CRASH and m.crash_message == crash, name
        assert events.log == ref.events and m.eeprom == ref.ee, name
        return "crash"
    if not running:
        assert reason is StopReason.END, name
        assert m.debug_output == bytes(ref.debug), name
        assert events.log == ref.events, name
        assert m.words[1:] == ref.words[1:], name
        assert m.eeprom == ref.ee, name
        assert (m.statements, m.time_us) == (ref.count, ref.t), name
        return "end"
    assert reason is StopReason.TIME and m.time_us >= limit_us, name
    assert [e for e in events.log if e[1] < limit_us] == \
        [e for e in ref.events if e[1] < limit_us], name
    return "time"


def _corpus(pattern: str) -> list[tuple[str, bytes]]:
    out = []
    for path in sorted(CORPUS.glob(pattern)):
        doc = json.loads(path.read_text())
        if doc.get("ok"):
            out.append((path.stem, bytes.fromhex(doc["eeprom"])))
    return out


def test_random_programs_agree_with_the_reference_interpreter() -> None:
    outcomes = [compare(name, image) for name, image in _corpus("rand_*.json")]
    # both kinds are really compared (and the one program that overwrites its own code)
    assert outcomes.count("end") > 100 and outcomes.count("time") > 10


def test_feature_snippets_agree_with_the_reference_interpreter() -> None:
    snippets = [(n, im) for n, im in _corpus("*.json") if not n.startswith("rand_")]
    chosen = [(n, im) for n, im in snippets if _runs_on_the_reference(im)]
    assert len(chosen) > 100
    outcomes = [compare(name, image) for name, image in chosen]
    assert outcomes.count("end") > 50


def test_vector_programs_agree_with_the_reference_interpreter() -> None:
    from stampgen.pbasic import tokenize

    vectors = sorted((CORPUS.parent / "vectors").glob("*.json"))
    images = [(p.stem, tokenize(json.loads(p.read_text())["source"]).eeprom) for p in vectors]
    chosen = [(n, im) for n, im in images if _runs_on_the_reference(im)]
    assert len(chosen) > 50
    # every vector ends (vectors/README.md), some after many seconds of DEBUG output
    assert all(compare(name, image, 60_000_000) == "end" for name, image in chosen)


# ---- stampgen emulate --reference ---------------------------------------------------------------


def _invoke(*args: str) -> tuple[int, bytes, str]:
    import inspect

    from click.testing import CliRunner

    from stampgen.cli import main

    separate = "mix_stderr" in inspect.signature(CliRunner.__init__).parameters
    runner = CliRunner(mix_stderr=False) if separate else CliRunner()  # type: ignore[call-arg]
    res = runner.invoke(main, list(args), catch_exceptions=False)
    return res.exit_code, res.stdout_bytes, res.stderr


SOURCE = """' {$STAMP BS2}
' {$PBASIC 2.5}
i VAR Byte
s VAR Word
FOR i = 1 TO 3
  s = s + i * i
  DEBUG DEC i, ":", DEC s, CR
  PAUSE 100
NEXT
END
"""


def test_emulate_reference_prints_what_the_vm_prints_in_the_same_virtual_time(
        tmp_path: Path) -> None:
    src = tmp_path / "squares.bs2"
    src.write_text(SOURCE)
    code, vm_out, vm_err = _invoke("emulate", str(src), "--raw", "--stats")
    assert code == 0
    code, ref_out, ref_err = _invoke("emulate", str(src), "--raw", "--stats", "--reference")
    assert code == 0
    # PBASIC evaluates left to right: s = (s + i) * i, so 1, (1 + 2) * 2 = 6, (6 + 3) * 3 = 27
    assert ref_out == vm_out == b"1:1\r2:6\r3:27\r"
    vm_stats, ref_stats = json.loads(vm_err.splitlines()[-1]), json.loads(ref_err.splitlines()[-1])
    assert ref_stats["interpreter"] == "reference" and ref_stats["reason"] == "end"
    assert (ref_stats["statements"], ref_stats["virtual_s"]) == \
        (vm_stats["statements"], vm_stats["virtual_s"])


def test_emulate_reference_stops_at_the_time_limit(tmp_path: Path) -> None:
    src = tmp_path / "forever.bs2"
    src.write_text("' {$STAMP BS2}\n' {$PBASIC 2.5}\nDO\n  PAUSE 100\n  DEBUG \"x\"\nLOOP\n")
    code, out, err = _invoke("emulate", str(src), "--raw", "--reference", "--max-time", "1")
    # each pass: PAUSE 100 plus fetches plus one byte at 9600 baud, about 0.1 s: 9 passes in 1 s
    assert code == 0 and out == b"x" * len(out) and 8 <= len(out) <= 10
    assert "stopped at the virtual time limit (1 s)" in err


def test_emulate_reference_refuses_what_it_does_not_run(tmp_path: Path) -> None:
    src = tmp_path / "serin.bs2"
    src.write_text("' {$STAMP BS2}\nx VAR Byte\nSERIN 16, 84, [x]\nEND\n")
    code, _, err = _invoke("emulate", str(src), "--reference")
    assert code == 1 and err.count("\n") == 1
    assert err.startswith("stampgen: error: the reference interpreter does not run SERIN")
    trace = tmp_path / "t.csv"
    code, _, err = _invoke("emulate", str(src), "--reference", "--input", "x",
                           "--trace", str(trace))
    assert code == 2 and "--reference runs without --input, --trace" in err
    assert not trace.exists() and not trace.with_name("t.csv.partial").exists()
