"""Editor directives in comments: ``' {$STAMP BS2}``, ``' {$PBASIC 2.5}``, ``' {$PORT COM1}``.

They are read in a first pass over the raw text (tokens.md §5.1), before the source is split into
elements, because the language version changes how the rest is lexed. As in the editor,
every ``'`` starts a comment (strings are not recognised here), and the directive words are split
into small elements that are then checked $STAMP first, then $PORT, then $PBASIC.
"""

from __future__ import annotations

from dataclasses import dataclass

from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.symbols import MODULES

SUPPORTED_MODULES = {"BS2"}
_ETX = "\x03"
_SYMBOL_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz_0123456789")
_TO_ETX = {c: 3 for c in list(range(0, 9)) + list(range(10, 32))}
_DIRECTIVES = ("$STAMP", "$PORT", "$PBASIC")


@dataclass(frozen=True)
class Directives:
    module: int  # 2 = BS2
    lang250: bool
    port: int | None  # the number of COMn, if given


@dataclass(slots=True)
class _Item:
    kind: str  # 'dir', 'module', 'word', 'number', 'comma', 'close', 'file', 'end'
    value: object
    start: int
    length: int


def _is_file_char(ch: str) -> bool:
    return ch not in (_ETX, " ", "\t", ",", "}", '"') and ord(ch) >= 32


class _Scanner:
    def __init__(self, source: str) -> None:
        self.src = source.translate(_TO_ETX) + _ETX * 2
        self.n = len(source)
        self.items: list[_Item] = []
        self.i = 0

    def error(self, code: int, start: int) -> PBasicError:
        return PBasicError(code, start, self.i - start)

    def skip_to_end(self) -> None:
        """Move to just after the next line end."""
        k = self.src.find(_ETX, self.i)
        self.i = (k if k >= 0 else len(self.src)) + 1

    def run(self) -> list[_Item]:
        src = self.src
        while self.i < self.n:
            ch = src[self.i]
            self.i += 1
            if ch == "'":
                self.directive()
        return self.items

    def directive(self) -> None:
        src = self.src
        while self.i < self.n and src[self.i] in " \t":
            self.i += 1
        self.i += 1
        if src[self.i - 1] != "{":
            self.skip_to_end()
            return
        while self.i < self.n and src[self.i] in " \t":
            self.i += 1
        if src[self.i] != "$":
            self.i += 1
            self.skip_to_end()
            return
        count = 1
        while self.i <= self.n:
            start = self.i
            ch = src[self.i]
            self.i += 1
            if ch == _ETX:
                self.items.append(_Item("end", 0, start, 1))
                return
            if ch in " \t":
                continue
            if ch == ",":
                self.items.append(_Item("comma", 0, start, 1))
            elif ch == "}":
                self.items.append(_Item("close", 0, start, 1))
                self.skip_to_end()
                return
            elif ch == '"':
                self.quoted_file(start)
            elif ch == "$":
                name = self.symbol(start)
                count += 1
                if name not in _DIRECTIVES:
                    raise self.error(154, start)
                self.items.append(_Item("dir", name, start, self.i - start))
            elif ch.isdigit() and ch.isascii():
                self.items.append(_Item("number", self.number(start), start, self.i - start))
            elif ch in _SYMBOL_CHARS and count < 3:
                name = self.symbol(start)
                count += 1
                kind = "module" if name in MODULES else "word"
                self.items.append(_Item(kind, name, start, self.i - start))
            elif _is_file_char(ch) and count >= 3:
                while _is_file_char(src[self.i]):
                    self.i += 1
                self.items.append(_Item("file", src[start : self.i], start, self.i - start))
            else:
                raise PBasicError(103, start, 1)

    def symbol(self, start: int) -> str:
        count = 32
        while count > 0 and self.src[self.i] in _SYMBOL_CHARS:
            self.i += 1
            count -= 1
        if count == 0:
            raise self.error(106, start)
        return self.src[start : self.i].upper()

    def quoted_file(self, start: int) -> None:
        if self.src[self.i] == '"':
            self.i += 1
            raise self.error(101, start)
        while self.src[self.i] not in ('"', _ETX):
            self.i += 1
        if self.src[self.i] != '"':
            raise self.error(102, self.i)
        self.items.append(_Item("file", self.src[start + 1 : self.i], start, self.i - start))
        self.i += 1

    def number(self, start: int) -> int:
        """A decimal number that may hold a point: "2.5" reads as 250 (two fraction digits)."""
        src = self.src
        value = 0
        count = 17
        fraction = 0
        cur = src[start]
        while (cur.isdigit() or cur == ".") and value <= 0xFFFF and count > 0:
            if cur != ".":
                value = value * 10 + int(cur)
            if cur == "." or fraction:
                fraction += 1
            if fraction and value == 0:
                raise self.error(186, start)
            cur = src[self.i]
            self.i += 1
            count -= 1
        fraction = max(fraction, 1)
        while fraction < 3:
            value *= 10
            fraction += 1
        if value > 0xFFFF:
            raise self.error(109, start)
        self.i -= 1
        if count == 0:
            raise self.error(108, start)
        return value


def read_directives(source: str) -> Directives:
    """Find the $STAMP, $PBASIC and $PORT directives; error 156 if there is no $STAMP."""
    items = _Scanner(source).run()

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
    if module != MODULES["BS2"]:
        raise PBasicError(0, module_item.start, module_item.length,
                          text=f"target module {module_item.value} is not supported yet "
                               "(only BS2)")
    return Directives(module=module, lang250=bool(lang250), port=port)
