"""Conditional compilation (PBASIC 2.5, tokens.md §7.3): #DEFINE, #IF/#ELSE/#ENDIF,
#SELECT/#CASE/#ENDSELECT and #ERROR.

The pass runs right after the lexer, before any declaration, and *drops* elements: the sections
that are not chosen and the directive lines themselves. Every later pass then sees only the
code that is compiled, as if the directives had never been there.

Model: every #IF or #SELECT opens a :class:`_Frame`. A frame knows whether the section being
read now is kept, and where that section began. At a section boundary (#ELSE, #ENDIF, #CASE,
#ENDSELECT) a skipped section is dropped from its beginning through the boundary's line; a kept
one loses only the directive line. A #SELECT keeps at most one #CASE body: everything from the
#SELECT to the end of the chosen #CASE line, and from the next #CASE to the #ENDSELECT, goes.

Directive expressions are compiled by the normal expression engine in its conditional-compile
mode (fewer operators, #DEFINE'd names allowed, undefined names read 0), then evaluated here on
a small stack, comparisons giving 65535 for true.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.expr import Expr, ExpressionMixin, Split
from stampgen.pbasic.lexer import CONST, DIRECTIVE, END, OPERATOR, PUNCT, SYMBOL, Element

MAX_CC_NESTING = 16
# the operators a #SELECT selector may use between its operands (it is checked, not compiled)
_SELECTOR_OPERATORS = frozenset(("<<", ">>", "&", "|", "^", "+", "-", "*", "/"))
_SELECTOR_LEADING = _SELECTOR_OPERATORS | {"//", "*/", "**"}
_CONSTANT_KINDS = (sy.CON, sy.PIN, sy.DEFINE, sy.DOLLAR, sy.MODULE)


class _Mode(Enum):
    KEEP = "keep"  # the section being read is compiled
    SKIP = "skip"  # it is dropped (and a later #ELSE / #CASE may still be chosen)
    DONE = "done"  # #SELECT only: a #CASE was chosen already, drop every later one


@dataclass
class _Frame:
    """One open #IF or #SELECT."""

    is_select: bool
    opener: int  # element index of the #IF / #SELECT (errors 191/192 point at it)
    mode: _Mode
    section: int = 0  # #IF: first element of the section being read
    in_else: bool = False  # #IF: past its #ELSE
    selector: int = 0  # #SELECT: element index of its expression, re-read at every #CASE
    chosen_end: int = 0  # #SELECT: last element of the chosen #CASE line
    rest: int | None = None  # #SELECT: the first #CASE after the chosen body


_BINARY: dict[int, Callable[[int, int], int]] = {
    oc.ADD: lambda a, b: a + b,
    oc.SUB: lambda a, b: a - b,
    oc.MUL: lambda a, b: a * b,
    oc.DIV: lambda a, b: a // b if b else 0,  # Parallax's evaluator has no guard; never seen
    # 1.30 shifts a 32-bit C int on x86, where the count is taken mod 32 (F3)
    oc.SHL: lambda a, b: a << (b & 31),
    oc.SHR: lambda a, b: a >> (b & 31),
    oc.AND: lambda a, b: a & b,
    oc.OR: lambda a, b: a | b,
    oc.XOR: lambda a, b: a ^ b,
    oc.GE: lambda a, b: -(a >= b),
    oc.LE: lambda a, b: -(a <= b),
    oc.EQ: lambda a, b: -(a == b),
    oc.NE: lambda a, b: -(a != b),
    oc.GT: lambda a, b: -(a > b),
    oc.LT: lambda a, b: -(a < b),
}


def _zero(a: int, b: int) -> int:
    return 0


def evaluate(expr: Expr) -> int:
    """The value of a compiled directive expression (only constants and operators occur)."""
    text = format(expr.bits, f"0{expr.n}b") if expr.n else ""
    stack: list[int] = []
    pos = 0

    def take(width: int) -> int:
        nonlocal pos
        field = text[pos : pos + width]
        pos += width
        return int(field, 2) if len(field) == width and width else 0

    while pos < len(text):
        code = take(6)
        if code & oc.ITEM_CONST:
            top = code & 0xF
            if take(1) == 0:  # 0 or a power of two in one payload bit
                stack.append(1 << top)
            else:
                stack.append((1 << top) + take(top) if top else 0)
        elif code in (oc.NEG, oc.NOT):
            if stack:
                stack[-1] = -stack[-1] if code == oc.NEG else ~stack[-1]
                stack[-1] &= 0xFFFF
        elif len(stack) >= 2:  # the engine lets no other operator through in a directive
            right = stack.pop()
            stack[-1] = _BINARY.get(code, _zero)(stack[-1], right) & 0xFFFF
        pos += 1  # the 1 that joins this item to the next
    return stack[0] if stack else 0


def declared_names(elements: list[Element], symbols: dict[str, sy.Symbol]) -> set[str]:
    """Names a DATA/VAR/CON/PIN line will declare: a directive may not use or #DEFINE them."""
    keywords = ("DATA", "VAR", "CON", "PIN")
    return {
        str(e.value)
        for e, nxt in zip(elements, elements[1:], strict=False)
        if e.kind == SYMBOL and e.value not in symbols and nxt.kind == SYMBOL
        and nxt.value in keywords
    }


class ConditionalMixin(ExpressionMixin):
    """The conditional-compile pass; a base of the compiler (directive expressions)."""

    # ---- the pass -------------------------------------------------------------------------------
    def compile_conditionals(self) -> None:
        """Handle every directive in source order, dropping the code that is left out."""
        self.undef_declared = declared_names(self.elements[: self.end], self.symbols)
        self._frames: list[_Frame] = []
        handlers: dict[str, Callable[[int], None]] = {
            "#IF": self._cc_if, "#ELSE": self._cc_else, "#ENDIF": self._cc_endif,
            "#DEFINE": self._cc_define, "#ERROR": self._cc_error, "#SELECT": self._cc_select,
            "#CASE": self._cc_case, "#ENDSELECT": self._cc_endselect,
        }
        self.pos = 0
        while self.more():
            e = self.get()
            handler = handlers.get(str(e.value)) if e.kind == DIRECTIVE else None
            if handler is not None:  # a stray #THEN is simply passed over
                handler(self.pos - 1)
        if self._frames:
            top = self._frames[-1]
            e = self.elements[top.opener]
            raise PBasicError(192 if top.is_select else 191, e.start, e.length)

    # ---- helpers --------------------------------------------------------------------------------
    def _drop(self, first: int, last: int) -> None:
        """Drop elements first..last; also the end right after them when the dropped text began
        a line, so no empty statement (two ends in a row) is left behind."""
        self.cancel(first, last)
        after = last + 1
        if after < self.end and self.elements[after].kind == END:
            k = first - 1
            while k >= 0 and self.cancelled[k]:
                k -= 1
            if k < 0 or self.elements[k].kind == END:
                self.cancel(after, after)

    def _open(self, is_select: bool) -> int:
        """How many frames of this kind are open (error 197/218 at the 17th)."""
        count = sum(1 for f in self._frames if f.is_select == is_select)
        if count == MAX_CC_NESTING:
            raise self.fail(218 if is_select else 197)
        return count

    def _top(self, is_select: bool, none_code: int) -> _Frame:
        """The innermost frame, which must be of the given kind.

        *none_code* when no frame of that kind is open at all; 222/223 when the innermost one is
        of the other kind (Parallax asks for the closer it expects).
        """
        if not any(f.is_select == is_select for f in self._frames):
            raise self.fail(none_code)
        top = self._frames[-1]
        if top.is_select != is_select:
            raise self.fail(223 if top.is_select else 222)
        return top

    def _skipping(self) -> bool:
        """#DEFINE and #ERROR are ignored inside a section being dropped (innermost frame)."""
        return bool(self._frames) and self._frames[-1].mode is not _Mode.KEEP

    def _directive_expression(self, split: Split | None = None) -> Expr:
        self.stack_idx = 0
        self.op_stack = []
        out = Expr()
        self.cc_mode = True
        try:
            self._machine(out, cond=True, pin_const=False, split=split)
        finally:
            self.cc_mode = False
        return out

    def _skip_line(self) -> None:
        while self.more() and self.get().kind != END:
            pass

    # ---- #IF / #ELSE / #ENDIF -------------------------------------------------------------------
    def _cc_if(self, here: int) -> None:
        self._open(is_select=False)
        value = evaluate(self._directive_expression())
        then = self.get()
        if not (then.kind == DIRECTIVE and then.value == "#THEN"):
            raise self.fail(190)
        self._drop(here, self.pos - 1)
        mode = _Mode.KEEP if value else _Mode.SKIP
        self._frames.append(_Frame(False, here, mode, section=self.pos))

    def _close_section(self, frame: _Frame, here: int) -> None:
        """End the section being read at the directive *here* (through its last element)."""
        first = here if frame.mode is _Mode.KEEP else frame.section
        self._drop(first, self.pos - 1)

    def _cc_else(self, here: int) -> None:
        frame = self._top(is_select=False, none_code=193)
        if frame.in_else:
            raise self.fail(200)
        frame.in_else = True
        self._close_section(frame, here)
        frame.mode = _Mode.SKIP if frame.mode is _Mode.KEEP else _Mode.KEEP
        frame.section = self.pos

    def _cc_endif(self, here: int) -> None:
        frame = self._top(is_select=False, none_code=194)
        self._close_section(frame, here)
        self._frames.pop()

    # ---- #DEFINE / #ERROR -----------------------------------------------------------------------
    def _cc_define(self, here: int) -> None:
        """#DEFINE name {= expr}: a plain #DEFINE is 65535; redefining is allowed."""
        if self._skipping():
            self._skip_line()
            return
        name = self.get()
        sym = self.symbols.get(str(name.value)) if name.kind == SYMBOL else None
        if name.kind == SYMBOL and sym is None and name.value in self.undef_declared:
            raise self.fail(123)
        if not (name.kind == SYMBOL and (sym is None or sym[0] == sy.DEFINE)):
            raise self.fail(196)
        if sym is None:
            self.check_symbol_room()
        value = 0xFFFF
        if self.peek().kind != END:
            eq = self.get()
            if not (eq.kind == OPERATOR and eq.value == "="):
                raise self.fail(150)
            value = evaluate(self._directive_expression())
        self.symbols[str(name.value)] = (sy.DEFINE, value)
        self.get_end()
        self.cancel(here, self.pos - 1)

    def _cc_error(self, here: int) -> None:
        """#ERROR "text": error 199 carrying the text, spanning the directive to the text."""
        if self._skipping():
            self._skip_line()
            return
        directive = self.elements[here]
        chars = []
        while self.more():
            e = self.get()
            value = e.value if e.kind == CONST else self._error_constant(e)
            if value is None:
                raise self.fail(198)
            chars.append(chr(int(value) & 0xFF))  # type: ignore[call-overload]
            sep = self.get()
            if sep.kind == END:
                break
            if not (sep.kind == PUNCT and sep.value == ","):
                raise self.fail(130)
        last = self.last
        # 1.30 keeps the text as a C string: it ends at the first zero character (F2)
        text = "".join(chars).split("\x00", 1)[0]
        raise PBasicError(199, directive.start, last.start + last.length - 1 - directive.start,
                          text=text)

    def _error_constant(self, e: Element) -> object:
        """A built-in constant (CR, LF, CLS, MSBFIRST, ...) is a character for #ERROR too (F1);
        user CONs are not declared yet, and #DEFINE'd names, modules and $STAMP are refused."""
        sym = self.symbols.get(str(e.value)) if e.kind == SYMBOL else None
        return sym[1] if sym is not None and sym[0] == sy.CON else None

    # ---- #SELECT / #CASE / #ENDSELECT -----------------------------------------------------------
    def _cc_select(self, here: int) -> None:
        self._open(is_select=True)
        self._frames.append(_Frame(True, here, _Mode.SKIP, selector=self.pos))
        self._check_selector()
        if self.get().kind != END:
            raise self.fail(129)
        case = self.get()
        if not (case.kind == DIRECTIVE and case.value == "#CASE"):
            raise self.fail(219)
        self.pos -= 1

    def _check_selector(self) -> None:
        """The selector is only checked here, as a constant expression (error 225), and compiled
        against each #CASE value later."""
        divides = False
        while True:
            e = self.get()
            if e.kind == OPERATOR and e.value in _SELECTOR_LEADING:
                e = self.get()
            sym = self.symbols.get(str(e.value)) if e.kind == SYMBOL else None
            if not (e.kind == CONST or (sym is not None and sym[0] in _CONSTANT_KINDS)):
                if not (e.kind == SYMBOL and sym is None):
                    raise self.fail(225)
                if e.value in self.undef_declared:
                    raise self.fail(195)
            value = e.value if e.kind == CONST else sym[1] if sym is not None else 0
            if divides and value == 0:  # checked as a CON expression is (found by difffuzz)
                raise self.fail(113)
            nxt = self.peek()
            if not (nxt.kind == OPERATOR and nxt.value in _SELECTOR_OPERATORS):
                return
            divides = self.get().value == "/"

    def _case_part(self, frame: _Frame) -> Expr:
        """One comma-separated part of a #CASE: ``sel = v``, ``sel op v`` or ``lo TO hi``."""
        start = self.pos
        t = self.get()
        while self.more() and not (t.kind == PUNCT and t.value == ","
                                   or t.kind == SYMBOL and t.value == "TO" or t.kind == END):
            t = self.get()
        self.pos = frame.selector
        if not (t.kind == SYMBOL and t.value == "TO"):
            return self._directive_expression(Split(start, oc.EQ))
        low = self._directive_expression(Split(start, oc.GE))
        if not (self.get().kind == SYMBOL and self.last.value == "TO"):
            raise self.fail(152)
        high_start = self.pos
        self.pos = frame.selector
        high = self._directive_expression(Split(high_start, oc.LE))
        return _joined(low, high, oc.AND)

    def _cc_case(self, here: int) -> None:
        frame = self._top(is_select=True, none_code=220)
        if frame.mode is _Mode.KEEP:  # the body just read was chosen: drop all that follows
            frame.rest = here
            frame.mode = _Mode.DONE
        first = self.get()
        if first.kind == SYMBOL and first.value == "ELSE":
            raise self.fail(224)
        chosen = first.kind == DIRECTIVE and first.value == "#ELSE"
        if not chosen:
            self.pos -= 1
            cond = self._case_part(frame)
            sep = self.get()
            while sep.kind == PUNCT and sep.value == ",":
                cond = _joined(cond, self._case_part(frame), oc.OR)
                sep = self.get()
            if sep.kind != END:
                raise self.fail(130)
            self.pos -= 1
            chosen = evaluate(cond) != 0
        if frame.mode is _Mode.SKIP and chosen:
            if self.more() and self.get().kind != END:
                self.pos -= 1
            frame.chosen_end = self.pos - 1
            frame.mode = _Mode.KEEP

    def _cc_endselect(self, here: int) -> None:
        frame = self._top(is_select=True, none_code=221)
        if frame.mode is _Mode.KEEP:
            frame.rest = here
        if frame.rest is None:  # no #CASE was chosen
            self._drop(frame.opener, self.pos - 1)
        else:
            self._drop(frame.opener, frame.chosen_end)
            self._drop(frame.rest, self.pos - 1)
        self._frames.pop()


def _joined(left: Expr, right: Expr, op: int) -> Expr:
    """``left right op``: two compiled conditions combined by AND (a range) or OR (a list)."""
    out = Expr()
    out.extend(left)
    out.extend(right)
    out.item(op)
    return out
