"""The symbol table: every BS2 built-in name, seeded per language version (tokens.md §6.5, §2.3).

A symbol is a ``(kind, value)`` pair. User declarations add CON, VAR, PIN and LABEL entries.
Names are stored in upper case because PBASIC is case-insensitive.
"""

from __future__ import annotations

from stampgen.pbasic import opcodes as oc

# symbol kinds
KEYWORD = 1  # value: the keyword's name ('GOTO', 'THEN', ...)
VAR = 2  # value: (size, address)
CON = 3  # value: 16-bit number (CON and DATA labels, built-in constants)
PIN = 4  # value: pin number 0..15 (PBASIC 2.5 PIN)
LABEL = 5  # value: code address (bit index)
UNARY = 6  # value: operator code (SQR ABS DCD NCD COS SIN)
BINARY = 7  # value: operator code (HYP ATN MIN MAX DIG REV)
LOGIC = 8  # value: operator code (AND OR XOR)
NOTWORD = 9  # NOT
MODIFIER = 10  # value: (size, k); k == -1 means "the highest unit" (HIGHBIT ...)
FORMATTER = 11  # value: ('NUM', word) or ('ASC'|'STR'|'REP'|'SKIP'|'WAITSTR'|'WAIT', 0)
SIZE = 12  # value: size (BIT NIB BYTE WORD)
MODULE = 13  # value: module number (BS2 = 2 ...); usable in CON and #IF expressions
DOLLAR = 14  # $STAMP / $PBASIC / $PORT: value is filled in from the directives
DEFINE = 15  # value: a #DEFINE'd number (PBASIC 2.5 conditional compilation)

Symbol = tuple[int, object]

_KEYWORDS_20 = (
    "CON DATA VAR FOR NEXT GOTO GOSUB RETURN IF BRANCH LOOKUP LOOKDOWN RANDOM READ WRITE PAUSE "
    "INPUT OUTPUT LOW HIGH TOGGLE REVERSE SEROUT SERIN PULSOUT PULSIN COUNT SHIFTOUT SHIFTIN "
    "RCTIME BUTTON PWM FREQOUT DTMFOUT XOUT DEBUG STOP NAP SLEEP END TO STEP THEN"
).split()
_KEYWORDS_25 = (
    "PIN DO EXIT LOOP UNTIL WHILE ELSE ELSEIF ENDIF SELECT CASE ENDSELECT ON DEBUGIN"
).split()

_CONSTANTS_20 = {
    "CLS": 0, "HOME": 1, "BELL": 7, "BKSP": 8, "TAB": 9, "CR": 13,
    "LSBFIRST": 0, "MSBFIRST": 1, "MSBPRE": 0, "LSBPRE": 1, "MSBPOST": 2, "LSBPOST": 3,
    "UNITON": 0x12, "UNITOFF": 0x1A, "UNITSOFF": 0x1C, "LIGHTSON": 0x14, "DIM": 0x1E,
    "BRIGHT": 0x16,
}
_CONSTANTS_25 = {
    "CRSRXY": 2, "CRSRLF": 3, "CRSRRT": 4, "CRSRUP": 5, "CRSRDN": 6, "LF": 10, "CLREOL": 11,
    "CLRDN": 12, "CRSRX": 14, "CRSRY": 15,
}
#: module-only words (modules.md §3: 1.30's Targets bits 0xFC and 0xF0); on other modules they
#: are ordinary identifiers
_KEYWORDS_BS2E = ("GET", "PUT", "RUN")
_KEYWORDS_BS2P = (
    "LCDIN LCDOUT LCDCMD I2CIN I2COUT POLLIN POLLOUT OWIN OWOUT IOTERM STORE POLLWAIT POLLRUN "
    "MAINIO AUXIO POLLMODE"
).split()
MODULES = {"BS2": 2, "BS2E": 3, "BS2SX": 4, "BS2P": 5, "BS2PE": 6}


def _variables() -> dict[str, Symbol]:
    """The fixed register names of the BS2's 16-word RAM (tokens.md §2.3)."""
    table: dict[str, Symbol] = {}
    for k, name in enumerate(("INS", "OUTS", "DIRS")):
        table[name] = (VAR, (oc.SIZE_WORD, k))
    for k in range(13):
        table[f"W{k}"] = (VAR, (oc.SIZE_WORD, 3 + k))
    for k, name in enumerate(("INL", "INH", "OUTL", "OUTH", "DIRL", "DIRH")):
        table[name] = (VAR, (oc.SIZE_BYTE, k))
    for k in range(26):
        table[f"B{k}"] = (VAR, (oc.SIZE_BYTE, 6 + k))
    for g, prefix in enumerate(("IN", "OUT", "DIR")):
        for k, letter in enumerate("ABCD"):
            table[f"{prefix}{letter}"] = (VAR, (oc.SIZE_NIB, 4 * g + k))
        for k in range(16):
            table[f"{prefix}{k}"] = (VAR, (oc.SIZE_BIT, 16 * g + k))
    return table


def _formatters() -> dict[str, Symbol]:
    """DEC/HEX/BIN with their I (indicated), S (signed) prefixes and digit counts, and the rest."""
    table: dict[str, Symbol] = {}
    for base, name, most in ((10, "DEC", 5), (16, "HEX", 4), (2, "BIN", 16)):
        # Parallax has no IDEC / ISDEC: the I (indicated, "$" or "%") prefix is for HEX and BIN
        for prefix in ("", "S") if base == 10 else ("", "S", "I", "IS"):
            signed = "S" in prefix
            indicated = "I" in prefix
            table[prefix + name] = (FORMATTER, ("NUM", oc.formatter_word(base, None, signed,
                                                                          indicated)))
            for digits in range(1, most + 1):
                table[f"{prefix}{name}{digits}"] = (
                    FORMATTER, ("NUM", oc.formatter_word(base, digits, signed, indicated)))
    table["NUM"] = (FORMATTER, ("INNUM", oc.FMT_NUM))
    table["SNUM"] = (FORMATTER, ("INNUM", oc.FMT_SNUM))
    for name in ("ASC", "STR", "REP", "SKIP", "WAITSTR", "WAIT"):
        table[name] = (FORMATTER, (name, 0))
    return table


def _modifiers() -> dict[str, Symbol]:
    table: dict[str, Symbol] = {}
    for k in range(16):
        table[f"BIT{k}"] = (MODIFIER, (oc.SIZE_BIT, k))
    for k in range(4):
        table[f"NIB{k}"] = (MODIFIER, (oc.SIZE_NIB, k))
    for k in range(2):
        table[f"BYTE{k}"] = (MODIFIER, (oc.SIZE_BYTE, k))
    for size, unit in ((oc.SIZE_BIT, "BIT"), (oc.SIZE_NIB, "NIB"), (oc.SIZE_BYTE, "BYTE")):
        table[f"LOW{unit}"] = (MODIFIER, (size, 0))
        table[f"HIGH{unit}"] = (MODIFIER, (size, -1))
    return table


def _build(lang250: bool) -> dict[str, Symbol]:
    table: dict[str, Symbol] = {}
    for name in _KEYWORDS_20 + (_KEYWORDS_25 if lang250 else []):
        table[name] = (KEYWORD, name)
    for name, code in (("SQR", oc.SQR), ("ABS", oc.ABS), ("DCD", oc.DCD), ("NCD", oc.NCD),
                       ("COS", oc.COS), ("SIN", oc.SIN)):
        table[name] = (UNARY, code)
    for name, code in (("HYP", oc.HYP), ("ATN", oc.ATN), ("MIN", oc.MIN), ("MAX", oc.MAX),
                       ("DIG", oc.DIG), ("REV", oc.REV)):
        table[name] = (BINARY, code)
    for name, code in (("AND", oc.AND), ("OR", oc.OR), ("XOR", oc.XOR)):
        table[name] = (LOGIC, code)
    table["NOT"] = (NOTWORD, oc.NOT)
    for size, name in enumerate(oc.SIZE_NAMES):
        table[name] = (SIZE, size)
    table.update(_variables())
    table.update(_modifiers())
    table.update(_formatters())
    for name, value in _CONSTANTS_20.items():
        table[name] = (CON, value)
    if lang250:
        for name, value in _CONSTANTS_25.items():
            table[name] = (CON, value)
    for name, value in MODULES.items():
        table[name] = (MODULE, value)
    return table


def _module_words(module: int) -> dict[str, Symbol]:
    """The words 1.30's AdjustSymbols adds for *module* (GET PUT RUN from the BS2e on; the rest,
    and the SPSTR input formatter, on the BS2p and BS2pe)."""
    table: dict[str, Symbol] = {}
    if module >= MODULES["BS2E"]:
        table.update((name, (KEYWORD, name)) for name in _KEYWORDS_BS2E)
    if module >= MODULES["BS2P"]:
        table.update((name, (KEYWORD, name)) for name in _KEYWORDS_BS2P)
        table["SPSTR"] = (FORMATTER, ("SPSTR", 0))
    return table


_BUILTINS = {False: _build(False), True: _build(True)}


# Parallax's symbol table holds 1024 names, its own built-ins included (error 128 when full):
# 363 common ones, plus 33 more for PBASIC 2.5 on a BS2.
SYMBOL_TABLE_SIZE = 1024
BUILTIN_COUNT = {False: 363, True: 396}


def builtin_symbols(lang250: bool, module: int = 2) -> dict[str, Symbol]:
    """A fresh copy of the built-in table for PBASIC 2.5 (True) or 2.0 (False) on *module*."""
    table = dict(_BUILTINS[lang250])
    table.update(_module_words(module))
    return table


def builtin_count(lang250: bool, module: int) -> int:
    """How many of the 1024 symbol-table entries 1.30's built-ins take on *module*."""
    return BUILTIN_COUNT[lang250] + len(_module_words(module))
