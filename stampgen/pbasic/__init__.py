"""PBASIC tokenizer for the BASIC Stamp 2, byte-identical to Parallax's tokenizer 1.30.

>>> from stampgen.pbasic import tokenize
>>> prog = tokenize("' {$STAMP BS2}\\nDEBUG \\"HI\\", CR\\nSTOP\\n")
>>> prog.packets[0].hex(" ")
'ff 00 00 00 00 30 a0 c7 92 66 48 13 84 4c 35 07 c0 4b'
"""

from __future__ import annotations

from stampgen.pbasic import symbols as sy
from stampgen.pbasic.compiler import Compiler
from stampgen.pbasic.directives import read_directives
from stampgen.pbasic.errors import ERROR_TEXTS, PBasicError
from stampgen.pbasic.lexer import elementize
from stampgen.pbasic.program import FLAG_PROGRAM, Program, make_packets

__all__ = ["ERROR_TEXTS", "PBasicError", "Program", "tokenize"]


def tokenize(source: str) -> Program:
    """Compile PBASIC *source* to a BS2 EEPROM image; raise PBasicError if it does not compile."""
    try:
        return _tokenize(source)
    except PBasicError as exc:
        raise exc.locate(source) from None
    except RecursionError:  # pragma: no cover - defensive: absurdly deep input
        raise PBasicError(144, 0, 0).locate(source) from None


def _tokenize(source: str) -> Program:
    directives = read_directives(source)
    lang250 = directives.lang250
    elements = elementize(source, lang250)
    symbols = sy.builtin_symbols(lang250, directives.module)
    symbols["$STAMP"] = (sy.DOLLAR, directives.module)
    symbols["$PBASIC"] = (sy.DOLLAR, 250 if lang250 else 200)
    symbols["$PORT"] = (sy.DOLLAR, 0xFFFF if directives.port is None else directives.port)
    if not elements:
        raise PBasicError(157, 0, 0)
    comp = Compiler(source, elements, lang250, symbols, directives.module)
    comp.compile()
    image = comp.eeprom
    flags = comp.flags
    stream = bytearray(2048)
    used = comp.bits.to_eeprom(stream)
    image[2048 - used :] = stream[2048 - used :]
    for addr in range(2048 - used, 2048):
        flags[addr] = FLAG_PROGRAM
    packets = make_packets(bytes(image), flags)
    if not packets:
        raise PBasicError(157, 0, 0)
    return Program(
        eeprom=bytes(image),
        flags=bytes(flags),
        var_counts=comp.var_counts,
        debug=comp.debug,
        module=directives.module,
        language=250 if lang250 else 200,
        program_bytes=used,
        packets=packets,
    )
