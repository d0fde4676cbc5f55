"""The element cursor every compiler pass reads with (tokens.md §6.1).

All passes walk the same element list. A pass that has dealt with an element *drops* it (a
declaration line, a directive, a section left out by conditional compilation), and the later
passes read past dropped elements as if they were not there. Errors point at the last element
read, which is where Parallax's tokenizer reports most of them (tokens.md §7.1).
"""

from __future__ import annotations

from stampgen.pbasic import symbols as sy
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.lexer import END, END_SOFT, SYMBOL, Element


class ElementCursor:
    """Reading position, dropped elements and the symbol table, shared by all passes."""

    elements: list[Element]  # the lexer's elements, padded with line ends at the end
    end: int  # number of real elements
    cancelled: bytearray  # 1 for a dropped element
    pos: int  # next element to read
    last: Element  # the element read last (error position)
    symbols: dict[str, sy.Symbol]
    builtin_len: int  # how many of the symbols are built-ins
    module: int  # 2 = BS2 ... 6 = BS2pe
    lang250: bool

    def get(self) -> Element:
        """Read the next element that is not dropped."""
        cancelled = self.cancelled
        pos = self.pos
        while cancelled[pos]:
            pos += 1
        e = self.elements[pos]
        self.pos = pos + 1
        self.last = e
        return e

    def unget(self) -> None:
        self.pos -= 1

    def peek(self) -> Element:
        """The next element that is not dropped, without reading it."""
        pos = self.pos
        while self.cancelled[pos]:
            pos += 1
        return self.elements[pos]

    def more(self) -> bool:
        """True while an element that is not dropped is left."""
        p = self.pos
        while p < self.end and self.cancelled[p]:
            p += 1
        return p < self.end

    def cancel(self, first: int, last: int) -> None:
        """Drop elements first..last for every later pass."""
        stop = min(last + 1, len(self.cancelled))
        if stop > first:
            self.cancelled[first:stop] = b"\x01" * (stop - first)

    def fail(self, code: int) -> PBasicError:
        """Error *code* at the last element read."""
        return PBasicError(code, self.last.start, self.last.length)

    def lookup(self, e: Element) -> sy.Symbol | None:
        """The symbol an element names, or None if it is an undefined symbol."""
        return self.symbols.get(e.value)  # type: ignore[arg-type]

    def keyword(self, e: Element) -> str | None:
        """The keyword an element is, if it is one."""
        if e.kind != SYMBOL:
            return None
        sym = self.symbols.get(e.value)  # type: ignore[arg-type]
        return str(sym[1]) if sym is not None and sym[0] == sy.KEYWORD else None

    def get_end(self) -> bool:
        """The statement must end here (129); True for a soft end (':')."""
        e = self.get()
        if e.kind != END:
            raise self.fail(129)
        return e.value == END_SOFT

    def check_symbol_room(self) -> None:
        """Error 128 when Parallax's 1024-name symbol table (built-ins included) is full."""
        user = len(self.symbols) - self.builtin_len
        if user + sy.builtin_count(self.lang250, self.module) >= sy.SYMBOL_TABLE_SIZE:
            raise self.fail(128)
