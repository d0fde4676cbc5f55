"""Declaration passes (tokens.md §6): CON, PIN, DATA and VAR, in Parallax's order.

Declarations are resolved before any statement is compiled, so a statement may use a name that is
declared further down. In the *try* passes an unresolved name stands in as 1 and the line is left
for the final pass; in a final pass it is error 110.
"""

from __future__ import annotations

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.bitstream import EEPROM_SIZE
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.lexer import CONST, END, OPERATOR, PUNCT, SYMBOL, Element
from stampgen.pbasic.program import FLAG_DATA, FLAG_UNDEFINED_DATA

_CON_OPS = frozenset(("<<", ">>", "&", "|", "^", "+", "-", "*", "/"))
MAX_VAR_BITS = 208  # 26 bytes of user RAM


class _Unresolved(Exception):
    """A name in a constant expression is not defined yet (try passes only)."""


class DeclarationMixin:
    """CON/PIN/DATA/VAR handling; mixed into the compiler (shares its cursor and symbols)."""

    elements: list[Element]
    pos: int
    symbols: dict[str, sy.Symbol]
    lang250: bool
    eeprom: bytearray
    flags: bytearray
    var_counts: list[int]

    def get(self) -> Element:  # pragma: no cover - the compiler defines it
        raise NotImplementedError

    def unget(self) -> None:  # pragma: no cover
        raise NotImplementedError

    def peek(self) -> Element:  # pragma: no cover
        raise NotImplementedError

    def end_of_statement(self) -> bool:  # pragma: no cover
        raise NotImplementedError

    def lookup(self, e: Element) -> sy.Symbol | None:  # pragma: no cover
        raise NotImplementedError

    # ---- finding declaration lines ------------------------------------------------------------
    def find_declarations(self) -> dict[str, list[int]]:
        """Element index of the first element of every CON/PIN/VAR/DATA statement, by kind."""
        found: dict[str, list[int]] = {"CON": [], "PIN": [], "VAR": [], "DATA": []}
        els = self.elements
        start = 0
        last = len(els) - 1
        while start < last:
            kind = self.declaration_kind(start)
            if kind:
                found[kind].append(start)
            while start < last and els[start].kind != END:
                start += 1
            start += 1
        return found

    def declaration_kind(self, i: int) -> str | None:
        """'CON', 'PIN', 'VAR' or 'DATA' if the statement at element *i* is a declaration."""
        els = self.elements
        first = els[i]
        if first.kind == SYMBOL and self._keyword(first) == "DATA":
            return "DATA"
        second = els[i + 1] if i + 1 < len(els) else first
        if second.kind == SYMBOL:
            kw = self._keyword(second)
            if kw in ("CON", "VAR", "DATA") or (kw == "PIN" and self.lang250):
                return kw
        return None

    def _keyword(self, e: Element) -> str | None:
        sym = self.symbols.get(e.value)  # type: ignore[arg-type]
        if sym is not None and sym[0] == sy.KEYWORD:
            return str(sym[1])
        return None

    def _check_new_name(self, e: Element) -> None:
        """A name being declared must be a symbol that is not defined yet (else 123)."""
        if e.kind != SYMBOL or e.value in self.symbols:
            raise PBasicError(123, e.start, e.length)

    # ---- constant expressions (tokens.md §6.2) --------------------------------------------------
    def constant(self, final: bool) -> int:
        """Evaluate a CON-style expression: left to right, no parentheses, 16-bit."""
        value = 0
        op = None
        unresolved = False
        while True:
            e = self.get()
            negate = False
            while e.kind == OPERATOR and e.value == "-":
                negate = not negate
                e = self.get()
            if e.kind == CONST:
                v = int(e.value)  # type: ignore[call-overload]
            elif e.kind == SYMBOL:
                sym = self.symbols.get(e.value)  # type: ignore[arg-type]
                if sym is None:
                    if final:
                        raise PBasicError(110, e.start, e.length)
                    unresolved = True
                    v = 1
                elif sym[0] in (sy.CON, sy.PIN, sy.MODULE, sy.DOLLAR):
                    v = int(sym[1])  # type: ignore[call-overload]
                else:
                    raise PBasicError(112, e.start, e.length)
            else:
                raise PBasicError(112, e.start, e.length)
            if negate:
                v = -v & 0xFFFF
            if op is None:
                value = v
            else:
                value = _apply(op, value, v, e)
            nxt = self.get()
            if nxt.kind == OPERATOR and nxt.value in _CON_OPS:
                op = nxt.value
                continue
            self.unget()
            break
        if unresolved:
            raise _Unresolved
        return value & 0xFFFF

    # ---- CON and PIN ---------------------------------------------------------------------------
    def declare_constants(self, lines: list[int], kind: str, final: bool, done: set[int]) -> None:
        """One pass over the CON (or PIN) lines; lines that resolve are defined and marked done."""
        for start in lines:
            if start in done:
                continue
            self.pos = start
            name = self.get()
            self._check_new_name(name)
            self.get()  # CON / PIN
            try:
                value = self.constant(final)
            except _Unresolved:
                continue
            self.end_of_statement()
            if kind == "PIN":
                if value > 15:
                    e = self.elements[start + 2]
                    raise PBasicError(175, e.start, e.length)
                self.symbols[str(name.value)] = (sy.PIN, value)
            else:
                self.symbols[str(name.value)] = (sy.CON, value)
            done.add(start)

    # ---- DATA (tokens.md §6.6) ---------------------------------------------------------------
    def declare_data(self, lines: list[int], final: bool) -> None:
        """The DATA try pass (labels) or final pass (bytes written)."""
        pointer = 0
        for start in lines:
            self.pos = start
            first = self.get()
            label = None
            if self._keyword(first) != "DATA":
                label = first
                self.get()  # DATA
            if label is not None and not final:
                self._check_new_name(label)
            if self.peek().kind == PUNCT and self.peek().value == "@":
                pointer = self._data_address()
            if label is not None and not final:
                self.symbols[str(label.value)] = (sy.CON, pointer)
            if self.peek().kind == END:
                self.get()
                continue
            if self.elements[self.pos - 1].kind != SYMBOL:  # after a leading @addr
                e = self.get()
                if e.kind == END:
                    continue
                if not (e.kind == PUNCT and e.value == ","):
                    raise PBasicError(130, e.start, e.length)
            while True:
                e = self.peek()
                if e.kind == PUNCT and e.value == "@":
                    pointer = self._data_address()
                else:
                    pointer = self._data_item(pointer, final)
                e = self.get()
                if e.kind == PUNCT and e.value == ",":
                    continue
                if e.kind == END:
                    break
                raise PBasicError(130, e.start, e.length)

    def _data_address(self) -> int:
        self.get()  # @
        e = self.peek()
        addr = self._count(final=True)
        if addr >= EEPROM_SIZE:
            raise PBasicError(114, e.start, e.length)
        return addr

    def _count(self, final: bool) -> int:
        try:
            return self.constant(final)
        except _Unresolved:
            e = self.elements[self.pos - 1]
            raise PBasicError(110, e.start, e.length) from None

    def _data_item(self, pointer: int, final: bool) -> int:
        """One DATA item at *pointer*; returns the pointer after it."""
        e = self.peek()
        word = False
        if e.kind == SYMBOL:
            sym = self.symbols.get(e.value)  # type: ignore[arg-type]
            if sym is not None and sym[0] == sy.SIZE and sym[1] == oc.SIZE_WORD:
                word = True
                self.get()
                e = self.peek()
        width = 2 if word else 1
        if e.kind == PUNCT and e.value == "(":
            self.get()
            count = self._count(final=True)
            self._expect_close()
            return self._store(pointer, None, count * width, e, final)
        try:
            value = self.constant(final)
        except _Unresolved:
            value = 1
        repeat = 1
        nxt = self.peek()
        if nxt.kind == PUNCT and nxt.value == "(":
            self.get()
            repeat = self._count(final=True)
            self._expect_close()
        data = bytes([value & 0xFF, (value >> 8) & 0xFF][:width]) * repeat
        return self._store(pointer, data, len(data), e, final)

    def _expect_close(self) -> None:
        e = self.get()
        if not (e.kind == PUNCT and e.value == ")"):
            raise PBasicError(120, e.start, e.length)

    def _store(self, pointer: int, data: bytes | None, size: int, e: Element, final: bool) -> int:
        """Write (or reserve, when *data* is None) *size* bytes at *pointer* in the final pass."""
        if pointer + size > EEPROM_SIZE:
            raise PBasicError(114, e.start, e.length)
        if final:
            for k in range(size):
                if self.flags[pointer + k]:
                    raise PBasicError(115, e.start, e.length)
                if data is None:
                    self.flags[pointer + k] = FLAG_UNDEFINED_DATA
                else:
                    self.eeprom[pointer + k] = data[k]
                    self.flags[pointer + k] = FLAG_DATA
        return pointer + size

    # ---- VAR (tokens.md §6.4) ----------------------------------------------------------------
    def declare_variables(self, lines: list[int]) -> None:
        """Count pass, then allocation in source order per size class."""
        counts = [0, 0, 0, 0]  # units per size: bits, nibs, bytes, words
        total_bits = 0
        plan: list[tuple[int, Element, int, int] | tuple[int, Element, None, None]] = []
        declared: set[str] = set()
        for start in lines:
            self.pos = start
            name = self.get()
            self._check_new_name(name)
            if name.value in declared:
                raise PBasicError(123, name.start, name.length)
            self.get()  # VAR
            e = self.get()
            sym = self.lookup(e) if e.kind == SYMBOL else None
            if sym is not None and sym[0] == sy.SIZE:
                size = int(sym[1])  # type: ignore[call-overload]
                units = 1
                nxt = self.peek()
                if nxt.kind == PUNCT and nxt.value == "(":
                    self.get()
                    ce = self.peek()
                    units = self._count(final=True)
                    if units == 0:
                        raise PBasicError(125, ce.start, ce.length)
                    self._expect_close()
                self.end_of_statement()
                bits = units * oc.SIZE_BITS[size]
                if bits > 255 or total_bits + bits > MAX_VAR_BITS:
                    raise PBasicError(126, e.start, e.length)
                total_bits += bits
                counts[size] += units
                plan.append((start, name, size, units))
            elif e.kind == SYMBOL and (sym is None or sym[0] in (sy.VAR, sy.PIN)):
                if sym is not None and e.value not in declared:
                    # an alias of a built-in register resolves now
                    ref = self.variable_ref(e, sym)  # type: ignore[attr-defined]
                    self.end_of_statement()
                    self.symbols[str(name.value)] = (sy.VAR, (ref.size, ref.address))
                else:
                    plan.append((start, name, None, None))
            else:
                raise PBasicError(135 if e.kind != END else 135, e.start, e.length)
            declared.add(str(name.value))
        self.var_counts = list(counts)
        words, bytes_, nibs = counts[3], counts[2], counts[1]
        word_base = 3
        byte_base = 2 * (word_base + words)
        nib_base = 2 * (byte_base + bytes_)
        bit_base = 4 * (nib_base + nibs)
        nextaddr = [bit_base, nib_base, byte_base, word_base]
        for start, name, size, units in plan:
            if size is not None and units is not None:
                self.symbols[str(name.value)] = (sy.VAR, (size, nextaddr[size]))
                nextaddr[size] += units
                continue
            self.pos = start + 2
            e = self.get()
            sym = self.lookup(e)
            if sym is None or sym[0] not in (sy.VAR, sy.PIN):
                raise PBasicError(110, e.start, e.length)
            ref = self.variable_ref(e, sym)  # type: ignore[attr-defined]
            self.end_of_statement()
            self.symbols[str(name.value)] = (sy.VAR, (ref.size, ref.address))


def _apply(op: str, a: int, b: int, e: Element) -> int:
    """One CON operator on 16-bit values."""
    if op == "+":
        return (a + b) & 0xFFFF
    if op == "-":
        return (a - b) & 0xFFFF
    if op == "*":
        return (a * b) & 0xFFFF
    if op == "/":
        if b == 0:
            raise PBasicError(113, e.start, e.length)
        return a // b
    if op == "<<":
        return (a << min(b, 16)) & 0xFFFF
    if op == ">>":
        return a >> min(b, 16)
    if op == "&":
        return a & b
    if op == "|":
        return a | b
    return a ^ b
