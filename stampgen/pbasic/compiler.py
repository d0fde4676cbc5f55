"""The statement compiler (tokens.md §4, §5.2): elements -> the program bit stream.

Each instruction pushes its arguments as expression items (``1 item``) and then emits ``0 opcode``
with any inline fields. Blocks (IF, FOR, DO, SELECT) become explicit IF/GOTO/NEXT instructions
whose forward addresses are reserved and patched when the block closes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.bitstream import MAX_PROGRAM_BITS, BitStream
from stampgen.pbasic.declarations import DeclarationMixin
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.expr import COMPARISONS, Expr, ExpressionMixin, VarRef, const_item
from stampgen.pbasic.lexer import (
    CONST,
    END,
    END_HARD,
    END_SOFT,
    OPERATOR,
    PUNCT,
    SYMBOL,
    Element,
    _char_value,
)

MAX_NESTING = 16
MAX_GOSUBS = 255


@dataclass
class Block:
    """An open IF / FOR / DO / SELECT, with the addresses still to be patched."""

    kind: str
    keyword: Element
    exits: list[int] = field(default_factory=list)  # GOTO fields patched at the block end
    skip: int | None = None  # the pending 'false' jump (IF/CASE) or DO's UNTIL/WHILE exit
    top: int = 0  # loop start address (DO, FOR)
    single_line: bool = False
    has_else: bool = False
    elseifs: int = 0
    for_pos: int = 0  # FOR: element index just after the FOR keyword
    do_cond: bool = False  # DO had WHILE/UNTIL
    select_pos: int = 0  # SELECT: element index of the selector expression
    cases: int = 0
    statements: int = 0  # statements since the last CASE
    case_else: bool = False


class Compiler(ExpressionMixin, DeclarationMixin):
    """Compiles one program; use :func:`stampgen.pbasic.tokenize` rather than this class."""

    def __init__(self, source: str, elements: list[Element], lang250: bool,
                 symbols: dict[str, sy.Symbol]) -> None:
        self.source = source
        last = elements[-1]
        self.elements = elements + [Element(END, END_HARD, last.start, last.length)] * 4
        self.last = len(elements) - 1
        self.pos = 0
        self.lang250 = lang250
        self.symbols = symbols
        self.stack_idx = 0
        self.bits = BitStream()
        self.eeprom = bytearray(2048)
        self.flags = bytearray(2048)
        self.var_counts = [0, 0, 0, 0]
        self.debug = False
        self.blocks: list[Block] = []
        self.gosub_id = 0
        self.pending: list[tuple[int, Element]] = []  # forward label fields
        self.statements = 0
        self._handlers: dict[str, Callable[[Element], None]] = {
            name[4:].upper(): getattr(self, name) for name in dir(self) if name.startswith("_st_")
        }

    # ---- element cursor ------------------------------------------------------------------------
    def get(self) -> Element:
        e = self.elements[self.pos]
        self.pos += 1
        return e

    def unget(self) -> None:
        self.pos -= 1

    def peek(self) -> Element:
        return self.elements[self.pos]

    def keyword(self, e: Element) -> str | None:
        """The keyword an element is, if it is one."""
        if e.kind != SYMBOL:
            return None
        sym = self.symbols.get(e.value)  # type: ignore[arg-type]
        return str(sym[1]) if sym is not None and sym[0] == sy.KEYWORD else None

    def is_punct(self, e: Element, ch: str) -> bool:
        return e.kind == PUNCT and e.value == ch

    def expect(self, ch: str, code: int) -> Element:
        e = self.get()
        if not (e.kind == PUNCT and e.value == ch):
            raise PBasicError(code, e.start, e.length)
        return e

    def comma(self) -> None:
        self.expect(",", 133)

    def end_of_statement(self) -> bool:
        """The statement must end here (else 129); True for a hard end (line end)."""
        e = self.get()
        if e.kind == END:
            return bool(int(e.value) & END_HARD)  # type: ignore[call-overload]
        if self._single_line_if() and self.keyword(e) in ("ELSE", "ELSEIF"):
            self.unget()
            return False
        raise PBasicError(129, e.start, e.length)

    def _single_line_if(self) -> bool:
        return bool(self.blocks) and self.blocks[-1].kind == "IF" and self.blocks[-1].single_line

    # ---- emitting ------------------------------------------------------------------------------
    def op(self, code: int) -> None:
        """``0`` + 6-bit opcode."""
        self.bits.write(code, 7)

    def push(self, expr: Expr) -> None:
        """``1 X(e)``: push an expression in the main stream."""
        self.bits.write(1, 1)
        self.bits.write(expr.bits, expr.n)

    def push_const(self, value: int) -> None:
        code, payload, width = const_item(value)
        self.bits.write((0x40 | code) << width | payload, 7 + width)

    def inline(self, expr: Expr) -> None:
        """``X(e) 0``: an inline expression read by the instruction itself."""
        self.bits.write(expr.bits, expr.n)
        self.bits.write(0, 1)

    def write_ref(self, ref: VarRef) -> None:
        """``Wr(v)``: the write item (after any index items), closed by 0."""
        out = Expr()
        ref.write_into(out)
        self.inline(out)

    def next_address(self) -> None:
        """NX: an address field holding the address right after itself."""
        self.bits.address(self.bits.length + 14)

    def reserve(self) -> int:
        return self.bits.reserve_address()

    def patch_here(self, pos: int) -> None:
        self.bits.patch(pos, self.bits.length)

    def label_target(self, e: Element) -> None:
        """A 14-bit field for a label: known now, or patched once the label is defined."""
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if sym is not None and sym[0] == sy.LABEL:
            self.bits.address(int(sym[1]))  # type: ignore[call-overload]
        elif e.kind == SYMBOL and sym is None:
            self.pending.append((self.reserve(), e))
        else:
            raise PBasicError(148, e.start, e.length)

    def get_label(self) -> Element:
        e = self.get()
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if not (e.kind == SYMBOL and (sym is None or sym[0] == sy.LABEL)):
            raise PBasicError(148, e.start, e.length)
        return e

    def push_label(self, e: Element) -> None:
        """Lbl(L): a label pushed as a constant (``1 101110 1`` + address field)."""
        self.bits.write(0b11011101, 8)
        self.label_target(e)

    # ---- variable targets ----------------------------------------------------------------------
    def target(self, preset: int) -> VarRef:
        """A variable to write (a PIN writes OUTp); error 135 if it is not a variable."""
        e = self.get()
        return self.target_from(e, preset)

    def target_from(self, e: Element, preset: int) -> VarRef:
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if sym is None or sym[0] not in (sy.VAR, sy.PIN):
            raise PBasicError(135, e.start, e.length)
        self.stack_idx = preset
        if sym[0] == sy.PIN:
            sym = (sy.VAR, (oc.SIZE_BIT, int(sym[1]) + 16))  # type: ignore[call-overload]
        return self.variable_ref(e, sym)

    def read_expr(self, ref: VarRef) -> Expr:
        out = Expr()
        ref.read_into(out)
        return out

    # ---- the program ---------------------------------------------------------------------------
    def compile(self) -> None:
        """All passes after the directives and conditional compilation (tokens.md §6.1)."""
        decl = self.find_declarations()
        done: set[int] = set()
        if self.lang250:
            self.declare_constants(decl["PIN"], "PIN", False, done)
        self.declare_constants(decl["CON"], "CON", False, done)
        self.declare_data(decl["DATA"], final=False)
        self.declare_constants(decl["CON"], "CON", True, done)
        if self.lang250:
            self.declare_constants(decl["PIN"], "PIN", True, done)
        self.declare_data(decl["DATA"], final=True)
        self.declare_variables(decl["VAR"])
        gosubs = 0
        for e in self.elements[: self.last + 1]:
            if e.kind == SYMBOL and e.value == "GOSUB":
                gosubs += 1
                if gosubs > MAX_GOSUBS:
                    raise PBasicError(145, e.start, e.length)
        self.bits.address(14 * (gosubs + 1))
        self.bits.write(0, 14 * gosubs)
        self.pos = 0
        self.statements_loop()
        if self.blocks:
            b = self.blocks[-1]
            code = {"IF": 168, "FOR": 169, "DO": 170, "SELECT": 184}[b.kind]
            raise PBasicError(code, b.keyword.start, b.keyword.length)
        for pos, e in self.pending:
            sym = self.symbols.get(e.value)  # type: ignore[arg-type]
            if sym is None or sym[0] != sy.LABEL:
                raise PBasicError(111, e.start, e.length)
            self.bits.patch(pos, int(sym[1]))  # type: ignore[call-overload]
        if self.statements:
            self.op(oc.OP_END)
            if self.bits.length > MAX_PROGRAM_BITS:
                raise PBasicError(127, 0, 0)
        else:
            self.bits = BitStream()

    def statements_loop(self) -> None:
        while self.pos <= self.last:
            e = self.get()
            if e.kind == END:
                if int(e.value) & END_HARD:  # type: ignore[call-overload]
                    self._close_single_line_ifs()
                continue
            if self.declaration_kind(self.pos - 1):
                while self.get().kind != END:
                    pass
                continue
            self.statement(e)

    def _close_single_line_ifs(self) -> None:
        while self.blocks and self.blocks[-1].kind == "IF" and self.blocks[-1].single_line:
            b = self.blocks.pop()
            self._finish_if(b)

    def statement(self, e: Element) -> None:
        """One statement starting with element *e*; consumes its end element."""
        blocks = self.blocks
        if blocks and blocks[-1].kind == "SELECT" and blocks[-1].cases == 0:
            if self.keyword(e) != "CASE":
                raise PBasicError(179, e.start, e.length)
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if e.kind == SYMBOL and (sym is None or sym[0] == sy.LABEL):
            self._label(e, sym)
            return
        kw = str(sym[1]) if sym is not None and sym[0] == sy.KEYWORD else None
        if kw not in ("CASE", "ENDSELECT") and kw is not None or sym is not None and sym[0] in (
                sy.VAR, sy.PIN):
            if blocks and blocks[-1].kind == "SELECT":
                blocks[-1].statements += 1
        if sym is not None and sym[0] in (sy.VAR, sy.PIN):
            self.statements += 1
            self._let(e)
        elif kw is not None and kw in self._handlers:
            self.statements += 1
            self._handlers[kw](e)
        else:
            raise PBasicError(149, e.start, e.length)
        if self.bits.length > MAX_PROGRAM_BITS:
            raise PBasicError(127, e.start, e.length)

    def _label(self, e: Element, sym: sy.Symbol | None) -> None:
        nxt = self.peek()
        if self.lang250:
            if not (nxt.kind == END and int(nxt.value) & END_SOFT):  # type: ignore[call-overload]
                raise PBasicError(174, e.start, e.length)
        elif nxt.kind != END:
            raise PBasicError(129, nxt.start, nxt.length)
        if sym is not None:
            raise PBasicError(117, e.start, e.length)
        self.symbols[str(e.value)] = (sy.LABEL, self.bits.length)
        hard = self.end_of_statement()
        if hard:
            self._close_single_line_ifs()

    def _finish(self) -> None:
        """End of a simple statement; a hard end closes single-line IFs."""
        if self.end_of_statement():
            self._close_single_line_ifs()

    # ---- assignment ----------------------------------------------------------------------------
    def _let(self, e: Element) -> None:
        ref = self.target_from(e, 1)
        eq = self.get()
        if not (eq.kind == OPERATOR and eq.value == "="):
            raise PBasicError(150, eq.start, eq.length)
        value = self.value_expr(0)
        self.push(value)
        out = Expr()
        ref.write_into(out)
        self.push(out)
        self.op(oc.OP_DONE)
        self._finish()

    # ---- simple instructions -------------------------------------------------------------------
    def _simple(self, code: int) -> None:
        self.op(code)
        self._finish()

    def _st_end(self, e: Element) -> None:
        self._simple(oc.OP_END)

    def _st_stop(self, e: Element) -> None:
        self._simple(oc.OP_STOP)

    def _st_return(self, e: Element) -> None:
        self._simple(oc.OP_RETURN)

    def _pin_op(self, code: int) -> None:
        self.push(self.value_expr(0, pin_const=True))
        self.op(code)
        self._finish()

    def _st_high(self, e: Element) -> None:
        self._pin_op(oc.OP_HIGH)

    def _st_low(self, e: Element) -> None:
        self._pin_op(oc.OP_LOW)

    def _st_toggle(self, e: Element) -> None:
        self._pin_op(oc.OP_TOGGLE)

    def _st_input(self, e: Element) -> None:
        self._pin_op(oc.OP_INPUT)

    def _st_output(self, e: Element) -> None:
        self._pin_op(oc.OP_OUTPUT)

    def _st_reverse(self, e: Element) -> None:
        self._pin_op(oc.OP_REVERSE)

    def _st_pause(self, e: Element) -> None:
        self.push(self.value_expr(0))
        self.op(oc.OP_PAUSE)
        self._finish()

    def _st_nap(self, e: Element) -> None:
        self.push(self.value_expr(0))
        self.op(oc.OP_NAP)
        self.next_address()
        self._finish()

    def _st_sleep(self, e: Element) -> None:
        self.push(self.value_expr(0))
        self.op(oc.OP_SLEEP)
        self.next_address()
        self._finish()

    def _st_pulsout(self, e: Element) -> None:
        pin = self.value_expr(1, pin_const=True)
        self.comma()
        dur = self.value_expr(0)
        self.push(dur)
        self.push(pin)
        self.op(oc.OP_PULSOUT)
        self._finish()

    def _pin_arg_var(self, code: int) -> None:
        pin = self.value_expr(1, pin_const=True)
        self.comma()
        arg = self.value_expr(0)
        self.comma()
        ref = self.target(1)
        self.push(arg)
        self.push(pin)
        self.op(code)
        self.write_ref(ref)
        self._finish()

    def _st_pulsin(self, e: Element) -> None:
        self._pin_arg_var(oc.OP_PULSIN)

    def _st_rctime(self, e: Element) -> None:
        self._pin_arg_var(oc.OP_RCTIME)

    def _st_count(self, e: Element) -> None:
        self._pin_arg_var(oc.OP_COUNT)

    def _st_pwm(self, e: Element) -> None:
        pin = self.value_expr(2, pin_const=True)
        self.comma()
        duty = self.value_expr(0)
        self.comma()
        cycles = self.value_expr(1)
        self.push(duty)
        self.push(cycles)
        self.push(pin)
        self.op(oc.OP_PWM)
        self._finish()

    def _st_freqout(self, e: Element) -> None:
        args = [self.value_expr(0, pin_const=True)]
        self.comma()
        args.append(self.value_expr(1))
        self.comma()
        args.append(self.value_expr(2))
        if self.is_punct(self.peek(), ","):
            self.get()
            args.append(self.value_expr(3))
        for a in args:
            self.push(a)
        self.op(oc.OP_FREQOUT2 if len(args) == 4 else oc.OP_FREQOUT1)
        self._finish()

    def _key_list(self, preset: int, code_list: int = 121) -> list[Expr]:
        """``[e, e, ...]``: value expressions, each compiled at *preset*."""
        self.expect("[", code_list)
        items = []
        while True:
            items.append(self.value_expr(preset))
            e = self.get()
            if self.is_punct(e, "]"):
                return items
            if not self.is_punct(e, ","):
                raise PBasicError(134, e.start, e.length)

    def _list_inline(self, items: list[Expr]) -> None:
        """L{E0(e)}: each element, then 1 if another follows or 0 after the last."""
        for k, item in enumerate(items):
            self.inline(item)
            self.bits.write(1 if k < len(items) - 1 else 0, 1)

    def _st_dtmfout(self, e: Element) -> None:
        pin = self.value_expr(0, pin_const=True)
        self.comma()
        on = off = None
        if not self.is_punct(self.peek(), "["):
            on = self.value_expr(2)
            self.comma()
            off = self.value_expr(1)
            self.comma()
        keys = self._key_list(3)
        self.push(pin)
        if on is None or off is None:
            self.push_const(50)
            self.push_const(200)
        else:
            self.push(off)
            self.push(on)
        self.op(oc.OP_DTMFOUT)
        self._list_inline(keys)
        self._finish()

    def _st_xout(self, e: Element) -> None:
        mpin = self.value_expr(0, pin_const=True)
        self.comma()
        zpin = self.value_expr(1, pin_const=True)
        self.comma()
        self.expect("[", 121)
        items = []
        while True:
            item = self.value_expr(2)
            self.expect("\\", 118)
            key = self.value_expr(3)
            cycles = None
            if self.is_punct(self.peek(), "\\"):
                self.get()
                cycles = self.value_expr(3)
            item.item(*const_item(16))
            item.item(oc.MOD)
            item.extend(key)
            item.item(*const_item(16))
            item.item(oc.MUL)
            item.item(oc.ADD)
            if cycles is None:
                item.item(*const_item(2))
            else:
                item.extend(cycles)
            item.item(oc.NOT)
            items.append(item)
            sep = self.get()
            if self.is_punct(sep, "]"):
                break
            if not self.is_punct(sep, ","):
                raise PBasicError(134, sep.start, sep.length)
        self.push(mpin)
        self.push(zpin)
        self.op(oc.OP_XOUT)
        self._list_inline(items)
        self._finish()

    def _shift(self, code: int, shift_in: bool) -> None:
        dpin = self.value_expr(1, pin_const=True)
        self.comma()
        cpin = self.value_expr(2, pin_const=True)
        self.comma()
        mode = self.value_expr(0)
        self.comma()
        self.expect("[", 121)
        items: list[tuple[Expr, Expr | VarRef]] = []
        while True:
            value: Expr | VarRef = self.target(5) if shift_in else self.value_expr(4)
            bits: Expr | None = None
            if self.is_punct(self.peek(), "\\"):
                self.get()
                bits = self.value_expr(3)
            items.append((bits if bits is not None else _const(8), value))
            sep = self.get()
            if self.is_punct(sep, "]"):
                break
            if not self.is_punct(sep, ","):
                raise PBasicError(134, sep.start, sep.length)
        self.push(mode)
        self.push(dpin)
        self.push(cpin)
        self.op(code)
        for k, (bits_expr, value) in enumerate(items):
            out = Expr()
            out.extend(bits_expr)
            if isinstance(value, VarRef):
                out.item(*const_item(0))
                self.inline(out)
                self.write_ref(value)
            else:
                out.extend(value)
                self.inline(out)
            self.bits.write(1 if k < len(items) - 1 else 0, 1)
        self._finish()

    def _st_shiftout(self, e: Element) -> None:
        self._shift(oc.OP_SHIFTOUT, False)

    def _st_shiftin(self, e: Element) -> None:
        self._shift(oc.OP_SHIFTIN, True)

    def _st_button(self, e: Element) -> None:
        pin = self.value_expr(5, pin_const=True)
        self.comma()
        down = self.value_expr(0)
        self.comma()
        delay = self.value_expr(1)
        self.comma()
        rate = self.value_expr(2)
        self.comma()
        var_pos = self.pos
        read = self.target(4)
        after = self.pos
        self.pos = var_pos
        write = self.target(1)
        self.pos = after
        self.comma()
        target_state = self.value_expr(3)
        self.comma()
        label = self.get_label()
        for a in (down, delay, rate, target_state, self.read_expr(read), pin):
            self.push(a)
        self.op(oc.OP_BUTTON)
        self.write_ref(write)
        self.label_target(label)
        self._finish()

    def _st_random(self, e: Element) -> None:
        var_pos = self.pos
        read = self.target(0)
        after = self.pos
        self.pos = var_pos
        write = self.target(1)
        self.pos = after
        self.push(self.read_expr(read))
        self.op(oc.OP_RANDOM)
        self.write_ref(write)
        self._finish()

    # ---- READ / WRITE (tokens.md §4.5) ---------------------------------------------------------
    def _offset(self, loc: Expr, k: int) -> Expr:
        out = Expr()
        out.extend(loc)
        if k:
            out.item(*const_item(k))
            out.item(oc.ADD)
        return out

    def _word_keyword(self) -> bool:
        e = self.peek()
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if sym is not None and sym[0] == sy.SIZE and sym[1] == oc.SIZE_WORD and self.lang250:
            self.get()
            return True
        return False

    def _st_read(self, e: Element) -> None:
        loc = self.value_expr(0)
        self.comma()
        k = 0
        while True:
            if self._word_keyword():
                ve = self.get()
                sym = self.lookup(ve) if ve.kind == SYMBOL else None
                ref = self.target_from(ve, 1)
                if sym is None or sym[0] != sy.VAR or ref.size != oc.SIZE_WORD or (
                        self.elements[self.pos - 1] is not ve and ref.index is None):
                    raise PBasicError(173, ve.start, ve.length)
                high = _high_byte(ref)
                for off, r in ((0, ref), (1, high)):
                    self.push(self._offset(loc, k + off))
                    self.op(oc.OP_READ)
                    self.next_address()
                    self.write_ref(r)
                k += 2
            else:
                ve = self.peek()
                sym = self.lookup(ve) if ve.kind == SYMBOL else None
                if sym is not None and sym[0] == sy.SIZE:
                    raise PBasicError(172, ve.start, ve.length)
                ref = self.target(1)
                self.push(self._offset(loc, k))
                self.op(oc.OP_READ)
                self.next_address()
                self.write_ref(ref)
                k += 1
            if self.lang250 and self.is_punct(self.peek(), ","):
                self.get()
                continue
            break
        self._finish()

    def _st_write(self, e: Element) -> None:
        loc = self.value_expr(1)
        self.comma()
        k = 0
        while True:
            if self._word_keyword():
                value = self.value_expr(0)
                high = Expr()
                high.extend(value)
                high.item(*const_item(8))
                high.item(oc.SHR)
                for off, v in ((0, value), (1, high)):
                    self.push(v)
                    self.push(self._offset(loc, k + off))
                    self.op(oc.OP_WRITE)
                    self.next_address()
                k += 2
            else:
                value = self.value_expr(0)
                self.push(value)
                self.push(self._offset(loc, k))
                self.op(oc.OP_WRITE)
                self.next_address()
                k += 1
            if self.lang250 and self.is_punct(self.peek(), ","):
                self.get()
                continue
            break
        self._finish()

    # ---- LOOKUP / LOOKDOWN ---------------------------------------------------------------------
    def _st_lookup(self, e: Element) -> None:
        index = self.value_expr(0)
        self.comma()
        items = self._key_list(2)
        self.comma()
        ref = self.target(1)
        self.push(index)
        self.op(oc.OP_LOOKUP)
        self._list_inline(items)
        self.write_ref(ref)
        self._finish()

    def _st_lookdown(self, e: Element) -> None:
        value = self.value_expr(0)
        self.comma()
        cmp = oc.EQ
        nxt = self.peek()
        if nxt.kind == OPERATOR and nxt.value in COMPARISONS:
            self.get()
            cmp = COMPARISONS[str(nxt.value)]
        items = self._key_list(3, 121 if cmp != oc.EQ or nxt.kind == PUNCT else 143)
        self.comma()
        ref = self.target(1)
        self.push(value)
        self.op(oc.OP_LOOKDOWN)
        self.bits.write(cmp - 24, 3)
        self._list_inline(items)
        self.write_ref(ref)
        self._finish()

    # ---- jumps ---------------------------------------------------------------------------------
    def _st_goto(self, e: Element) -> None:
        label = self.get_label()
        self.op(oc.OP_GOTO)
        self.label_target(label)
        self._finish()

    def _st_gosub(self, e: Element) -> None:
        label = self.get_label()
        self.gosub_id += 1
        self.op(oc.OP_GOSUB)
        self.bits.write(self.gosub_id, 8)
        self.label_target(label)
        self.bits.patch(14 * self.gosub_id, self.bits.length)
        self._finish()

    def _label_list(self, bracketed: bool) -> list[Element]:
        labels = []
        while True:
            labels.append(self.get_label())
            sep = self.get()
            if bracketed and self.is_punct(sep, "]"):
                return labels
            if self.is_punct(sep, ","):
                continue
            if not bracketed and sep.kind == END:
                self.unget()
                return labels
            raise PBasicError(134 if bracketed else 130, sep.start, sep.length)

    def _branch_list(self, labels: list[Element]) -> None:
        for k, label in enumerate(labels):
            self.label_target(label)
            self.bits.write(1 if k < len(labels) - 1 else 0, 1)

    def _st_branch(self, e: Element) -> None:
        index = self.value_expr(0)
        self.comma()
        self.expect("[", 121)
        labels = self._label_list(True)
        self.push(index)
        self.op(oc.OP_BRANCH)
        self._branch_list(labels)
        self._finish()

    def _st_on(self, e: Element) -> None:
        index = self.value_expr(0)
        kw_el = self.get()
        kw = self.keyword(kw_el)
        if kw not in ("GOTO", "GOSUB"):
            raise PBasicError(185, kw_el.start, kw_el.length)
        labels = self._label_list(False)
        if kw == "GOSUB":
            self.gosub_id += 1
            self.op(oc.OP_GOSUB)
            self.bits.write(self.gosub_id, 8)
            self.next_address()
        self.push(index)
        self.op(oc.OP_BRANCH)
        self._branch_list(labels)
        if kw == "GOSUB":
            self.op(oc.OP_RETURN)
            self.bits.patch(14 * self.gosub_id, self.bits.length)
        self._finish()

    # ---- IF (tokens.md §4.4) -------------------------------------------------------------------
    def _st_if(self, e: Element) -> None:
        cond = self.cond_expr(0)
        then = self.get()
        if self.keyword(then) != "THEN":
            raise PBasicError(151, then.start, then.length)
        nxt = self.peek()
        nsym = self.lookup(nxt) if nxt.kind == SYMBOL else None
        classic = nxt.kind == SYMBOL and (nsym is None or nsym[0] == sy.LABEL)
        if not self.lang250:
            if not classic:
                raise PBasicError(148, nxt.start, nxt.length)
        elif not classic and self.keyword(nxt) == "GOTO":
            after = self.elements[self.pos + 1]
            asym = self.lookup(after) if after.kind == SYMBOL else None
            if after.kind == SYMBOL and (asym is None or asym[0] == sy.LABEL) and \
                    self.elements[self.pos + 2].kind == END:
                self.get()
                classic = True
        if classic:
            label = self.get()
            self.push(cond)
            self.op(oc.OP_IF)
            self.label_target(label)
            self._finish()
            return
        if len([b for b in self.blocks if b.kind == "IF"]) >= MAX_NESTING:
            raise PBasicError(158, e.start, e.length)
        block = Block("IF", e)
        self._if_jumps(block, cond)
        if nxt.kind == END:
            self.blocks.append(block)
            self.end_of_statement()
        else:
            block.single_line = True
            self.blocks.append(block)

    def _if_jumps(self, block: Block, cond: Expr) -> None:
        """``P(c) OP(If) A(M) OP(Goto) A(S)`` with M right after; S is patched later."""
        self.push(cond)
        self.op(oc.OP_IF)
        m = self.reserve()
        self.op(oc.OP_GOTO)
        block.skip = self.reserve()
        self.patch_here(m)

    def _innermost(self, kind: str, e: Element, none_code: int) -> Block:
        """The innermost open block, which must be *kind* (else Parallax's mismatch errors)."""
        if not any(b.kind == kind for b in self.blocks):
            raise PBasicError(none_code, e.start, e.length)
        top = self.blocks[-1]
        if top.kind != kind:
            code = {"IF": 161, "FOR": 176, "DO": 177, "SELECT": 182}[top.kind]
            raise PBasicError(code, e.start, e.length)
        return top

    def _st_else(self, e: Element) -> None:
        if not self.blocks or self.blocks[-1].kind != "IF":
            raise PBasicError(159, e.start, e.length)
        block = self.blocks[-1]
        if block.has_else:
            raise PBasicError(159, e.start, e.length)
        block.has_else = True
        self.op(oc.OP_GOTO)
        exit_pos = self.reserve()
        if block.skip is not None:
            self.patch_here(block.skip)
        block.skip = exit_pos
        if not block.single_line:
            self.end_of_statement()

    def _st_elseif(self, e: Element) -> None:
        if not self.blocks or self.blocks[-1].kind != "IF":
            raise PBasicError(228, e.start, e.length)
        block = self.blocks[-1]
        if block.has_else:
            raise PBasicError(230, e.start, e.length)
        block.elseifs += 1
        if block.elseifs > MAX_NESTING:
            raise PBasicError(229, e.start, e.length)
        self.op(oc.OP_GOTO)
        block.exits.append(self.reserve())
        if block.skip is not None:
            self.patch_here(block.skip)
        cond = self.cond_expr(0)
        then = self.get()
        if self.keyword(then) != "THEN":
            raise PBasicError(151, then.start, then.length)
        self._if_jumps(block, cond)
        if not block.single_line:
            self.end_of_statement()

    def _finish_if(self, block: Block) -> None:
        for pos in block.exits:
            self.patch_here(pos)
        if block.skip is not None:
            self.patch_here(block.skip)

    def _st_endif(self, e: Element) -> None:
        block = self._innermost("IF", e, 160)
        self.blocks.pop()
        self._finish_if(block)
        self._finish()

    # ---- FOR / NEXT ----------------------------------------------------------------------------
    def _for_line(self, presets: tuple[int, int, int, int, int]) -> tuple[
            VarRef, VarRef, Expr, Expr, Expr | None]:
        """Parse ``v = a TO b {STEP s}`` from the cursor: (read v, write v, a, b, s)."""
        read_p, write_p, start_p, end_p, step_p = presets
        var_pos = self.pos
        read = self.target(read_p)
        self.pos = var_pos
        write = self.target(write_p)
        eq = self.get()
        if not (eq.kind == OPERATOR and eq.value == "="):
            raise PBasicError(150, eq.start, eq.length)
        start = self.value_expr(start_p)
        to = self.get()
        if self.keyword(to) != "TO":
            raise PBasicError(152, to.start, to.length)
        end = self.value_expr(end_p)
        step = None
        nxt = self.peek()
        if self.keyword(nxt) == "STEP":
            self.get()
            step = self.value_expr(step_p)
        elif nxt.kind != END:
            raise PBasicError(131, nxt.start, nxt.length)
        return read, write, start, end, step

    def _st_for(self, e: Element) -> None:
        if sum(1 for b in self.blocks if b.kind == "FOR") >= MAX_NESTING:
            raise PBasicError(146, e.start, e.length)
        block = Block("FOR", e, for_pos=self.pos)
        _, write, start, _, _ = self._for_line((1, 1, 0, 0, 0))
        self.push(start)
        out = Expr()
        write.write_into(out)
        self.push(out)
        self.op(oc.OP_DONE)
        block.top = self.bits.length
        self.blocks.append(block)
        self._finish()

    def _st_next(self, e: Element) -> None:
        block = self._innermost("FOR", e, 132)
        after = self.pos
        self.pos = block.for_pos
        # NEXT's presets, in source order of the FOR line: var read 2 / write 3, start 1, end 0,
        # step 3 (tokens.md §2.6)
        read, write, start, end, step = self._for_line((2, 3, 1, 0, 3))
        self.pos = after
        self.blocks.pop()
        self.push(end)
        self.push(start)
        self.op(oc.OP_NEXT)
        inline = Expr()
        read.read_into(inline)
        inline.extend(step if step is not None else _const(1))
        self.inline(inline)
        self.write_ref(write)
        self.bits.address(block.top)
        for pos in block.exits:
            self.patch_here(pos)
        self._finish()

    # ---- DO / LOOP / EXIT ----------------------------------------------------------------------
    def _st_do(self, e: Element) -> None:
        if sum(1 for b in self.blocks if b.kind == "DO") >= MAX_NESTING:
            raise PBasicError(163, e.start, e.length)
        block = Block("DO", e, top=self.bits.length)
        nxt = self.get()
        kw = self.keyword(nxt)
        if kw in ("WHILE", "UNTIL"):
            block.do_cond = True
            cond = self.cond_expr(0)
            self.push(cond)
            self.op(oc.OP_IF)
            if kw == "WHILE":
                m = self.reserve()
                self.op(oc.OP_GOTO)
                block.skip = self.reserve()
                self.patch_here(m)
            else:
                block.skip = self.reserve()
        elif nxt.kind != END:
            raise PBasicError(166, nxt.start, nxt.length)
        else:
            self.unget()
        self.blocks.append(block)
        self._finish()

    def _st_loop(self, e: Element) -> None:
        block = self._innermost("DO", e, 164)
        nxt = self.get()
        kw = self.keyword(nxt)
        if kw in ("WHILE", "UNTIL"):
            if block.do_cond:
                raise PBasicError(165, nxt.start, nxt.length)
            cond = self.cond_expr(0)
            self.push(cond)
            self.op(oc.OP_IF)
            if kw == "WHILE":
                self.bits.address(block.top)
            else:
                block.skip = self.reserve()
                self.op(oc.OP_GOTO)
                self.bits.address(block.top)
        elif nxt.kind != END:
            raise PBasicError(166, nxt.start, nxt.length)
        else:
            self.unget()
            self.op(oc.OP_GOTO)
            self.bits.address(block.top)
        self.blocks.pop()
        if block.skip is not None:
            self.patch_here(block.skip)
        for pos in block.exits:
            self.patch_here(pos)
        self._finish()

    def _st_exit(self, e: Element) -> None:
        loop = next((b for b in reversed(self.blocks) if b.kind in ("FOR", "DO")), None)
        if loop is None:
            raise PBasicError(167, e.start, e.length)
        if len(loop.exits) >= MAX_NESTING:
            raise PBasicError(171, e.start, e.length)
        self.op(oc.OP_GOTO)
        loop.exits.append(self.reserve())
        self._finish()

    # ---- SELECT / CASE -------------------------------------------------------------------------
    def _st_select(self, e: Element) -> None:
        if sum(1 for b in self.blocks if b.kind == "SELECT") >= MAX_NESTING:
            raise PBasicError(178, e.start, e.length)
        block = Block("SELECT", e, select_pos=self.pos)
        self.value_expr(0)
        self._finish()
        self.blocks.append(block)

    def _selector(self, preset: int) -> Expr:
        block = self.blocks[-1]
        after = self.pos
        self.pos = block.select_pos
        out = self.value_expr(preset)
        self.pos = after
        return out

    def _st_case(self, e: Element) -> None:
        if not self.blocks or self.blocks[-1].kind != "SELECT":
            if any(b.kind == "SELECT" for b in self.blocks):
                code = {"IF": 161, "FOR": 176, "DO": 177}[self.blocks[-1].kind]
                raise PBasicError(code, e.start, e.length)
            raise PBasicError(180, e.start, e.length)
        block = self.blocks[-1]
        if block.cases and block.statements == 0:
            raise PBasicError(226, e.start, e.length)
        if block.case_else:
            raise PBasicError(159, e.start, e.length)
        if block.cases:
            self.op(oc.OP_GOTO)
            if len(block.exits) >= MAX_NESTING:
                raise PBasicError(181, e.start, e.length)
            block.exits.append(self.reserve())
            if block.skip is not None:
                self.patch_here(block.skip)
                block.skip = None
        block.cases += 1
        block.statements = 0
        nxt = self.peek()
        if self.keyword(nxt) == "ELSE":
            self.get()
            block.case_else = True
            self._finish()
            return
        cond = Expr()
        part = 0
        while True:
            base = 1 if part else 0
            nxt = self.peek()
            if nxt.kind == OPERATOR and nxt.value in COMPARISONS:
                self.get()
                value = self.value_expr(base + 1)
                cond.extend(self._selector(base))
                cond.extend(value)
                cond.item(COMPARISONS[str(nxt.value)])
            else:
                low = self.value_expr(base + 1)
                if self.keyword(self.peek()) == "TO":
                    self.get()
                    high = self.value_expr(base + 2)
                    cond.extend(self._selector(base))
                    cond.extend(low)
                    cond.item(oc.GE)
                    cond.extend(self._selector(base + 1))
                    cond.extend(high)
                    cond.item(oc.LE)
                    cond.item(oc.AND)
                else:
                    cond.extend(self._selector(base))
                    cond.extend(low)
                    cond.item(oc.EQ)
            if part:
                cond.item(oc.OR)
            part += 1
            if self.is_punct(self.peek(), ","):
                self.get()
                continue
            break
        self.push(cond)
        self.op(oc.OP_IF)
        m = self.reserve()
        self.op(oc.OP_GOTO)
        block.skip = self.reserve()
        self.patch_here(m)
        self._finish()

    def _st_endselect(self, e: Element) -> None:
        block = self._innermost("SELECT", e, 183)
        if block.cases and block.statements == 0:
            raise PBasicError(226, e.start, e.length)
        self.blocks.pop()
        if block.skip is not None:
            self.patch_here(block.skip)
        for pos in block.exits:
            self.patch_here(pos)
        self._finish()

    # ---- DEBUG / SEROUT output items (tokens.md §4.2) ------------------------------------------
    def _text_items(self, text: str) -> list[Expr]:
        return [_const(_char_value(ch)) for ch in text]

    def _source_text(self, first: int, last: int) -> str:
        a = self.elements[first]
        b = self.elements[last]
        return self.source[a.start : b.start + b.length]

    def _byte_var(self, preset: int) -> tuple[VarRef, int, int]:
        """STR/WAITSTR's variable; returns (ref, first element, last element)."""
        first = self.pos
        e = self.get()
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if sym is None or sym[0] != sy.VAR or not (sym[1][0] & 2):  # type: ignore[index]
            raise PBasicError(136, e.start, e.length)
        self.stack_idx = preset
        ref = self.variable_ref(e, sym)
        if not (ref.size & 2):
            raise PBasicError(136, e.start, e.length)
        return ref, first, self.pos - 1

    def output_item(self) -> list[Expr]:
        """One DEBUG/SEROUT item as its E0 expressions (several for the ``?`` forms)."""
        e = self.get()
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if self.is_punct(e, "?"):
            sym = (sy.FORMATTER, ("NUM", oc.formatter_word(10, None, False, False)))
            self.unget()
        if sym is None or sym[0] != sy.FORMATTER:
            self.unget()
            return [self.value_expr(1)]
        kind, word = sym[1]  # type: ignore[misc]
        if kind == "NUM":
            question = self.is_punct(self.peek(), "?")
            if question:
                self.get()
            first = self.pos
            value = self.value_expr(1)
            out = _const(word | (oc.FMT_INDICATED if question and (word & 15) != 6 else 0))
            out.extend(value)
            if not question:
                return [out]
            text = self._source_text(first, self.pos - 1)
            return self._text_items(text + " = ") + [out, _const(13)]
        if kind == "ASC":
            self.expect("?", 116)
            first = self.pos
            value = self.value_expr(1)
            text = self._source_text(first, self.pos - 1)
            return self._text_items(text + ' = "') + [value, _const(34), _const(13)]
        if kind == "STR":
            question = self.is_punct(self.peek(), "?")
            if question:
                self.get()
            ref, first, last = self._byte_var(1)
            if self.is_punct(self.peek(), "\\"):
                self.get()
                length = self.value_expr(1)
                out = _const(ref.address)
                out.extend(length)
            else:
                out = _const(ref.address | oc.STR_NO_LENGTH)
                out.item(*const_item(32))
            if not question:
                return [out]
            text = self._source_text(first, last)
            return self._text_items(text + ' = "') + [out, _const(34), _const(13)]
        if kind == "REP":
            char = self.value_expr(0)
            self.expect("\\", 118)
            count = self.value_expr(2)
            char.item(*const_item(oc.REP_MARK))
            char.extend(count)
            return [char]
        self.unget()
        return [self.value_expr(1)]

    def output_sequence(self, bracketed: bool) -> None:
        """``outseq``: the items, each E0 and followed by 1 (more) or 0 (last)."""
        items: list[Expr] = []
        while True:
            items.extend(self.output_item())
            sep = self.get()
            if self.is_punct(sep, ","):
                continue
            if bracketed:
                if self.is_punct(sep, "]"):
                    break
                raise PBasicError(134, sep.start, sep.length)
            self.unget()
            break
        self._list_inline(items)

    def _st_debug(self, e: Element) -> None:
        self.debug = True
        self.push_const(oc.DEBUG_BAUD)
        self.push_const(oc.DEBUG_PIN)
        self.op(oc.OP_SEROUT_NOFLOW)
        self.output_sequence(False)
        self._finish()

    def _st_serout(self, e: Element) -> None:
        pin = self.value_expr(3, pin_const=True)
        flow = None
        if self.is_punct(self.peek(), "\\"):
            self.get()
            flow = self.value_expr(4, pin_const=True)
        self.comma()
        baud = self.value_expr(2)
        self.comma()
        extra = None
        timeout_label = None
        if not self.is_punct(self.peek(), "["):
            extra = self.value_expr(1)
            self.comma()
            if not self.is_punct(self.peek(), "["):
                timeout_label = self.get_label()
                self.comma()
        self.expect("[", 121)
        if timeout_label is not None:
            self.push_label(timeout_label)
        if extra is not None:
            self.push(extra)
        self.push(baud)
        self.push(pin)
        if flow is not None:
            self.push(flow)
        self.op(oc.OP_SEROUT_FLOW if flow is not None else oc.OP_SEROUT_NOFLOW)
        self.output_sequence(True)
        self._finish()

    # ---- SERIN / DEBUGIN input items (tokens.md §4.3) ------------------------------------------
    def input_item(self) -> None:
        e = self.get()
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if sym is None or sym[0] != sy.FORMATTER:
            ref = self.target_from(e, 1)
            self.bits.write(0, 1)
            self.write_ref(ref)
            return
        kind, word = sym[1]  # type: ignore[misc]
        out: Expr
        if kind in ("NUM", "INNUM"):
            ref = self.target(1)
            out = _const(word)
            out.item(*const_item(0))
            self.bits.write(1, 1)
            self.inline(out)
            self.write_ref(ref)
            return
        if kind == "STR":
            ref, _, _ = self._byte_var(1)
            self.expect("\\", 118)
            length = self.value_expr(2)
            if self.is_punct(self.peek(), "\\"):
                self.get()
                out = self.value_expr(0)
                out.item(*const_item(ref.address | oc.STR_NO_LENGTH))
            else:
                out = Expr()
                out.item(*const_item(ref.address))
            out.extend(length)
        elif kind == "SKIP":
            count = self.value_expr(1)
            out = _const(oc.SKIP_MARK)
            out.extend(count)
        elif kind == "WAITSTR":
            ref, _, _ = self._byte_var(1)
            if self.is_punct(self.peek(), "\\"):
                self.get()
                length = self.value_expr(1)
                out = _const(ref.address | oc.WAITSTR_LEN_MARK)
                out.extend(length)
            else:
                out = _const(ref.address | oc.WAITSTR_MARK)
                out.item(*const_item(32))
        elif kind == "WAIT":
            self.expect("(", 119)
            values: list[Expr] = []
            while True:
                if len(values) >= 6:
                    bad = self.peek()
                    raise PBasicError(147, bad.start, bad.length)
                values.append(self.value_expr(5 - len(values)))
                sep = self.get()
                if self.is_punct(sep, ")"):
                    break
                if not self.is_punct(sep, ","):
                    raise PBasicError(120, sep.start, sep.length)
            out = Expr()
            for v in reversed(values):
                out.extend(v)
            out.item(*const_item(oc.WAIT_MARK))
            out.item(*const_item(len(values)))
        else:
            ref = self.target_from(e, 1)
            self.bits.write(0, 1)
            self.write_ref(ref)
            return
        self.bits.write(1, 1)
        self.inline(out)

    def input_sequence(self, bracketed: bool) -> None:
        while True:
            self.input_item()
            sep = self.get()
            if self.is_punct(sep, ","):
                self.bits.write(1, 1)
                continue
            self.bits.write(0, 1)
            if bracketed:
                if self.is_punct(sep, "]"):
                    break
                raise PBasicError(134, sep.start, sep.length)
            self.unget()
            break

    def _st_debugin(self, e: Element) -> None:
        self.debug = True
        self.push_const(1)
        self.push_const(oc.DEBUG_BAUD)
        self.push_const(oc.DEBUG_PIN)
        self.op(oc.OP_SERIN_NOFLOW)
        self.input_sequence(False)
        self._finish()

    def _st_serin(self, e: Element) -> None:
        pin = self.value_expr(4, pin_const=True)
        flow = None
        if self.is_punct(self.peek(), "\\"):
            self.get()
            flow = self.value_expr(5, pin_const=True)
        self.comma()
        baud = self.value_expr(3)
        self.comma()
        parity_label = timeout_label = None
        timeout = None
        if not self.is_punct(self.peek(), "["):
            nxt = self.peek()
            nsym = self.lookup(nxt) if nxt.kind == SYMBOL else None
            if nxt.kind == SYMBOL and (nsym is None or nsym[0] == sy.LABEL):
                parity_label = self.get()
                self.comma()
            if not self.is_punct(self.peek(), "["):
                timeout = self.value_expr(2)
                self.comma()
                timeout_label = self.get_label()
                self.comma()
        self.expect("[", 121)
        if parity_label is not None:
            self.push_label(parity_label)
        if timeout_label is not None and timeout is not None:
            self.push_label(timeout_label)
            self.push(timeout)
        elif parity_label is not None:
            self.push_const(0)
            self.push_const(1)
        else:
            self.push_const(1)
        self.push(baud)
        self.push(pin)
        if flow is not None:
            self.push(flow)
        self.op(oc.OP_SERIN_FLOW if flow is not None else oc.OP_SERIN_NOFLOW)
        self.input_sequence(True)
        self._finish()


def _const(value: int) -> Expr:
    out = Expr()
    out.item(*const_item(value))
    return out


def _high_byte(ref: VarRef) -> VarRef:
    """``w.HIGHBYTE`` of a word reference; an index i becomes ``(i) 2 *`` (tokens.md §4.5)."""
    index = None
    if ref.index is not None:
        index = Expr()
        index.extend(ref.index)
        index.item(*const_item(2))
        index.item(oc.MUL)
    return VarRef(oc.SIZE_BYTE, ref.address * 2 + 1, index, ref.element)


__all__ = ["CONST", "Compiler"]
