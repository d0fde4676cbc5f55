"""Source text -> elements (tokens.md §5): numbers, symbols, operators, punctuation and line ends.

Every element keeps its source offset and length, because Parallax reports errors by pointing at
elements, and `DEBUG ? expr` copies the expression's source text into the image.
"""

from __future__ import annotations

from dataclasses import dataclass

from stampgen.pbasic.errors import PBasicError

# element kinds
END = 0  # value: END_HARD (line end) | END_SOFT (':'); folded ends keep both bits
END_SOFT = 1
END_HARD = 2
CONST = 1  # value: the 16-bit number (characters of strings too)
SYMBOL = 2  # value: the name in upper case
OPERATOR = 3  # value: the operator's canonical spelling ('<=' for '=<' too)
PUNCT = 4  # value: one of . , ? \ @ ( ) [ ]
DIRECTIVE = 5  # value: '#IF', '#DEFINE', ... (PBASIC 2.5 conditional compilation)


@dataclass(slots=True)
class Element:
    """One source element: its kind, value and where it came from."""

    kind: int
    value: object
    start: int
    length: int

    def __repr__(self) -> str:  # compact, for debugging
        kind = ("END", "CONST", "SYM", "OP", "PUNCT", "DIR")[self.kind]
        return f"<{kind} {self.value!r}@{self.start}>"


# two-character operators; blanks between the two characters are allowed (tokens.md §5)
_PAIRS = {
    "<=": "<=", "=<": "<=", ">=": ">=", "=>": ">=", "<>": "<>", "><": "<>",
    "<<": "<<", ">>": ">>", "*/": "*/", "**": "**", "//": "//",
}
_SINGLE_OPS = frozenset("+-*/&|^~=<>")
_PUNCT = frozenset(".,?\\@()[]")
_DIRECTIVES = frozenset(
    ("DEFINE", "ERROR", "IF", "THEN", "ELSE", "ENDIF", "SELECT", "CASE", "ENDSELECT")
)
_DOLLAR_SYMBOLS = ("STAMP", "PBASIC", "PORT")
_SYMBOL_START = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz_")
_SYMBOL_CHARS = _SYMBOL_START | frozenset("0123456789")
_DIGITS = frozenset("0123456789")
_HEX = frozenset("0123456789ABCDEFabcdef")
_BIN = frozenset("01")


def _is_line_end(ch: str) -> bool:
    """Characters 0-8 and 10-31 (CR and LF among them) end a line; TAB (9) is a blank."""
    o = ord(ch)
    return o < 32 and o != 9


def _char_value(ch: str) -> int:
    """A string character's constant: bytes >= 0x80 are sign-extended, as tokenizer 1.30 does."""
    o = ord(ch) & 0xFF
    return o | 0xFF00 if o >= 0x80 else o


def elementize(source: str, lang250: bool) -> list[Element]:
    """Split *source* into elements; raise PBasicError 101-109/154 for bad characters or numbers."""
    out: list[Element] = []
    append = out.append
    n = len(source)
    i = 0
    after_comma = False  # 2.5: a ',' hides the line end that follows it
    while i < n:
        ch = source[i]
        if ch == " " or ch == "\t":
            i += 1
            continue
        if ch == "'":
            # a comment runs to the line end; that end element is reported at the quote
            comment = i
            while i < n and not _is_line_end(source[i]):
                i += 1
            if not (lang250 and after_comma):
                _add_end(out, True, comment)
            i += 1
            continue
        if _is_line_end(ch):
            if not (lang250 and after_comma):
                _add_end(out, True, i)
            i += 1
            continue
        after_comma = False
        if ch == ":":
            _add_end(out, False, i)
            i += 1
        elif ch in _SYMBOL_START:
            j = i + 1
            while j < n and source[j] in _SYMBOL_CHARS:
                j += 1
            if j - i > 32:
                raise PBasicError(106, i, 33)
            append(Element(SYMBOL, source[i:j].upper(), i, j - i))
            i = j
        elif ch in _DIGITS:
            i = _number(source, i, i, _DIGITS, 10, out)
        elif ch == "$":
            if lang250:
                j = i + 1
                while j < n and source[j] in _SYMBOL_CHARS:
                    j += 1
                word = source[i + 1 : j].upper()
                if word in _DOLLAR_SYMBOLS:
                    append(Element(SYMBOL, "$" + word, i, j - i))
                    i = j
                    continue
            i = _number(source, i, i + 1, _HEX, 16, out)
        elif ch == "%":
            i = _number(source, i, i + 1, _BIN, 2, out)
        elif ch == '"':
            i = _string(source, i, out)
        elif ch == "#":
            if not lang250:
                raise PBasicError(103, i, 1)
            j = i + 1
            while j < n and source[j] in _SYMBOL_CHARS:
                j += 1
            word = source[i + 1 : j].upper()
            if word not in _DIRECTIVES:
                raise PBasicError(154, i, j - i if j > i + 1 else 1)
            append(Element(DIRECTIVE, "#" + word, i, j - i))
            i = j
        elif ch in _SINGLE_OPS:
            j = i + 1
            while j < n and (source[j] == " " or source[j] == "\t"):
                j += 1
            pair = _PAIRS.get(ch + source[j]) if j < n else None
            if pair is not None:
                append(Element(OPERATOR, pair, i, j + 1 - i))
                i = j + 1
            else:
                append(Element(OPERATOR, ch, i, 1))
                i += 1
        elif ch in _PUNCT:
            append(Element(PUNCT, ch, i, 1))
            i += 1
            if ch == ",":
                after_comma = True
        else:
            raise PBasicError(103, i, 1)
    _add_end(out, True, n)
    return out


def _add_end(out: list[Element], hard: bool, pos: int) -> None:
    """Append an end element; ends in a row fold into one and leading ends are dropped."""
    if not out:
        return
    last = out[-1]
    bit = END_HARD if hard else END_SOFT
    if last.kind == END:
        last.value = int(last.value) | bit  # type: ignore[call-overload]
        return
    out.append(Element(END, bit, pos, 1))


def _number(source: str, start: int, i: int, digits: frozenset[str], base: int,
            out: list[Element]) -> int:
    """Scan a decimal, $hex or %binary number starting at *i*; return the index after it."""
    n = len(source)
    j = i
    while j < n and source[j] in digits:
        j += 1
    if j == i:
        raise PBasicError(104 if base == 16 else 105, i, 1)
    value = int(source[i:j], base)
    if value > 0xFFFF:
        raise PBasicError(109, start, j - start + 1)
    if j - i > 16:
        raise PBasicError(108, start, j - start + 1)
    out.append(Element(CONST, value, start, j - start))
    return j


def _string(source: str, i: int, out: list[Element]) -> int:
    """Scan "text": one constant per character, with commas between them."""
    n = len(source)
    j = i + 1
    while j < n and source[j] != '"' and not _is_line_end(source[j]):
        j += 1
    if j >= n or source[j] != '"':
        raise PBasicError(102, i, j - i + 1 if j < n else j - i)
    if j == i + 1:
        raise PBasicError(101, i, 2)
    for k in range(i + 1, j):
        if k > i + 1:
            out.append(Element(PUNCT, ",", k, 1))
        out.append(Element(CONST, _char_value(source[k]), k, 1))
    return j + 1
