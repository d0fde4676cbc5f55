"""One-call emulation: source text or EEPROM image in, DEBUG bytes out."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from stampgen.errors import StampgenError
from stampgen.files import read_input
from stampgen.vm.decode import EEPROM_SIZE
from stampgen.vm.devices import Device
from stampgen.vm.machine import Machine, StopReason


@dataclass
class EmulationResult:
    """What `emulate` returns: the DEBUG bytes, why and when it stopped, and the machine itself."""

    debug: bytes
    reason: StopReason
    time_us: int
    statements: int
    wall_s: float
    machine: Machine

    @property
    def stats(self) -> dict:
        """The `--stats` line: statements, virtual seconds, wall seconds."""
        return run_stats(self.machine, self.wall_s, self.reason)


def run_stats(machine: Machine, wall_s: float, reason: StopReason) -> dict:
    """What `emulate --stats` prints: statements, virtual and wall seconds, their rate, why it
    stopped (one definition for the CLI and `EmulationResult.stats`)."""
    return {
        "statements": machine.statements,
        "virtual_s": round(machine.time_us / 1e6, 6),
        "wall_s": round(wall_s, 6),
        "statements_per_s": round(machine.statements / wall_s) if wall_s > 0 else None,
        "reason": reason.value,
    }


def load_program(path: str | Path) -> bytes:
    """The EEPROM image in a file: a 2048-byte image, a corpus JSON (`eeprom` hex) or PBASIC source.

    The content decides: exactly 2048 bytes is an image, a JSON object is read for its `eeprom`
    field, anything else is tokenized as PBASIC.
    """
    path = Path(path)
    data = read_input(path)
    if len(data) == EEPROM_SIZE and path.suffix.lower() != ".bs2":
        return data
    if data.lstrip().startswith(b"{"):
        import json

        try:
            doc = json.loads(data)
            return image_of(bytes.fromhex(doc["eeprom"]))
        except (ValueError, KeyError, TypeError):
            raise StampgenError(f"{path}: a JSON file needs an 'eeprom' field of hex") from None
    if path.suffix.lower() in (".bin", ".eeprom", ".img"):
        raise StampgenError(
            f"{path}: a BS2 EEPROM image is {EEPROM_SIZE} bytes, this file has {len(data)}"
        )
    try:
        return image_of(data.decode("latin-1"))
    except StampgenError as exc:
        if getattr(exc, "line", 0):  # a PBasicError: name the file, line and column
            raise StampgenError(f"{path}:{exc}") from None
        raise


def image_of(source_or_image: str | bytes | bytearray | Path | object) -> bytes:
    """The EEPROM image of a source text, a 2048-byte image, a tokenized Program or a file
    (a Path, or a str naming an existing .bs2/.bin/.json/.eeprom file: see `load_program`)."""
    if isinstance(source_or_image, Path):
        return load_program(source_or_image)
    if isinstance(source_or_image, (bytes, bytearray)):
        if len(source_or_image) != EEPROM_SIZE:
            raise StampgenError(
                f"a BS2 EEPROM image is {EEPROM_SIZE} bytes, this one has {len(source_or_image)}"
            )
        return bytes(source_or_image)
    if isinstance(source_or_image, str):
        if "\n" not in source_or_image and source_or_image.lower().endswith(
            (".bs2", ".bin", ".json", ".eeprom")
        ) and Path(source_or_image).is_file():
            return load_program(source_or_image)  # a file name, not program text
        from stampgen.pbasic import tokenize  # lazy: the tokenizer is only needed for sources

        return bytes(tokenize(source_or_image).eeprom)
    eeprom = getattr(source_or_image, "eeprom", None)
    if eeprom is not None:
        return image_of(bytes(eeprom))
    raise StampgenError(f"cannot emulate a {type(source_or_image).__name__}")


def emulate(
    source_or_image: str | bytes | bytearray | Path | object,
    max_time: float = 10.0,
    input: bytes | str = b"",
    devices: list[Device] | None = None,
) -> EmulationResult:
    """Run a program on a fresh virtual BS2 until END/STOP, `max_time` virtual seconds, or until
    it waits for more input than `input` holds.

    `input` is everything DEBUGIN / SERIN 16 will receive (no more comes afterwards). A program
    that reaches an undecodable instruction raises VMError, whose `.debug` holds the output
    until then and `.address` / `.time_us` / `.statements` say where and when it stopped.
    """
    m = Machine(image_of(source_or_image))
    for d in devices or ():
        m.attach(d)
    if input:
        m.feed_input(input)
    m.close_input()
    start = time.perf_counter()
    reason = m.run(until_us=max_time * 1e6)
    wall = time.perf_counter() - start
    return EmulationResult(m.debug_output, reason, m.time_us, m.statements, wall, m)
