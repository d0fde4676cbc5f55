"""Declaration passes (tokens.md §6.1-6.6): PIN, CON, DATA and VAR, in the order of §6.1.

Declarations are resolved before any statement is compiled, so a statement may use a name that is
declared further down. In the *try* passes an unresolved name stands in as 1 and the line is left
for the final pass; in a final pass it is error 110. A compiled declaration line is cancelled:
later passes (and the statement compiler) no longer see its elements.
"""

from __future__ import annotations

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.bitstream import EEPROM_SIZE
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.expr import ExpressionMixin
from stampgen.pbasic.lexer import CONST, END, OPERATOR, PUNCT, SYMBOL, Element

# the operators a constant expression may use (tokens.md §6.2)
_CON_OPS = frozenset(("<<", ">>", "&", "|", "^", "+", "-", "*", "/"))
# every binary operator element (a non-'-' one where an operand is due gives 112)
_BINARY_SPELLINGS = frozenset(("+", "-", "*", "/", "//", "*/", "**", "&", "|", "^", "<<", ">>"))
MAX_VAR_BITS = 208  # 26 bytes of user RAM


class DeclarationMixin(ExpressionMixin):
    """PIN/CON/DATA/VAR passes; a base of the compiler (VAR aliases use the modifiers)."""

    next_end: list[int]
    eeprom: bytearray
    flags: bytearray
    var_counts: list[int]

    # ---- helpers ---------------------------------------------------------------------------------
    def get_undefined_symbol(self) -> Element:
        """The name being declared must not be defined yet (123)."""
        e = self.get()
        if not (e.kind == SYMBOL and e.value not in self.symbols):
            raise self.fail(123)
        self.check_symbol_room()
        return e

    def expect_right(self) -> None:
        e = self.get()
        if not (e.kind == PUNCT and e.value == ")"):
            raise self.fail(120)

    def skip_line(self, e: Element) -> None:
        """Skip to just after the end of the current line (unless *e* is that end)."""
        if e.kind != END:
            end = self.next_end[self.pos]
            self.pos = end + 1
            self.last = self.elements[end]

    # ---- constant expressions (tokens.md §6.2) -------------------------------------------------
    def resolve_constant(self, final: bool) -> tuple[int, bool]:
        """Evaluate a CON-style expression left to right; (value, resolved)."""
        value = 0
        op = "+"
        resolved = True
        first = True
        while True:
            if not first:
                self.get()  # the operator, already previewed
            first = False
            e = self.get()
            negate = False
            if e.kind == OPERATOR and e.value in _BINARY_SPELLINGS or self._is_binary_word(e):
                if e.value != "-":
                    raise self.fail(112)
                negate = True
                e = self.get()
            v = self._constant_operand(e)
            if v is None:
                if not (e.kind == SYMBOL and e.value not in self.symbols):
                    raise self.fail(112)
                if final:
                    raise self.fail(110)
                v = 1
                resolved = False
            if negate:
                v = -v & 0xFFFF
            if op in ("<<", ">>"):
                v = min(v, 16)
            value = _apply(op, value, v, self)
            nxt = self.peek()
            if nxt.kind == OPERATOR and nxt.value in _CON_OPS:
                op = str(nxt.value)
                continue
            return value & 0xFFFF, resolved

    def _is_binary_word(self, e: Element) -> bool:
        if e.kind != SYMBOL:
            return False
        sym = self.symbols.get(e.value)  # type: ignore[arg-type]
        return sym is not None and sym[0] == sy.BINARY

    def _constant_operand(self, e: Element) -> int | None:
        """The value of a constant-type element (number, CON/DATA name, PIN, $STAMP, BS2...)."""
        if e.kind == CONST:
            return int(e.value)  # type: ignore[call-overload]
        if e.kind == SYMBOL:
            sym = self.symbols.get(e.value)  # type: ignore[arg-type]
            if sym is not None and sym[0] in (sy.CON, sy.PIN, sy.DOLLAR, sy.MODULE):
                return int(sym[1])  # type: ignore[call-overload]
        return None

    # ---- PIN and CON ---------------------------------------------------------------------------
    def compile_constants(self, keyword: str, final: bool) -> None:
        """One pass over the ``name PIN|CON expr`` lines (a try pass or the final one)."""
        self.pos = 0
        line = 0
        while self.more():
            self.get()
            e = self.get()
            if self.keyword(e) == keyword:
                self.pos = line
                name = self.get_undefined_symbol()
                self.get()  # PIN / CON
                start = self.peek().start
                value, resolved = self.resolve_constant(final)
                if resolved:
                    if keyword == "PIN":
                        if value > 15:
                            self.pos -= 1
                            last = self.get()
                            raise PBasicError(175, start, last.start + last.length - start)
                        self.symbols[str(name.value)] = (sy.PIN, value)
                    else:
                        self.symbols[str(name.value)] = (sy.CON, value)
                    self.get_end()
                    self.cancel(line, self.pos - 1)
                else:
                    self.get_end()
            else:
                self.skip_line(e)
            line = self.pos

    # ---- DATA (tokens.md §6.6) -----------------------------------------------------------------
    def compile_data(self, final: bool) -> None:
        """One pass over the ``{label} DATA item {, item}`` lines; bytes are written when *final*.

        The DATA pointer runs on from line to line; a label takes the pointer at its item.
        """
        pointer = 0
        self.pos = 0
        line = 0
        while self.more():
            e = self.get()
            label: Element | None = None
            if self.keyword(e) != "DATA":
                e = self.get()
                if self.keyword(e) == "DATA":
                    self.pos = line
                    label = self.get_undefined_symbol()
                    self.cancel(line, self.pos - 1)
                    self.get()  # DATA
            if self.keyword(e) == "DATA":
                e = self.get()
                if e.kind == END:  # `R DATA` alone: R is the pointer
                    self._assign(label, pointer)
                    self.cancel(line, self.pos - 1)
                else:
                    while True:
                        pointer = self._data_item(e, label, pointer, final)
                        label = None
                        e = self.get()
                        if e.kind == PUNCT and e.value == ",":
                            e = self.get()
                            continue
                        if e.kind != END:
                            raise self.fail(130)
                        if final:
                            self.cancel(line, self.pos - 1)
                        break
            self.skip_line(e)
            line = self.pos

    def _data_item(self, e: Element, label: Element | None, pointer: int, final: bool) -> int:
        """One DATA item whose first element is *e* (tokens.md §6.6); the pointer after it.

        ``@addr`` moves the pointer (the label takes the new address); ``{WORD} value``,
        ``{WORD} value(n)`` and ``{WORD} (n)`` enter bytes, the last one as undefined data.
        """
        if e.kind == PUNCT and e.value == "@":
            pointer, _ = self.resolve_constant(True)
            if pointer >= EEPROM_SIZE:
                raise self.fail(114)
            self._assign(label, pointer)
            return pointer
        self._assign(label, pointer)
        word = False
        if e.kind == SYMBOL:
            sym = self.symbols.get(str(e.value))
            if sym is not None and sym[0] == sy.SIZE and sym[1] == oc.SIZE_WORD:
                word = True
                e = self.get()
        value, defined = 0, False
        self.data_span = (e.start, e.length)  # the item's first element after WORD (error 124)
        if not (e.kind == PUNCT and e.value == "("):
            self.pos -= 1
            value, _ = self.resolve_constant(final)
            nxt = self.peek()
            if not (nxt.kind == PUNCT and nxt.value == "("):
                return self._enter_data(pointer, value, word, True, final)
            self.get()  # (
            defined = True
        count, _ = self.resolve_constant(True)  # counts must resolve in the first pass
        for _ in range(count):
            pointer = self._enter_data(pointer, value, word, defined, final)
        self.expect_right()
        return pointer

    def _assign(self, label: Element | None, pointer: int) -> None:
        if label is not None:
            self.symbols[str(label.value)] = (sy.CON, pointer)

    def _enter_data(self, pointer: int, value: int, word: bool, defined: bool,
                    final: bool) -> int:
        byte = value & 0xFF
        for _ in range(2 if word else 1):
            if pointer >= EEPROM_SIZE:
                raise self.fail(114)
            if final:
                if self.flags[pointer] & 3:
                    raise self.fail(115)
                self.flags[pointer] = 2 if defined else 1
                self.eeprom[pointer] = byte
                self.data_spans[pointer] = self.data_span
            pointer += 1
            byte = (value >> 8) & 0xFF
        return pointer

    # ---- VAR (tokens.md §6.4) ------------------------------------------------------------------
    def compile_variables(self, final: bool) -> None:
        if not final:
            self._var_bits = 0
            self.var_counts = [0, 0, 0, 0]
        else:
            bits, nibs, bytes_, words = self.var_counts
            word_base = 3
            byte_base = 2 * (word_base + words)
            nib_base = 2 * (byte_base + bytes_)
            self._bases = [4 * (nib_base + nibs), nib_base, byte_base, word_base]
        self.pos = 0
        line = 0
        while self.more():
            self.get()
            e = self.get()
            if self.keyword(e) == "VAR":
                self.pos = line
                name = self.get_undefined_symbol()
                self.get()  # VAR
                e = self.get()
                sym = self.symbols.get(e.value) if e.kind == SYMBOL else None  # type: ignore[arg-type]
                if sym is not None and sym[0] == sy.SIZE:
                    size = int(sym[1])  # type: ignore[call-overload]
                    count = 1
                    array = self.peek().kind == PUNCT and self.peek().value == "("
                    if array:
                        self.get()
                        count, _ = self.resolve_constant(True)
                        if count == 0:
                            raise self.fail(125)
                    if not final:
                        if count > 255:
                            raise self.fail(126)
                        self.var_counts[size] += count
                        bits = count * oc.SIZE_BITS[size]
                        if bits > 255 or self._var_bits + bits > 255:
                            raise self.fail(126)
                        self._var_bits += bits
                        if self._var_bits > MAX_VAR_BITS:
                            raise self.fail(126)
                        if array:
                            self.expect_right()
                        self.get_end()
                    else:
                        self.symbols[str(name.value)] = (sy.VAR, (size, self._bases[size]))
                        self._bases[size] += count
                        if array:
                            self.expect_right()
                        self.get_end()
                        self.cancel(line, self.pos - 1)
                    e = self.elements[self.pos - 1]
                elif sym is not None and sym[0] == sy.VAR:
                    size, addr = self.modifiers(*sym[1])  # type: ignore[misc]
                    self.symbols[str(name.value)] = (sy.VAR, (size, addr))
                    self.get_end()
                    self.cancel(line, self.pos - 1)
                    e = self.elements[self.pos - 1]
                else:
                    if not (e.kind == SYMBOL and sym is None):
                        raise self.fail(135)
                    if final:
                        raise self.fail(110)
                    self.modifiers(oc.SIZE_WORD, 0)
                    self.get_end()
                    e = self.elements[self.pos - 1]
            self.skip_line(e)
            line = self.pos


def _apply(op: str, a: int, b: int, owner: DeclarationMixin) -> int:
    """One CON operator on 16-bit values (division by zero is error 113)."""
    if op == "+":
        return (a + b) & 0xFFFF
    if op == "-":
        return (a - b) & 0xFFFF
    if op == "*":
        return (a * b) & 0xFFFF
    if op == "/":
        if b == 0:
            raise owner.fail(113)
        return a // b
    if op == "<<":
        return (a << b) & 0xFFFF
    if op == ">>":
        return a >> b
    if op == "&":
        return a & b
    if op == "|":
        return a | b
    return a ^ b
