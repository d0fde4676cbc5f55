"""The `stampgen tokenize` command's logic: read sources, write images, report errors, memory map.

Kept apart from cli.py so the command line only parses options; everything here is testable
without click.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stampgen.errors import InvalidValue, StampgenError, UsageError
from stampgen.files import read_input, refuse_same_file, same_path, write_atomic
from stampgen.pbasic import PBasicError, Program, tokenize
from stampgen.pbasic.program import (
    FLAG_DATA,
    FLAG_PROGRAM,
    FLAG_UNDEFINED_DATA,
    MODULE_NAMES,
)

USER_RAM_BYTES = 26


def read_source(path: Path) -> str:
    """Source text with one character per byte, as Parallax's tokenizer sees the file."""
    return read_input(path).decode("latin-1")


def format_error(path: str, source: str, err: PBasicError) -> str:
    """``FILE:LINE:COL: error N: text``, the source line, and a caret under the error span."""
    number = f" {err.code}" if err.code else ""  # code 0: our own "not supported" errors
    head = f"{path}:{err.line}:{err.column}: error{number}: {err.message}"
    if err.start == 0 and err.length == 0:
        return head  # about the whole program (no $STAMP, nothing to tokenize, 124): no span
    start = min(err.start, len(source))
    line_start = max(source.rfind("\n", 0, start), source.rfind("\r", 0, start)) + 1
    line_end = len(source)
    for ch in "\r\n":
        k = source.find(ch, line_start)
        if k >= 0:
            line_end = min(line_end, k)
    text = source[line_start:line_end]
    if not text and not err.line:
        return head
    shown = "".join(ch if ch == "\t" or ord(ch) >= 32 else " " for ch in text)
    col = start - line_start
    width = max(1, min(err.length, len(shown) - col)) if col < len(shown) else 1
    pad = "".join("\t" if ch == "\t" else " " for ch in shown[:col])
    return f"{head}\n    {shown}\n    {pad}{'^' * width}"


def memory_map(program: Program) -> str:
    """A text memory map in the spirit of the BASIC Stamp Editor's Memory Map window."""
    symbol = {FLAG_PROGRAM: "P", FLAG_DATA: "D", FLAG_UNDEFINED_DATA: "d"}
    lines = [
        f"EEPROM map ({MODULE_NAMES.get(program.module, 'BS2')}, "
        f"PBASIC {program.language / 100:.1f}): "
        "P program, D data, d reserved data, . unused; * block is downloaded",
    ]
    folded = 0
    for row in range(0, 2048, 64):
        if not any(program.flags[row : row + 64]):
            folded += 1
            continue
        if folded:
            lines.append(f"  ({folded * 64} unused bytes)")
            folded = 0
        cells = []
        for block in range(row, row + 64, 16):
            flags = program.flags[block : block + 16]
            mark = "*" if flags[0] & 0x80 else " "
            cells.append(mark + "".join(symbol.get(f & 3, ".") for f in flags))
        lines.append(f"  ${row:03X} " + " ".join(cells))
    if folded:
        lines.append(f"  ({folded * 64} unused bytes)")
    program_bytes = sum(1 for f in program.flags if f & 3 == FLAG_PROGRAM)
    data = sum(1 for f in program.flags if f & 3 == FLAG_DATA)
    reserved = sum(1 for f in program.flags if f & 3 == FLAG_UNDEFINED_DATA)
    free = 2048 - program_bytes - data - reserved
    lines.append(
        f"Program: {program_bytes} bytes   Data: {data} bytes   Reserved data: {reserved} bytes"
        f"   Free: {free} bytes   Packets: {len(program.packets)}"
    )
    bits, nibs, bytes_, words = program.var_counts
    used_bits = bits + 4 * nibs + 8 * bytes_ + 16 * words
    lines.append(
        f"RAM: {_plural(words, 'word')}, {_plural(bytes_, 'byte')}, {_plural(nibs, 'nib')}, "
        f"{_plural(bits, 'bit')} = {used_bits} bits "
        f"({used_bits / 8:g} of {USER_RAM_BYTES} bytes; {USER_RAM_BYTES * 8 - used_bits} bits free)"
        f"   DEBUG: {'yes' if program.debug else 'no'}"
    )
    lines.append("RAM map (bit 15 left): W word, B byte, N nib, b bit, . free; "
                 "INS/OUTS/DIRS are the I/O pins")
    for name, row in zip(REGISTER_NAMES, ram_map(program.var_counts), strict=True):
        lines.append(f"  {name:<5} {row[:8]} {row[8:]}")
    lines.extend(MODULE_MEMORY.get(program.module, ()))
    return "\n".join(lines)


#: what the BS2e/sx/p/pe have beyond the BS2's memory (modules.md §1; MAN22 p.92-93 Table 4.4).
#: The tokenizer's image is one 2 KB program slot on every module; which slot it goes to is the
#: download's business (`flash`), not the image's.
_SLOTS = "EEPROM: 8 program slots of 2048 bytes; this image is one of them"
_PAD_E = ("Scratchpad RAM (GET/PUT): 64 bytes, 0-62 free, 63 = running slot (bits 0-3, "
          "read-only)")
_PAD_P = ("Scratchpad RAM (GET/PUT): 136 bytes, 0-126 free, 127 = running slot (bits 0-3) and "
          "READ/WRITE slot (bits 4-7), 128-135 = polling registers")
MODULE_MEMORY: dict[int, tuple[str, ...]] = {
    3: (_PAD_E, _SLOTS), 4: (_PAD_E, _SLOTS), 5: (_PAD_P, _SLOTS), 6: (_PAD_P, _SLOTS),
}


REGISTER_NAMES = ("INS", "OUTS", "DIRS") + tuple(f"REG{k}" for k in range(13))


def ram_map(var_counts: Sequence[int]) -> list[str]:
    """What each of the 16 RAM words holds, bit 15 first, from the allocation of tokens.md §6.4.

    User variables are packed words first (from W0 = word 3), then bytes, nibs and bits, each
    class right after the previous one, so the counts alone give every variable's place.
    """
    bits, nibs, bytes_, words = var_counts
    cells = [["-"] * 16 for _ in range(3)] + [["."] * 16 for _ in range(13)]

    def mark(first_bit: int, count: int, unit: int, letter: str) -> None:
        for k in range(first_bit, first_bit + count * unit):
            cells[k // 16][k % 16] = letter

    byte_base = 2 * (3 + words)
    nib_base = 2 * (byte_base + bytes_)
    bit_base = 4 * (nib_base + nibs)
    mark(3 * 16, words, 16, "W")
    mark(byte_base * 8, bytes_, 8, "B")
    mark(nib_base * 4, nibs, 4, "N")
    mark(bit_base, bits, 1, "b")
    return ["".join(reversed(row)) for row in cells]


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def run_tokenize(
    sources: Sequence[str],
    output: str | None,
    output_dir: str | None,
    packets: str | None,
    show_map: bool,
    echo: Callable[[str], None],
    echo_err: Callable[[str], None],
    as_json: bool = False,
) -> int:
    """Tokenize each source; return the exit code: 1 if any failed to compile or could not be
    read or written, 2 if one is missing (a bad argument, as for every command)."""
    if not sources:
        raise UsageError("give at least one SRC.bs2")
    if output and output_dir:
        raise UsageError("use either -o/--output or --output-dir, not both")
    if len(sources) > 1 and (output or packets):
        raise UsageError("-o/--output and --packets take one SRC; use --output-dir for several")
    if as_json and show_map:
        raise UsageError("--map is a text report: give --map or --json, not both")
    code = 0
    for name in sources:
        row: dict[str, Any] = {"source": name, "ok": False, "module": None, "pbasic": None,
                               "eeprom_bytes": None, "packets": None, "ram_bits": None,
                               "debug": None, "outputs": [], "error": None}
        try:
            ok = _tokenize_one(name, output, output_dir, packets, show_map, echo, echo_err,
                               row if as_json else None, inputs=sources)
        except StampgenError as exc:  # unreadable source, unwritable output: go on with the rest
            echo_err(f"stampgen: error: {exc.message}")
            code = max(code, 2 if isinstance(exc, InvalidValue) else 1)  # as the CLI maps it
            row["error"] = {"message": exc.message}
            ok = True  # counted already
        if not ok:
            code = max(code, 1)
        if as_json:
            echo(json.dumps(row))
    return code


def _tokenize_one(name: str, output: str | None, output_dir: str | None, packets: str | None,
                  show_map: bool, echo: Callable[[str], None],
                  echo_err: Callable[[str], None], row: dict[str, Any] | None = None,
                  inputs: Sequence[str] = ()) -> bool:
    """Tokenize one source and write its image (and packets); False if it does not compile.

    A program that does not compile writes nothing. StampgenError if a file cannot be read or
    written. With `row` (--json) the outcome is filled in there instead of echoed as text.
    """
    path = Path(name)
    if output:
        image_path, image_what = Path(output), "-o/--output"
    elif output_dir:
        image_path, image_what = Path(output_dir) / (path.stem + ".bin"), "--output-dir:"
    else:
        image_path, image_what = path.with_suffix(".bin"), "the image"
    tok_path = Path(packets) if packets else None
    if output_dir and not packets:
        tok_path = Path(output_dir) / (path.stem + ".tok")
    tok_what = "--packets" if packets else "--output-dir:"
    refuse_same_file([(image_what, image_path), (tok_what, tok_path)], [name, *inputs])
    if tok_path is not None and same_path(image_path, tok_path):
        raise UsageError(f"the image and the packets would both go to {image_path}; "
                         "give --packets another file")
    source = read_source(path)
    try:
        program = tokenize(source)
    except PBasicError as err:
        echo_err(format_error(name, source, err))
        if row is not None:
            row["error"] = {"line": err.line, "column": err.column, "code": err.code,
                            "message": err.message}
        return False
    write_atomic(image_path, program.eeprom)
    wrote = [str(image_path)]
    if tok_path is not None:
        write_atomic(tok_path, program.packet_bytes)
        wrote.append(str(tok_path))
    used = sum(1 for f in program.flags if f & 3)
    count = len(program.packets)
    if row is not None:
        bits, nibs, bytes_, words = program.var_counts
        row.update(ok=True, module=MODULE_NAMES.get(program.module, "BS2"),
                   pbasic=program.language / 100, eeprom_bytes=used, packets=count,
                   ram_bits=bits + 4 * nibs + 8 * bytes_ + 16 * words,
                   debug=bool(program.debug), outputs=wrote)
        return True
    echo(f"{name}: {used} of 2048 EEPROM bytes used, {_plural(count, 'packet')} -> "
         + ", ".join(wrote))
    if show_map:
        echo(memory_map(program))
    return True
