"""Source text -> elements (tokens.md §5): numbers, symbols, operators, punctuation and line ends.

Every element keeps its source offset and length, because Parallax reports errors by pointing at
elements, and `DEBUG ? expr` copies the expression's source text into the image.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from stampgen.pbasic.errors import PBasicError

# element kinds
END = 0  # value: END_HARD (line end, comment) or END_SOFT (':')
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


MAX_ELEMENTS = 10240  # Parallax's element list (error 107 "Too many elements")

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
_SYMBOL_TAIL = re.compile(r"[A-Za-z0-9_]{0,32}")
MAX_SYMBOL = 32
MAX_DIGITS = 16
_DIGITS = frozenset("0123456789")
_HEX = frozenset("0123456789ABCDEFabcdef")
_BIN = frozenset("01")


#: characters 0-8 and 10-31 (CR and LF among them) end a line (TAB, 9, is a blank): all
#: become ETX (3) before scanning
_TO_ETX = {c: 3 for c in list(range(0, 9)) + list(range(10, 32))}


def char_value(ch: str) -> int:
    """A string character's constant: bytes >= 0x80 are sign-extended, as tokenizer 1.30 does."""
    o = ord(ch) & 0xFF
    return o | 0xFF00 if o >= 0x80 else o


def elementize(source: str, lang250: bool) -> list[Element]:
    """Split *source* into elements; raise PBasicError 101-109/154 for bad characters or numbers.

    As in Parallax's editor, an end is not entered right after another end (nor, in 2.5,
    after a comma), but a ':' always enters a soft end; a comment's end is reported at its quote.
    """
    lex = _Lexer(source, lang250)
    lex.run()
    return lex.out


class _Lexer:
    """State of one elementize pass (kept in an object so the helpers stay small)."""

    __slots__ = ("src", "norm", "n", "lang250", "out", "i", "start", "end_entered")

    def __init__(self, source: str, lang250: bool) -> None:
        self.src = source
        self.n = len(source)
        # line-end characters become ETX, as in Parallax's first step; ETX also pads the end
        self.norm = source.translate(_TO_ETX) + "\x03\x03"
        self.lang250 = lang250
        self.out: list[Element] = []
        self.i = 0  # next character
        self.start = 0  # start of the current element
        self.end_entered = True  # no end element right after another one

    def char(self, k: int) -> str:
        """Character *k*; line-end characters and the end of the text read as ETX."""
        return self.norm[k] if k < self.n else "\x03"

    def enter(self, kind: int, value: object) -> None:
        if len(self.out) == MAX_ELEMENTS:
            raise self.error(107)
        self.out.append(Element(kind, value, self.start, self.i - self.start))
        self.end_entered = False

    def enter_end(self, value: int) -> None:
        if self.end_entered:
            return
        if len(self.out) == MAX_ELEMENTS:
            raise self.error(107)
        self.out.append(Element(END, value, self.start, self.i - self.start))
        self.end_entered = True

    def error(self, code: int, extra: int = 0) -> PBasicError:
        return PBasicError(code, self.start, self.i - self.start + extra)

    def run(self) -> None:
        src = self.src
        norm = self.norm
        n = self.n
        while self.i < n:
            self.start = self.i
            ch = norm[self.i]
            self.i += 1
            if ch == "\x03":
                self.enter_end(END_HARD)
            elif ch == " " or ch == "\t":
                continue
            elif ch == ",":
                self.enter(PUNCT, ",")
                self.end_entered = self.lang250  # 2.5: a list may go on on the next line
            elif ch == ":":
                self.end_entered = False
                self.enter_end(END_SOFT)
            elif ch == "'":
                self.enter_end(END_HARD)
                self.i = norm.index("\x03", self.i) + 1
            elif ch == '"':
                self.string()
            elif ch == "%":
                self.number(2)
            elif ch == "$":
                word_end = self.symbol_end()
                name = src[self.start : word_end].upper()
                if self.lang250 and name[1:] in _DOLLAR_SYMBOLS:
                    self.i = word_end
                    self.enter(SYMBOL, name)
                else:
                    self.i = self.start + 1
                    self.number(16)
            elif ch in _DIGITS:
                self.number(10)
            elif ch == "#":
                if not self.lang250:
                    raise self.error(103)
                self.i = self.symbol_end()
                word = src[self.start + 1 : self.i].upper()
                if word not in _DIRECTIVES:
                    raise self.error(154)
                self.enter(DIRECTIVE, "#" + word)
            elif ch in _SYMBOL_START:
                self.i = self.symbol_end()
                self.enter(SYMBOL, src[self.start : self.i].upper())
            else:
                self.operator(ch)
        if self.end_entered and self.out and self.out[-1].kind != END:
            # the text ended right after a comma (2.5): the end goes just past it
            last = self.out[-1]
            self.start = last.start + last.length + 1
            self.i = self.start + 1
            self.end_entered = False
        self.enter_end(END_HARD)

    def symbol_end(self) -> int:
        """Index after the symbol that starts at self.start (tokens.md §5: at most 32 chars).

        A 33rd character is error 106, marking the 33 characters.
        """
        first = self.start + 1
        stop = _SYMBOL_TAIL.match(self.norm, first).end()  # at most 32 more characters
        if stop - first == MAX_SYMBOL:  # the first character and 32 more: one too many
            self.i = stop
            raise self.error(106)
        return stop

    def number(self, base: int) -> None:
        """A number: decimal at self.start, or hex/binary after its $ / % (self.i).

        At most 16 digits and 16 bits (tokens.md §5). Overflow is noticed digit by digit, and
        its error marks the digits read plus the character after them (109 beats 108); a 17th
        digit is error 108.
        """
        digits = _DIGITS if base == 10 else _HEX if base == 16 else _BIN
        first = self.start if base == 10 else self.i
        if self.char(first).upper() not in digits:  # a lone $ or %: mark what follows it
            self.start, self.i = first, first + 1
            raise self.error(104 if base == 16 else 105)
        value = 0
        k = first
        while True:
            value = value * base + int(self.char(k), 16)
            k += 1
            if value > 0xFFFF:
                self.i = k + 1
                raise self.error(109)
            if k - first == MAX_DIGITS + 1:
                self.i = k
                raise self.error(108)
            if self.char(k).upper() not in digits:
                break
        self.i = k
        self.enter(CONST, value)

    def string(self) -> None:
        """"text": one constant per character with a comma element between characters.

        The first character's element starts at the opening quote; every later character and
        the comma before it both sit at that character. An unclosed string is error 102 at the
        line end, an empty one 101.
        """
        k = self.i  # first character
        if self.char(k) == '"':
            raise self.error(101, 1)
        while True:
            if self.char(k) == "\x03":
                self.i = k
                raise self.error(102)
            self.i = k + 1
            self.enter(CONST, char_value(self.src[k]))
            k += 1
            if self.char(k) == '"':
                break
            self.start, self.i = k, k + 1
            self.enter(PUNCT, ",")
        self.i = k + 1

    def operator(self, ch: str) -> None:
        """One- or two-character operators and punctuation; blanks may sit inside a pair."""
        j = self.i
        while j < self.n and self.src[j] in " \t":
            j += 1
        pair = _PAIRS.get(ch + self.char(j))
        if pair is not None:
            self.i = j + 1
            self.enter(OPERATOR, pair)
            return
        if ch in _SINGLE_OPS:
            self.enter(OPERATOR, ch)
        elif ch in _PUNCT:
            self.enter(PUNCT, ch)
        else:
            raise self.error(103)


