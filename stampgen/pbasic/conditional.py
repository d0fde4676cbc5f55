"""Conditional compilation (PBASIC 2.5, tokens.md §7.3): #DEFINE, #IF/#ELSE/#ENDIF,
#SELECT/#CASE/#ENDSELECT and #ERROR.

This pass runs right after the lexer and cancels the elements of the sections not chosen (and of
the directives themselves), so every later pass sees only the code that is compiled. Directive
expressions use the normal expression engine in its "conditional-compile" mode and are then
evaluated here, with comparisons giving 65535 for true.
"""

from __future__ import annotations

from dataclasses import dataclass

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.expr import Expr, Split
from stampgen.pbasic.lexer import CONST, DIRECTIVE, END, OPERATOR, PUNCT, SYMBOL, Element

MAX_CC_NESTING = 16
_IF_MAIN, _IF_ELSE, _SELECT = 0, 1, 2


@dataclass
class _CCBlock:
    kind: int
    element: int  # index of the #IF / #SELECT element
    cancel: int = 0  # 0 keep, 1 cancel, 2 cancel the rest (a #CASE was already taken)
    skip: int = 0  # start of the section being kept or cancelled
    expr_pos: int = 0  # #SELECT: start of its expression
    second: int = 0  # #SELECT: start of the second section to cancel


def evaluate(expr: Expr) -> int:
    """Run compiled expression items on a stack, as the tokenizer does for directives."""
    bits, n = expr.bits, expr.n
    pos = 0

    def take(width: int) -> int:
        nonlocal pos
        if width == 0 or pos + width > n:
            pos = n if width else pos
            return 0
        pos += width
        return (bits >> (n - pos)) & ((1 << width) - 1)

    stack: list[int] = []
    while pos < n:
        code = take(6)
        if code & 0x20:
            top = code & 0xF
            if take(1) == 0:
                stack.append(1 << top)
            else:
                stack.append((1 << top) + take(top) if top else 0)
        elif code in (oc.NEG, oc.NOT) and stack:
            stack[-1] = (-stack[-1] if code == oc.NEG else stack[-1] ^ 0xFFFF) & 0xFFFF
        elif len(stack) >= 2:
            b = stack.pop()
            a = stack.pop()
            stack.append(_binary(code, a, b))
        if pos < n:
            take(1)  # the "continue" bit between items
    return stack[0] if stack else 0


def _binary(code: int, a: int, b: int) -> int:
    if code == oc.ADD:
        return (a + b) & 0xFFFF
    if code == oc.SUB:
        return (a - b) & 0xFFFF
    if code == oc.MUL:
        return (a * b) & 0xFFFF
    if code == oc.DIV:
        return (a // b) & 0xFFFF if b else 0
    if code == oc.SHL:
        return (a << b) & 0xFFFF
    if code == oc.SHR:
        return (a >> b) & 0xFFFF
    if code == oc.AND:
        return a & b
    if code == oc.OR:
        return a | b
    if code == oc.XOR:
        return a ^ b
    truth = {oc.GE: a >= b, oc.LE: a <= b, oc.EQ: a == b, oc.NE: a != b, oc.GT: a > b,
             oc.LT: a < b}.get(code, False)
    return 0xFFFF if truth else 0


class ConditionalMixin:
    """CompileCCDirectives; mixed into the compiler (shares cursor, symbols, expression engine)."""

    elements: list[Element]
    cancelled: bytearray
    pos: int
    end: int
    last: Element
    symbols: dict[str, sy.Symbol]
    stack_idx: int
    op_stack: list[int]
    cc_mode: bool
    undef_declared: set[str]

    def get(self) -> Element:  # pragma: no cover - provided by the compiler
        raise NotImplementedError

    def peek(self) -> Element:  # pragma: no cover
        raise NotImplementedError

    def more(self) -> bool:  # pragma: no cover
        raise NotImplementedError

    def fail(self, code: int) -> PBasicError:  # pragma: no cover
        raise NotImplementedError

    def cancel(self, first: int, last: int) -> None:  # pragma: no cover
        raise NotImplementedError

    def get_end(self) -> bool:  # pragma: no cover
        raise NotImplementedError

    def check_symbol_room(self) -> None:  # pragma: no cover
        raise NotImplementedError

    def _machine(self, out: Expr, cond: bool, pin_const: bool,
                 split: Split | None = None) -> None:  # pragma: no cover
        raise NotImplementedError

    # ---- helpers ---------------------------------------------------------------------------------
    def _void(self, first: int, last: int) -> None:
        """Cancel first..last, and the end after it when an end (or nothing) comes before."""
        self.cancel(first, last)
        nxt = last + 1
        if nxt < self.end and self.elements[nxt].kind == END:
            k = first - 1
            while k > -1 and self.cancelled[k]:
                k -= 1
            if k == -1 or self.elements[k].kind == END:
                self.cancel(nxt, nxt)

    def _cc_expression(self, split: Split | None = None) -> Expr:
        self.stack_idx = 0
        self.op_stack = []
        out = Expr()
        self.cc_mode = True
        try:
            self._machine(out, cond=True, pin_const=False, split=split)
        finally:
            self.cc_mode = False
        return out

    def _is_directive(self, e: Element, name: str) -> bool:
        return e.kind == DIRECTIVE and e.value == name

    def _skip_rest_of_line(self) -> None:
        while self.more():
            if self.get().kind == END:
                return

    # ---- the pass --------------------------------------------------------------------------------
    def compile_conditionals(self) -> None:
        """Process every #directive in order, cancelling the code that is left out."""
        self.undef_declared = set()
        els = self.elements
        for k in range(self.end - 1):
            nxt = els[k + 1]
            if (els[k].kind == SYMBOL and els[k].value not in self.symbols
                    and nxt.kind == SYMBOL and nxt.value in ("DATA", "VAR", "CON", "PIN")):
                self.undef_declared.add(str(els[k].value))
        stack: list[_CCBlock] = []
        counts = [0, 0]  # open #IFs, open #SELECTs
        self.pos = 0
        while self.more():
            e = self.get()
            if e.kind != DIRECTIVE or e.value == "#THEN":
                continue
            name = e.value
            here = self.pos - 1
            cancelling = bool(stack) and stack[-1].cancel != 0
            if name == "#IF":
                if counts[0] == MAX_CC_NESTING:
                    raise self.fail(197)
                block = _CCBlock(_IF_MAIN, here)
                value = evaluate(self._cc_expression())
                if not self._is_directive(self.get(), "#THEN"):
                    raise self.fail(190)
                self._void(block.element, self.pos - 1)
                block.cancel = 0 if value else 1
                block.skip = self.pos
                stack.append(block)
                counts[0] += 1
            elif name == "#ELSE":
                if counts[0] == 0:
                    raise self.fail(193)
                top = stack[-1]
                if top.kind == _SELECT:
                    raise self.fail(223)
                if top.kind != _IF_MAIN:
                    raise self.fail(200)
                top.kind = _IF_ELSE
                if top.cancel == 0:
                    top.skip = here
                self._void(top.skip, self.pos - 1)
                top.cancel ^= 1
                top.skip = self.pos
            elif name == "#ENDIF":
                if counts[0] == 0:
                    raise self.fail(194)
                top = stack[-1]
                if top.kind == _SELECT:
                    raise self.fail(223)
                if top.cancel == 0:
                    top.skip = here
                self._void(top.skip, self.pos - 1)
                stack.pop()
                counts[0] -= 1
            elif name == "#DEFINE":
                if cancelling:
                    self._skip_rest_of_line()
                    continue
                sym_el = self.get()
                sym = self.symbols.get(sym_el.value) if sym_el.kind == SYMBOL else None  # type: ignore[arg-type]
                if sym_el.kind == SYMBOL and sym is None and sym_el.value in self.undef_declared:
                    raise self.fail(123)
                if not (sym_el.kind == SYMBOL and (sym is None or sym[0] == sy.DEFINE)):
                    raise self.fail(196)
                if sym is None:
                    self.check_symbol_room()
                value = 0xFFFF
                if self.peek().kind != END:
                    eq = self.get()
                    if not (eq.kind == OPERATOR and eq.value == "="):
                        raise self.fail(150)
                    value = evaluate(self._cc_expression())
                self.symbols[str(sym_el.value)] = (sy.DEFINE, value)
                self.get_end()
                self.cancel(here, self.pos - 1)
            elif name == "#ERROR":
                if cancelling:
                    self._skip_rest_of_line()
                    continue
                self._user_error(e)
            elif name == "#SELECT":
                if counts[1] == MAX_CC_NESTING:
                    raise self.fail(218)
                stack.append(_CCBlock(_SELECT, here, cancel=1, expr_pos=self.pos))
                counts[1] += 1
                self._cc_resolve()
                if self.get().kind != END:
                    raise self.fail(129)
                if not self._is_directive(self.get(), "#CASE"):
                    raise self.fail(219)
                self.pos -= 1
            elif name == "#CASE":
                if counts[1] == 0:
                    raise self.fail(220)
                top = stack[-1]
                if top.kind != _SELECT:
                    raise self.fail(222)
                self._cc_case(top)
            elif name == "#ENDSELECT":
                if counts[1] == 0:
                    raise self.fail(221)
                top = stack[-1]
                if top.kind != _SELECT:
                    raise self.fail(222)
                if top.cancel == 0:
                    top.second = here
                if top.second > 0:
                    self._void(top.element, top.skip)
                    self._void(top.second, self.pos - 1)
                else:
                    self._void(top.element, self.pos - 1)
                stack.pop()
                counts[1] -= 1
        if stack:
            top = stack[-1]
            e = self.elements[top.element]
            raise PBasicError(192 if top.kind == _SELECT else 191, e.start, e.length)

    def _user_error(self, directive: Element) -> None:
        """#ERROR "text": error 199 carrying the text, spanning the directive to the text."""
        chars = []
        while self.more():
            e = self.get()
            if e.kind != CONST:
                raise self.fail(198)
            chars.append(chr(int(e.value) & 0xFF))  # type: ignore[call-overload]
            e = self.get()
            if not (e.kind == END or (e.kind == PUNCT and e.value == ",")):
                raise self.fail(130)
            if e.kind == END:
                break
        last = self.last
        raise PBasicError(199, directive.start, last.start + last.length - 1 - directive.start,
                          text="".join(chars))

    def _cc_resolve(self) -> None:
        """Validate a #SELECT expression the way Parallax does (constants and '-' only)."""
        while True:
            e = self.get()
            if (e.kind == OPERATOR and e.value in ("+", "-", "*", "/", "&", "|", "^", "<<", ">>",
                                                   "//", "*/", "**")):
                e = self.get()
            sym = self.symbols.get(e.value) if e.kind == SYMBOL else None  # type: ignore[arg-type]
            ok = e.kind == CONST or (sym is not None and sym[0] in (
                sy.CON, sy.PIN, sy.DEFINE, sy.DOLLAR, sy.MODULE))
            if not ok:
                if not (e.kind == SYMBOL and sym is None):
                    raise self.fail(225)
                if e.value in self.undef_declared:
                    raise self.fail(195)
            nxt = self.peek()
            if nxt.kind == OPERATOR and nxt.value in ("<<", ">>", "&", "|", "^", "+", "-", "*",
                                                      "/"):
                self.get()
                continue
            return

    def _cc_case(self, top: _CCBlock) -> None:
        if top.cancel == 0:
            top.second = self.pos - 1
            top.cancel = 2
        e = self.get()
        if e.kind == SYMBOL and e.value == "ELSE":
            raise self.fail(224)
        case_else = self._is_directive(e, "#ELSE")
        value = 0
        if not case_else:
            self.pos -= 1
            previous: Expr | None = None
            while True:
                start = self.pos
                t = self.get()
                while self.more() and not (t.kind == PUNCT and t.value == ","
                                           or t.kind == SYMBOL and t.value == "TO"
                                           or t.kind == END):
                    t = self.get()
                self.pos = top.expr_pos
                if t.kind == SYMBOL and t.value == "TO":
                    low = self._cc_expression(Split(start, oc.GE))
                    if not (self.get().kind == SYMBOL and self.last.value == "TO"):
                        raise self.fail(152)
                    second = self.pos
                    self.pos = top.expr_pos
                    high = self._cc_expression(Split(second, oc.LE))
                    cond = Expr()
                    cond.extend(low)
                    cond.extend(high)
                    cond.item(oc.AND)
                else:
                    cond = self._cc_expression(Split(start, oc.EQ))
                if previous is not None:
                    joined = Expr()
                    joined.extend(previous)
                    joined.extend(cond)
                    joined.item(oc.OR)
                    cond = joined
                sep = self.get()
                if sep.kind == PUNCT and sep.value == ",":
                    previous = cond
                    continue
                break
            if sep.kind != END:
                raise self.fail(130)
            self.pos -= 1
            value = evaluate(cond)
        if top.cancel == 1 and (value != 0 or case_else):
            if self.more() and self.get().kind != END:
                self.pos -= 1
            top.skip = self.pos - 1
            top.cancel = 0
