"""Expressions (tokens.md §2): items, constants, variable references, infix -> postfix.

PBASIC has no operator precedence: operators apply strictly left to right and only parentheses
group. Conditions wrap every comparison in its own parentheses, so AND/OR/XOR join comparisons.
The engine below is the state machine that tokens.md §2.5 describes, because its error numbers
and the exact item order are part of the byte-identical output.
"""

from __future__ import annotations

from dataclasses import dataclass

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.cursor import ElementCursor
from stampgen.pbasic.lexer import CONST, END, OPERATOR, PUNCT, SYMBOL, Element

MAX_STACK = 8  # the BS2's run-time expression stack (words)
MAX_EXPRESSION_BITS = 496
MAX_OPERATORS = 255
_PAREN = -1  # operator-stack marker for '('


def _stack_effect(code: int) -> int:
    """The tokenizer's estimate of how an item changes the stack depth (tokens.md §2.6).

    Constants and plain reads push; binary operators and indexed writes take one slot back;
    unary operators, indexed reads and plain writes count as 0.
    """
    if code >= oc.ITEM_WRITE_INDEXED or oc.HYP <= code < oc.ITEM_CONST:
        return -1
    if oc.ITEM_CONST <= code < oc.ITEM_READ_INDEXED:
        return 1
    return 0


_STACK_EFFECT = tuple(_stack_effect(code) for code in range(64))
_NEEDS_HEADROOM = frozenset((oc.SQR, oc.ATN))  # they need a free slot even when the count drops

_BINARY_OPS = {
    "+": oc.ADD, "-": oc.SUB, "*": oc.MUL, "/": oc.DIV, "//": oc.MOD, "*/": oc.MULMID,
    "**": oc.MULHIGH, "&": oc.AND, "|": oc.OR, "^": oc.XOR, "<<": oc.SHL, ">>": oc.SHR,
}
# the only binary operators conditional-compile directives accept
_CC_OPERATORS = frozenset((oc.ADD, oc.SUB, oc.MUL, oc.DIV, oc.AND, oc.OR, oc.XOR, oc.SHL, oc.SHR))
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

    def copy(self) -> Expr:
        twin = Expr()
        twin.bits, twin.n, twin.count = self.bits, self.n, self.count
        return twin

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
    """An expression of one constant item."""
    e = Expr()
    e.item(*const_item(value))
    return e


@dataclass(slots=True)
class Access:
    """A compiled variable reference: its items, and the final size and address.

    ``index``: for an indexed reference, the items entered before the variable item; for a
    reference compiled on its own (:meth:`ExpressionMixin.read_write`) that is exactly the index.
    """

    expr: Expr
    size: int
    address: int
    index: Expr | None

    @property
    def indexed(self) -> bool:
        return self.index is not None

    def high_byte_write(self) -> Expr:
        """The write of ``var.HIGHBYTE`` for a word variable (tokens.md §4.5, READ ... WORD).

        The byte address of a word's high byte is 2·word + 1, and an index counted in words
        becomes ``(i) 2 *`` counted in bytes.
        """
        out = Expr()
        code = oc.ITEM_WRITE | oc.SIZE_BYTE
        if self.index is not None:
            out = self.index.copy()
            out.item(*const_item(2))
            out.item(oc.MUL)
            code = oc.ITEM_WRITE_INDEXED | oc.SIZE_BYTE
        out.item(code, self.address * 2 + 1, oc.ADDRESS_BITS[oc.SIZE_BYTE])
        return out


@dataclass(slots=True)
class Split:
    """A CASE condition: the SELECT expression, then (at *value_pos*) the CASE value.

    ``state`` is >0 while the selector is read, -1 once the CASE value has been reached.
    """

    value_pos: int
    auto_op: int  # the comparison inserted when the CASE value has none: =, >= or <=
    state: int = 1


class ExpressionMixin(ElementCursor):
    """The expression engine; a base of the compiler, reading with its element cursor."""

    stack_idx: int
    paren_count: int
    op_stack: list[int]
    cc_mode: bool
    undef_declared: set[str]

    # ---- items, with the tokenizer's run-time stack estimate (tokens.md §2.6) ------------------
    def enter_item(self, out: Expr, code: int, payload: int = 0, width: int = 0) -> None:
        """Append one item after checking it fits the 8-word run-time stack (else 144)."""
        effect = _STACK_EFFECT[code]
        if (effect > 0 or code in _NEEDS_HEADROOM) and self.stack_idx >= MAX_STACK:
            raise self.fail(144)
        self.stack_idx += effect
        out.item(code, payload, width)
        if out.n >= MAX_EXPRESSION_BITS:
            raise self.fail(144)

    def enter_constant(self, out: Expr, value: int) -> None:
        code, payload, width = const_item(value)
        self.enter_item(out, code, payload, width)

    # ---- variables (tokens.md §2.3) ------------------------------------------------------------
    def modifiers(self, size: int, addr: int) -> tuple[int, int]:
        """Apply ``.MOD`` suffixes to a (size, address) (tokens.md §2.3)."""
        while True:
            nxt = self.peek()
            if not (nxt.kind == PUNCT and nxt.value == "."):
                return size, addr
            self.pos += 1  # skip the period (no fetch: errors still point at the variable)
            if size == oc.SIZE_BIT:
                raise self.fail(138)
            m = self.get()
            msym = self.lookup(m) if m.kind == SYMBOL else None
            if msym is None or msym[0] != sy.MODIFIER:
                raise self.fail(137)
            msize, k = msym[1]  # type: ignore[misc]
            if msize >= size:
                raise self.fail(139)
            shift = size - msize + (1 if msize == oc.SIZE_BIT else 0)
            top = (1 << shift) - 1
            if k == -1:
                k = top
            if k > top:
                raise self.fail(140)
            size, addr = msize, (addr << shift) + k

    def enter_variable(self, out: Expr, e: Element, sym: sy.Symbol,
                       write: bool = False) -> Access:
        """A variable reference: modifiers, the (index) items straight into *out*, then the item.

        A PIN symbol is the bit variable INp (read) or OUTp (write).
        """
        if sym[0] == sy.PIN:
            size, addr = oc.SIZE_BIT, int(sym[1]) + (16 if write else 0)  # type: ignore[call-overload]
        else:
            size, addr = sym[1]  # type: ignore[misc]
        size, addr = self.modifiers(size, addr)
        index: Expr | None = None
        nxt = self.peek()
        if nxt.kind == PUNCT and nxt.value == "(":
            self.pos += 1
            self.paren_count += 1  # the index's '(' stays counted (tokens.md §2.5)
            self._push_op(_PAREN)
            self._machine(out, cond=False, pin_const=True)
            self.op_stack.pop()
            close = self.get()
            if not (close.kind == PUNCT and close.value == ")"):
                raise self.fail(120)
            index = out.copy()
        code = (oc.ITEM_WRITE if write else oc.ITEM_READ) | size
        if index is not None:
            code |= oc.ITEM_INDEXED
        self.enter_item(out, code, addr, oc.ADDRESS_BITS[size])
        return Access(out, size, addr, index)

    def read_write(self, preset: int, write: bool) -> Access:
        """A variable (or PIN) reference as its own expression (error 135)."""
        self.stack_idx = preset
        self.op_stack = []
        e = self.get()
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if sym is None or sym[0] not in (sy.VAR, sy.PIN):
            raise self.fail(135)
        return self.enter_variable(Expr(), e, sym, write)

    # ---- the machine -----------------------------------------------------------------------------
    def value(self, preset: int, pin_const: bool = False) -> Expr:
        """Compile a value expression with the run-time stack preset to *preset* values."""
        self.stack_idx = preset
        self.op_stack = []
        out = Expr()
        self._machine(out, cond=False, pin_const=pin_const)
        return out

    def cond_expr(self, preset: int = 0, split: Split | None = None) -> Expr:
        """Compile a condition (IF, ELSEIF, DO/LOOP WHILE/UNTIL, and CASE with *split*)."""
        self.stack_idx = preset
        self.op_stack = []
        out = Expr()
        self._machine(out, cond=True, pin_const=False, split=split)
        return out

    def _push_op(self, code: int) -> None:
        if len(self.op_stack) >= MAX_OPERATORS:
            raise self.fail(144)
        self.op_stack.append(code)

    def _machine(self, out: Expr, cond: bool, pin_const: bool, split: Split | None = None) -> None:
        """The state machine of tokens.md §2.5: infix to postfix, strictly left to right."""
        saved_parens = self.paren_count
        self.paren_count = 0
        ops = self.op_stack
        bottom = len(ops)
        broken = False  # a ')' too many popped below this expression's stack

        def pop_operators() -> None:
            while len(ops) > bottom and ops[-1] != _PAREN:
                self.enter_item(out, ops.pop())

        def pop_left() -> None:
            nonlocal broken
            if len(ops) > bottom:
                ops.pop()
            else:
                broken = True
            self.paren_count -= 1
            pop_operators()

        def push_left() -> None:
            self.paren_count += 1
            self._push_op(_PAREN)

        state = _COND if cond else _VALUE
        while True:
            if state == _COND:
                push_left()
                while True:
                    push_left()
                    e = self.get()
                    if not (e.kind == PUNCT and e.value == "("):
                        break
                sym = self.lookup(e) if e.kind == SYMBOL else None
                if sym is not None and sym[0] == sy.NOTWORD:
                    if split is not None:
                        raise self.fail(141)
                    del ops[-2:]
                    self.paren_count -= 2
                    self._push_op(oc.NOT)
                    continue
                self.unget()
                state = _VALUE
            if state == _VALUE:
                e = self.get()
                kind = e.kind
                sym = self.lookup(e) if kind == SYMBOL else None
                cc = self.cc_mode
                if kind == CONST:
                    self.enter_constant(out, int(e.value))  # type: ignore[call-overload]
                elif kind == SYMBOL and sym is None:
                    if not cc:
                        raise self.fail(110)
                    if e.value in self.undef_declared:
                        raise self.fail(195)
                    self.enter_constant(out, 0)  # an undefined #DEFINE name counts as 0
                elif sym is not None and (sym[0] == sy.CON or (sym[0] == sy.PIN and pin_const)):
                    self.enter_constant(out, int(sym[1]))  # type: ignore[call-overload]
                elif sym is not None and sym[0] in (sy.DEFINE, sy.DOLLAR, sy.MODULE):
                    if not cc:
                        raise self.fail(141)
                    self.enter_constant(out, int(sym[1]))  # type: ignore[call-overload]
                elif sym is not None and sym[0] in (sy.VAR, sy.PIN):
                    self.enter_variable(out, e, sym)
                elif (kind == OPERATOR and e.value == "~") or (sym is not None
                                                              and sym[0] == sy.UNARY):
                    if cc:
                        raise self.fail(189)
                    self._push_op(oc.NOT if kind == OPERATOR else int(sym[1]))  # type: ignore[index]
                    continue
                elif kind == OPERATOR and e.value == "-":
                    self._push_op(oc.NEG)
                    continue
                elif kind == PUNCT and e.value == "(":
                    push_left()
                    continue
                else:
                    raise self.fail(188 if cc else 141)
            # POP: after an operand or ')'
            pop_operators()
            e = self.get()
            kind = e.kind
            if split is not None and split.state > 0 and self.pos == split.value_pos + 1:
                if not (kind == OPERATOR and e.value in COMPARISONS):
                    self.unget()
                    cmp = split.auto_op
                elif split.auto_op != oc.EQ:
                    raise self.fail(141)
                else:
                    cmp = COMPARISONS[str(e.value)]
                split.state = -1
                pop_left()
                self._push_op(cmp)
                push_left()
                state = _VALUE
                continue
            sym = self.lookup(e) if kind == SYMBOL else None
            if kind == SYMBOL and sym is None:
                raise self.fail(110)
            if kind == OPERATOR:
                code = _BINARY_OPS.get(e.value)  # type: ignore[arg-type]
                if code is not None:
                    if self.cc_mode and code not in _CC_OPERATORS:
                        raise self.fail(189)
                    self._push_op(code)
                    state = _VALUE
                    continue
                if e.value == "~":
                    raise self.fail(142)
                if not cond:
                    raise self.fail(142)
                pop_left()
                self._push_op(COMPARISONS[str(e.value)])
                push_left()
                state = _VALUE
                continue
            if sym is not None and sym[0] == sy.BINARY:
                if self.cc_mode:
                    raise self.fail(189)
                self._push_op(int(sym[1]))  # type: ignore[call-overload]
                state = _VALUE
                continue
            if sym is not None and sym[0] == sy.LOGIC:
                if not cond or split is not None:
                    raise self.fail(142)
                pop_left()
                pop_left()
                self._push_op(int(sym[1]))  # type: ignore[call-overload]
                state = _COND
                continue
            if kind == PUNCT and e.value == ")":
                if cond and self.paren_count == 2:
                    break  # end of the condition
                self.paren_count -= 1
                if len(ops) > bottom:
                    ops.pop()
                    state = _POP
                    continue
                self.pos -= 1
                self.paren_count = saved_parens
                return
            if (
                kind == CONST
                or (kind == PUNCT and e.value == "(")
                or (sym is not None and sym[0] in (sy.CON, sy.VAR, sy.UNARY))
            ):
                raise self.fail(142)
            if split is not None and split.state > 0:
                self.pos = split.value_pos  # on to the CASE value
                state = _POP
                continue
            if not cond:
                if len(ops) > bottom:
                    raise self.fail(142)
                self.pos -= 1
                self.paren_count = saved_parens
                return
            break
        # end of a condition: close the comparison and the condition
        pop_left()
        pop_left()
        if len(ops) > bottom or broken:
            raise self.fail(142)
        self.pos -= 1
        self.paren_count = saved_parens


_VALUE, _COND, _POP = 0, 1, 2


__all__ = ["COMPARISONS", "END", "Access", "Expr", "ExpressionMixin", "Split", "const_item",
           "constant_expr"]
