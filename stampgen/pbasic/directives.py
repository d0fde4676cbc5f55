"""Editor directives in comments: ``' {$STAMP BS2}``, ``' {$PBASIC 2.5}``, ``' {$PORT COM1}``.

They are read in a first pass over the raw text (tokens.md §5.1), before the source is split into
elements, because the language version changes how the rest is lexed: :func:`_scan` splits the
directive comments into items, then :func:`read_directives` checks $STAMP first, then $PORT,
then $PBASIC.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.lexer import MAX_ELEMENTS
from stampgen.pbasic.symbols import MODULES

_ETX = "\x03"
_SYMBOL_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz_0123456789")
_TO_ETX = {c: 3 for c in list(range(0, 9)) + list(range(10, 32))}
_DIRECTIVES = ("$STAMP", "$PORT", "$PBASIC")


@dataclass(frozen=True)
class Directives:
    module: int  # 2 = BS2, 3 = BS2e, 4 = BS2sx, 5 = BS2p, 6 = BS2pe
    lang250: bool
    port: int | None  # the number of COMn, if given


@dataclass(slots=True)
class _Item:
    kind: str  # 'dir', 'module', 'word', 'number', 'comma', 'close', 'file', 'end'
    value: object
    start: int
    length: int


# The only characters 1.30 takes inside an editor directive (F5); any other one is error 103,
# or 102 inside a quoted file name, which may also hold blanks, commas and braces (not tabs).
_DIRECTIVE_CHARS = frozenset(
    "!#$%&'()+-./0123456789:;=@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_`abcdefghijklmnopqrstuvwxyz~"
)
_QUOTED_CHARS = _DIRECTIVE_CHARS | frozenset(" ,{}")


def _is_file_char(ch: str) -> bool:
    return ch in _DIRECTIVE_CHARS


_NAME_TAIL = re.compile(r"[A-Za-z0-9_]{0,32}")


def _scan(source: str) -> list[_Item]:
    """The items of every directive comment, in source order.

    Every ``'`` starts a comment here (strings are not recognised). A comment is a directive
    when its first non-blank character is ``{`` followed, after blanks, by ``$``. A comment that
    is not a directive is skipped up to the next line end *after* the character that told it
    apart, so a bare ``'`` at the end of a line also hides the next line, as in the editor.
    """
    text = source.translate(_TO_ETX) + _ETX * 2
    n = len(source)
    items: list[_Item] = []
    count = [0]  # the elements 1.30 enters (error 107)
    pos = text.find("'", 0, n)
    while pos >= 0:
        first = len(items)
        try:
            pos = _scan_comment(text, n, pos + 1, items)
        except PBasicError:
            _count_elements(count, items[first:])  # a 107 earlier in the comment wins
            raise
        _count_elements(count, items[first:])
        if len(items) > first and items[-1].kind == "close":
            _count_elements(count, [_end_after_close(text, n, items[-1].start, pos)])
        pos = text.find("'", pos, n) if pos < n else -1
    return items


def _end_after_close(text: str, n: int, close: int, resume: int) -> _Item:
    """The line end 1.30 enters after a directive closed by '}' (F6), where it reports it when
    it is the element too many: at the next comment's quote, else at the source's last
    character, else (nothing after the directive's line) at the '}' with length 2."""
    quote = text.find("'", resume, n) if resume < n else -1
    if quote >= 0:
        return _Item("end", 0, quote, 1)
    return _Item("end", 0, n - 1, 1) if resume < n else _Item("end", 0, close, 2)


def _count_elements(count: list[int], new: list[_Item]) -> None:
    """Directive comments share 1.30's element list: error 107 at the 10,241st element (F6)."""
    for item in new:
        if count[0] == MAX_ELEMENTS:
            raise PBasicError(107, item.start, item.length)
        count[0] += 1


def _after_blanks(text: str, n: int, i: int) -> int:
    while i < n and text[i] in " \t":
        i += 1
    return i


def _next_line(text: str, i: int) -> int:
    """The position after the first line end at or after *i*."""
    k = text.find(_ETX, i)
    return (k if k >= 0 else len(text)) + 1


def _scan_comment(text: str, n: int, i: int, items: list[_Item]) -> int:
    """Items of the comment whose text starts at *i*; returns where scanning goes on.

    Inside a directive the first two words are names (the ``$NAME`` and its argument, such as
    ``BS2`` or ``COM1``); everything after them that is not a number, comma or quote is a file
    name (the multi-slot modules list project files).
    """
    i = _after_blanks(text, n, i)
    if text[i] != "{":
        return _next_line(text, i + 1)
    i = _after_blanks(text, n, i + 1)
    if text[i] != "$":
        return _next_line(text, i + 1)
    names = 0
    while True:
        start = i
        ch = text[i]
        i += 1
        if ch == _ETX:
            items.append(_Item("end", 0, start, 1))
            return i
        if ch in " \t":
            continue
        if ch == ",":
            items.append(_Item("comma", 0, start, 1))
        elif ch == "}":
            items.append(_Item("close", 0, start, 1))
            return _next_line(text, i)
        elif ch == '"':
            i = _quoted_file(text, i, items)
        elif ch == "$" or (ch in _SYMBOL_CHARS and not ch.isdigit() and names < 2):
            i = _name_end(text, start)
            name = text[start:i].upper()
            names += 1
            if ch == "$":
                if name not in _DIRECTIVES:
                    raise PBasicError(154, start, i - start)
                kind = "dir"
            else:
                kind = "module" if name in MODULES else "word"
            items.append(_Item(kind, name, start, i - start))
        elif "0" <= ch <= "9":
            value, i = _version_number(text, start)
            items.append(_Item("number", value, start, i - start))
        elif _is_file_char(ch) and names >= 2:
            while _is_file_char(text[i]):
                i += 1
            items.append(_Item("file", text[start:i], start, i - start))
        else:
            raise PBasicError(103, start, 1)


def _name_end(text: str, start: int) -> int:
    """End of the name whose first character is at *start*; a 33rd character is error 106."""
    end = _NAME_TAIL.match(text, start + 1).end()  # type: ignore[union-attr]
    if end - (start + 1) == 32:
        raise PBasicError(106, start, end - start)
    return end


def _quoted_file(text: str, first: int, items: list[_Item]) -> int:
    """A quoted file name whose text starts at *first*; returns the position after its quote."""
    if text[first] == '"':
        raise PBasicError(101, first, 1)
    close = first
    while text[close] in _QUOTED_CHARS:
        close += 1
    if text[close] != '"':  # the line ends, or a character 1.30 does not take
        raise PBasicError(102, first, close - first)
    items.append(_Item("file", text[first:close], first, close - first))
    return close + 1


def _version_number(text: str, start: int) -> tuple[int, int]:
    """A decimal number that may hold a point, in hundredths: "2.5" and "2.50" read as 250.

    As for program numbers, at most 16 characters and 16 bits; a point after a zero integer
    part is error 186. Returns the value and the position after the number.
    """
    value = fraction = consumed = 0
    k = start
    while consumed < 17 and value <= 0xFFFF and ("0" <= text[k] <= "9" or text[k] == "."):
        ch = text[k]
        k += 1
        consumed += 1
        if ch != ".":
            value = value * 10 + int(ch)
        if ch == "." or fraction:
            fraction += 1
        if fraction and value == 0:
            raise PBasicError(186, start, k - start)
    if fraction < 3:
        value *= 10 ** (3 - max(fraction, 1))
    if value > 0xFFFF:
        raise PBasicError(109, start, k + 1 - start)  # the digits and the character after
    if consumed == 17:
        raise PBasicError(108, start, k - start)
    return value, k


def read_directives(source: str) -> Directives:
    """Find the $STAMP, $PBASIC and $PORT directives; error 156 if there is no $STAMP."""
    items = _scan(source)

    def after(k: int) -> _Item:
        return items[k + 1] if k + 1 < len(items) else _Item("end", 0, len(source), 0)

    def fail(code: int, item: _Item) -> PBasicError:
        return PBasicError(code, item.start, item.length)

    module: int | None = None
    module_item: _Item | None = None
    for k, item in enumerate(items):
        if item.kind == "dir" and item.value == "$STAMP":
            if module is not None:
                raise fail(155, item)
            target = after(k)
            if target.kind != "module":
                raise fail(204, target)
            module = MODULES[str(target.value)]
            module_item = target
            j = k + 2
            if target.value != "BS2":
                files = 0
                while after(j - 1).kind == "comma":
                    if files > 6:
                        raise fail(203, after(j - 1))
                    if after(j).kind != "file":
                        raise fail(153, after(j))
                    files += 1
                    j += 2
            if after(j - 1).kind != "close":
                raise fail(201, after(j - 1))
    port: int | None = None
    for k, item in enumerate(items):
        if item.kind == "dir" and item.value == "$PORT":
            if port is not None:
                raise fail(155, item)
            name = after(k)
            text = str(name.value)
            if not (name.kind == "word" and len(text) >= 4 and text.startswith("COM")
                    and text[3:].isdigit()):
                raise fail(208, name)
            port = int(text[3:6])
            if after(k + 1).kind != "close":
                raise fail(201, after(k + 1))
    lang250: bool | None = None
    for k, item in enumerate(items):
        if item.kind == "dir" and item.value == "$PBASIC":
            if lang250 is not None:
                raise fail(155, item)
            version = after(k)
            if version.kind != "number":
                raise fail(112, version)
            if version.value not in (200, 250):
                raise fail(187, version)
            lang250 = version.value == 250
            if after(k + 1).kind != "close":
                raise fail(201, after(k + 1))
    if module is None or module_item is None:
        raise PBasicError(156, 0, 0)
    return Directives(module=module, lang250=bool(lang250), port=port)
