"""Expressions (tokens.md §2): items, constants, variable references, infix -> postfix.

PBASIC has no operator precedence: operators apply strictly left to right and only parentheses
group. Conditions wrap every comparison in its own parentheses, so AND/OR/XOR join comparisons.
The engine below follows Parallax's state machine closely, because its error numbers and the
exact item order are part of the byte-identical output.
"""

from __future__ import annotations

from dataclasses import dataclass

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.lexer import CONST, END, OPERATOR, PUNCT, SYMBOL, Element

MAX_STACK = 8  # the BS2's run-time expression stack (words)
MAX_EXPRESSION_BITS = 496
MAX_OPERATORS = 255
_PAREN = -1  # operator-stack marker for '('

_BINARY_OPS = {
    "+": oc.ADD, "-": oc.SUB, "*": oc.MUL, "/": oc.DIV, "//": oc.MOD, "*/": oc.MULMID,
    "**": oc.MULHIGH, "&": oc.AND, "|": oc.OR, "^": oc.XOR, "<<": oc.SHL, ">>": oc.SHR,
}
COMPARISONS = {"=": oc.EQ, "<>": oc.NE, "<": oc.LT, ">": oc.GT, "<=": oc.LE, ">=": oc.GE}


class Expr:
    """Items of one expression, already in bits: ``item {1 item}`` (the X(e) of tokens.md §4)."""

    __slots__ = ("bits", "n", "count")

    def __init__(self) -> None:
        self.bits = 0
        self.n = 0
        self.count = 0

    def item(self, code: int, payload: int = 0, width: int = 0) -> None:
        """Append one 6-bit item with its payload; later items get a leading 1."""
        if self.count:
            self.bits = (((self.bits << 1) | 1) << 6 | code) << width | payload
            self.n += 7 + width
        else:
            self.bits = (code << width) | payload
            self.n = 6 + width
        self.count += 1

    def extend(self, other: Expr) -> None:
        """Append all items of *other*."""
        if not other.count:
            return
        if self.count:
            self.bits = (((self.bits << 1) | 1) << other.n) | other.bits
            self.n += 1 + other.n
        else:
            self.bits, self.n = other.bits, other.n
        self.count += other.count


def const_item(value: int) -> tuple[int, int, int]:
    """(code, payload, payload width) of a 16-bit constant in its shortest form (tokens.md §2.2)."""
    value &= 0xFFFF
    top = value.bit_length() - 1 if value > 1 else 0
    if value & (value - 1) == 0:  # 0 or a power of two: one payload bit
        return oc.ITEM_CONST | top, 1 if value == 0 else 0, 1
    return oc.ITEM_CONST | top, value, top + 1


def constant_expr(value: int) -> Expr:
    e = Expr()
    e.item(*const_item(value))
    return e


@dataclass(slots=True)
class VarRef:
    """A parsed variable reference: size, address, and the index expression if indexed."""

    size: int
    address: int
    index: Expr | None
    element: Element

    def read_into(self, out: Expr) -> None:
        """Append the read item (after the index items, if any)."""
        if self.index is not None:
            out.extend(self.index)
            out.item(oc.ITEM_READ_INDEXED | self.size, self.address, oc.ADDRESS_BITS[self.size])
        else:
            out.item(oc.ITEM_READ | self.size, self.address, oc.ADDRESS_BITS[self.size])

    def write_into(self, out: Expr) -> None:
        """Append the write item (after the index items, if any)."""
        if self.index is not None:
            out.extend(self.index)
            out.item(oc.ITEM_WRITE_INDEXED | self.size, self.address, oc.ADDRESS_BITS[self.size])
        else:
            out.item(oc.ITEM_WRITE | self.size, self.address, oc.ADDRESS_BITS[self.size])


class ExpressionMixin:
    """The expression engine; mixed into the compiler, whose element cursor it shares."""

    elements: list[Element]
    pos: int
    stack_idx: int
    symbols: dict[str, sy.Symbol]

    # ---- element cursor (the compiler defines these) ------------------------------------------
    def get(self) -> Element:  # pragma: no cover - defined by the compiler
        raise NotImplementedError

    def unget(self) -> None:  # pragma: no cover
        raise NotImplementedError

    def lookup(self, e: Element) -> sy.Symbol | None:
        """The symbol an element names, or None if it is an undefined symbol."""
        return self.symbols.get(e.value)  # type: ignore[arg-type]

    # ---- stack accounting (tokens.md §2.6) -----------------------------------------------------
    def _push_one(self, e: Element) -> None:
        if self.stack_idx >= MAX_STACK:
            raise PBasicError(144, e.start, e.length)
        self.stack_idx += 1

    def _emit_op(self, out: Expr, code: int, e: Element) -> None:
        if code in (oc.SQR, oc.ATN) and self.stack_idx >= MAX_STACK:
            raise PBasicError(144, e.start, e.length)
        if code >= 8:
            self.stack_idx -= 1
        out.item(code)
        if out.n >= MAX_EXPRESSION_BITS:
            raise PBasicError(144, e.start, e.length)

    # ---- operands --------------------------------------------------------------------------------
    def variable_ref(self, e: Element, sym: sy.Symbol, pin_const_index: bool = True) -> VarRef:
        """Parse modifiers and an optional (index) after a variable element (tokens.md §2.3)."""
        if sym[0] == sy.PIN:
            size, addr = oc.SIZE_BIT, int(sym[1])  # type: ignore[call-overload]
        else:
            size, addr = sym[1]  # type: ignore[misc]
        nxt = self.get()
        while nxt.kind == PUNCT and nxt.value == ".":
            m = self.get()
            msym = self.lookup(m) if m.kind == SYMBOL else None
            if msym is None or msym[0] != sy.MODIFIER:
                raise PBasicError(137, m.start, m.length)
            if size == oc.SIZE_BIT:
                raise PBasicError(138, m.start, m.length)
            msize, k = msym[1]  # type: ignore[misc]
            if msize >= size:
                raise PBasicError(139, m.start, m.length)
            shift = size - msize + (1 if msize == oc.SIZE_BIT else 0)
            top = (1 << shift) - 1
            if k == -1:
                k = top
            if k > top:
                raise PBasicError(140, m.start, m.length)
            size, addr = msize, (addr << shift) + k
            nxt = self.get()
        index = None
        if nxt.kind == PUNCT and nxt.value == "(":
            index = Expr()
            self._machine(index, cond=False, guard=True, pin_const=pin_const_index)
        else:
            self.unget()
        return VarRef(size, addr, index, e)

    def _operand(self, out: Expr, e: Element, sym: sy.Symbol | None, pin_const: bool) -> bool:
        """Emit a constant or variable read for *e*; False if *e* is not an operand."""
        if e.kind == CONST:
            self._push_one(e)
            out.item(*const_item(e.value))  # type: ignore[arg-type]
        elif sym is None:
            return False
        elif sym[0] == sy.CON or (sym[0] == sy.PIN and pin_const):
            self._push_one(e)
            out.item(*const_item(sym[1]))  # type: ignore[arg-type]
        elif sym[0] == sy.VAR or sym[0] == sy.PIN:
            ref = self.variable_ref(e, sym)
            if ref.index is None:
                self._push_one(e)
            ref.read_into(out)
        else:
            return False
        if out.n >= MAX_EXPRESSION_BITS:
            raise PBasicError(144, e.start, e.length)
        return True

    # ---- the machine -----------------------------------------------------------------------------
    def value_expr(self, preset: int, pin_const: bool = False) -> Expr:
        """Compile a value expression with the run-time stack preset to *preset* values."""
        self.stack_idx = preset
        out = Expr()
        self._machine(out, cond=False, guard=False, pin_const=pin_const)
        return out

    def cond_expr(self, preset: int = 0) -> Expr:
        """Compile a condition (IF, ELSEIF, DO/LOOP WHILE/UNTIL)."""
        self.stack_idx = preset
        out = Expr()
        self._machine(out, cond=True, guard=False, pin_const=False)
        return out

    def _machine(self, out: Expr, cond: bool, guard: bool, pin_const: bool) -> None:
        """Parallax's GetExpression: infix to postfix, strictly left to right (tokens.md §2.5)."""
        ops: list[int] = [_PAREN] if guard else []
        parens = len(ops)
        e: Element = self.elements[self.pos]

        def flush() -> None:
            while ops and ops[-1] != _PAREN:
                self._emit_op(out, ops.pop(), e)

        def push(code: int) -> None:
            if len(ops) >= MAX_OPERATORS:
                raise PBasicError(144, e.start, e.length)
            ops.append(code)

        state = "COND" if cond else "VALUE"
        while True:
            if state == "COND":
                push(_PAREN)
                parens += 1
                while True:
                    push(_PAREN)
                    parens += 1
                    e = self.get()
                    if not (e.kind == PUNCT and e.value == "("):
                        break
                sym = self.lookup(e) if e.kind == SYMBOL else None
                if sym is not None and sym[0] == sy.NOTWORD:
                    ops.pop()
                    ops.pop()
                    parens -= 2
                    push(oc.NOT)
                    continue
                self.unget()
                state = "VALUE"
            if state == "VALUE":
                e = self.get()
                sym = self.lookup(e) if e.kind == SYMBOL else None
                if self._operand(out, e, sym, pin_const):
                    state = "POP"
                elif e.kind == OPERATOR and e.value == "~":
                    push(oc.NOT)
                    continue
                elif e.kind == OPERATOR and e.value == "-":
                    push(oc.NEG)
                    continue
                elif e.kind == PUNCT and e.value == "(":
                    push(_PAREN)
                    parens += 1
                    continue
                elif sym is not None and sym[0] == sy.UNARY:
                    push(sym[1])  # type: ignore[arg-type]
                    continue
                elif e.kind == SYMBOL and sym is None:
                    raise PBasicError(110, e.start, e.length)
                else:
                    raise PBasicError(141, e.start, e.length)
            # POP
            flush()
            e = self.get()
            kind = e.kind
            sym = self.lookup(e) if kind == SYMBOL else None
            if kind == OPERATOR:
                code = _BINARY_OPS.get(e.value)  # type: ignore[arg-type]
                if code is not None:
                    push(code)
                    state = "VALUE"
                    continue
                if e.value == "~":
                    raise PBasicError(142, e.start, e.length)
                if not cond:
                    raise PBasicError(142, e.start, e.length)
                # a comparison: close the left side, open the right side
                if ops and ops[-1] == _PAREN:
                    ops.pop()
                    parens -= 1
                flush()
                push(COMPARISONS[e.value])  # type: ignore[index]
                push(_PAREN)
                parens += 1
                state = "VALUE"
                continue
            if sym is not None and sym[0] == sy.BINARY:
                push(sym[1])  # type: ignore[arg-type]
                state = "VALUE"
                continue
            if kind == SYMBOL and sym is None:
                raise PBasicError(110, e.start, e.length)
            if kind == PUNCT and e.value == ")":
                if cond and parens == 2:
                    self.unget()
                    break  # ENDCOND
                if guard and parens == 1:
                    ops.pop()
                    return
                if parens == 0:
                    self.unget()
                    return
                ops.pop()
                parens -= 1
                state = "POP"
                continue
            if (
                kind == CONST
                or (kind == PUNCT and e.value == "(")
                or (sym is not None and sym[0] in (sy.CON, sy.VAR, sy.PIN, sy.UNARY))
            ):
                raise PBasicError(142, e.start, e.length)
            if sym is not None and sym[0] == sy.LOGIC:
                if not cond:
                    raise PBasicError(142, e.start, e.length)
                for _ in range(2):
                    if ops and ops[-1] == _PAREN:
                        ops.pop()
                        parens -= 1
                    flush()
                push(sym[1])  # type: ignore[arg-type]
                state = "COND"
                continue
            # anything else ends the expression
            self.unget()
            if not cond:
                if ops:
                    raise PBasicError(142, e.start, e.length)
                return
            break
        # ENDCOND: close the comparison and the condition
        for _ in range(2):
            if ops and ops[-1] == _PAREN:
                ops.pop()
                parens -= 1
            flush()
        if ops:
            raise PBasicError(142, e.start, e.length)


__all__ = ["COMPARISONS", "END", "Expr", "ExpressionMixin", "VarRef", "const_item", "constant_expr"]
