"""The statement compiler (tokens.md §4, §5.2): elements -> the program bit stream.

Each instruction pushes its arguments as expression items (``1 item``) and then emits ``0 opcode``
with any inline fields. Blocks (IF, FOR, DO, SELECT) become explicit IF/GOTO/NEXT instructions
whose forward addresses are reserved and patched when the block closes. The order of checks
matters: only the first error found is reported, so it must be the one Parallax reports.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.bitstream import BitStream
from stampgen.pbasic.conditional import ConditionalMixin
from stampgen.pbasic.declarations import DeclarationMixin
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.expr import COMPARISONS, Expr, Split, const_item, constant_expr
from stampgen.pbasic.family import FamilyMixin
from stampgen.pbasic.lexer import (
    DIRECTIVE,
    END,
    END_HARD,
    OPERATOR,
    PUNCT,
    SYMBOL,
    Element,
    char_value,
)

MAX_NESTING = 16
MAX_EXITS = 16
MAX_GOSUBS = 255

# the error for a closer that does not match the innermost open block, and for a block left open
_MISMATCH = {"IF": 161, "FOR": 176, "DO": 177, "SELECT": 182}
_UNCLOSED = {"IF": 168, "FOR": 169, "DO": 170, "SELECT": 184}


@dataclass
class Block:
    """An open enhanced IF, FOR, DO or SELECT with the addresses still to be patched.

    A single-line IF (``IF c THEN st1 : st2 ELSE st3``) stays open until the hard line end.
    Right after its THEN or ELSE the next statement follows with no end element between them
    (*fresh*), so the statement compiler must not ask for one.
    """

    kind: str  # 'IF', 'FOR', 'DO' or 'SELECT'
    element: int  # element index of the opening keyword
    single: bool = False  # IF on one line
    in_else: bool = False  # IF past its ELSE
    fresh: bool = False  # single-line IF: right after THEN / ELSE
    skip: int = 0  # reserved field of the jump past the current branch or body (0 = none)
    jump: int = 0  # loop start address (FOR, DO)
    expr_pos: int = 0  # SELECT: element index of the selector expression
    exits: list[int] = field(default_factory=list)


def _cat(*parts: Expr) -> Expr:
    out = Expr()
    for p in parts:
        out.extend(p)
    return out


def _with_op(e: Expr, value: int, op: int) -> Expr:
    """``e value op`` (used for location + k and value >> 8)."""
    out = _cat(e)
    out.item(*const_item(value))
    out.item(op)
    return out


class Compiler(DeclarationMixin, ConditionalMixin, FamilyMixin):
    """Compiles one program; use :func:`stampgen.pbasic.tokenize` rather than this class."""

    def __init__(self, source: str, elements: list[Element], lang250: bool,
                 symbols: dict[str, sy.Symbol], module: int = oc.MODULE_BS2) -> None:
        self.source = source
        self.module = module
        self.end = len(elements)
        last = elements[-1]
        self.elements = elements + [Element(END, END_HARD, last.start, last.length)] * 8
        self.cancelled = bytearray(len(self.elements))
        # index of the first end element at or after each element (for skipping lines)
        self.next_end = [0] * len(self.elements)
        nxt = len(self.elements) - 1
        for k in range(len(self.elements) - 1, -1, -1):
            if self.elements[k].kind == END:
                nxt = k
            self.next_end[k] = nxt
        self.pos = 0
        self.last = elements[0]
        self.lang250 = lang250
        self.symbols = symbols
        self.builtin_len = len(symbols)
        self.stack_idx = 0
        self.paren_count = 0
        self.op_stack: list[int] = []
        self.cc_mode = False
        self.undef_declared: set[str] = set()
        self.bits = BitStream()
        self.eeprom = bytearray(2048)
        self.flags = bytearray(2048)
        self.var_counts = [0, 0, 0, 0]
        self.debug = False
        self.blocks: list[Block] = []
        self.counts = {"IF": 0, "FOR": 0, "DO": 0, "SELECT": 0}
        self.gosub_id = 0
        self.pending: list[tuple[int, Element]] = []  # forward label fields
        self.started = False
        self._low_byte = 2048  # lowest EEPROM byte the program has reached
        # source span of the DATA item that filled each EEPROM byte (error 124 reports one)
        self.data_spans: dict[int, tuple[int, int]] = {}
        self.data_span = (0, 0)
        self._handlers: dict[str, Callable[[Element], None]] = {
            name: getattr(self, method) for name, method in _HANDLER_NAMES.items()
        }

    # ---- element helpers -----------------------------------------------------------------------
    def is_punct(self, e: Element, ch: str) -> bool:
        return e.kind == PUNCT and e.value == ch

    def expect(self, ch: str, code: int) -> None:
        if not self.is_punct(self.get(), ch):
            raise self.fail(code)

    def comma(self) -> None:
        self.expect(",", 133)

    def check(self, ch: str) -> bool:
        """Skip an optional *ch* (``\\`` or ``?``); True if it was there."""
        if self.is_punct(self.peek(), ch):
            self.get()
            return True
        return False

    # ---- emitting ------------------------------------------------------------------------------
    def op(self, code: int) -> None:
        """``0`` + 6-bit opcode."""
        self.bits.write(code, 7)
        self._check_room()

    def push(self, expr: Expr) -> None:
        """``1 X(e)``: push an expression in the main stream."""
        self.bits.write(1, 1)
        self.bits.write(expr.bits, expr.n)
        self._check_room()

    def raw(self, expr: Expr) -> None:
        """``X(e)`` with no leading bit."""
        self.bits.write(expr.bits, expr.n)
        self._check_room()

    def bit(self, b: int) -> None:
        self.bits.write(b, 1)
        self._check_room()  # 1.30 checks every bit it enters: 127 at the element being read

    def emit(self, bits: int, width: int) -> None:
        """Raw bits, checked as 1.30's EnterEEPROM checks every call (127/124 positions)."""
        self.bits.write(bits, width)
        self._check_room()

    def emit_address(self, addr: int) -> None:
        """A known 14-bit address, checked; a forward one is reserved unchecked (:meth:`reserve`),
        as 1.30 only steps over it, so a field that overflows is found by the next write."""
        self.bits.address(addr)
        self._check_room()

    def push_const(self, value: int) -> None:
        self.push(constant_expr(value))

    def next_address(self) -> None:
        """NX: an address field holding the address right after itself."""
        self.emit_address(self.bits.length + 14)

    def reserve(self) -> int:
        return self.bits.reserve_address()

    def patch_here(self, pos: int) -> None:
        self.bits.patch(pos, self.bits.length)

    def address_enter(self) -> None:
        """A label's 14-bit address field; a label defined further down is patched at the end."""
        e = self.get()
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if sym is not None and sym[0] == sy.LABEL:
            self.emit_address(int(sym[1]))  # type: ignore[call-overload]
        elif e.kind == SYMBOL and sym is None:
            self.pending.append((self.reserve(), e))
        else:
            raise self.fail(148)

    def label_constant(self) -> None:
        """A label pushed as a constant (``1 101110 1`` + address field)."""
        self.emit(0xDD, 8)
        self.address_enter()

    def comma_or_bracket(self) -> bool:
        """List separator: bit 1 after ',' (False), bit 0 after the closing ']' (True); else 134."""
        e = self.get()
        if self.is_punct(e, ","):
            self.bit(1)
            return False
        if not self.is_punct(e, "]"):
            raise self.fail(134)
        self.bit(0)
        return True

    def nesting_error(self) -> PBasicError:
        return self.fail(_MISMATCH[self.blocks[-1].kind])

    def innermost(self, kind: str, none_code: int) -> Block:
        """The open block a closer (NEXT, LOOP, CASE, ENDSELECT) belongs to.

        *none_code* when no block of that kind is open; when another kind is innermost, the
        error asks for that block's own closer.
        """
        if self.counts[kind] == 0:
            raise self.fail(none_code)
        block = self.blocks[-1]
        if block.kind != kind:
            raise self.nesting_error()
        return block

    def skip_unless_true(self) -> int:
        """After ``OP(If)``: ``A(M) OP(Goto) A(S)`` with M right after A(S) (tokens.md §4.4).

        The IF jumps over the GOTO when its condition holds; otherwise the GOTO skips the
        branch. Returns the position of S, patched when the branch's end is known.
        """
        taken = self.reserve()
        self.op(oc.OP_GOTO)
        skip = self.reserve()
        self.patch_here(taken)
        return skip

    # ---- the program ---------------------------------------------------------------------------
    def compile(self) -> None:
        """All passes after the editor directives (tokens.md §6.1)."""
        if self.lang250 and any(e.kind == DIRECTIVE for e in self.elements):
            self.compile_conditionals()
        self.compile_constants("PIN", False)
        self.compile_constants("CON", False)
        self.compile_data(False)
        self.compile_constants("CON", True)
        self.compile_constants("PIN", True)
        self.compile_data(True)
        self.compile_variables(False)
        self.compile_variables(True)
        gosubs = 0
        for k in range(self.end):
            e = self.elements[k]
            if e.kind == SYMBOL and e.value == "GOSUB" and not self.cancelled[k]:
                gosubs += 1
                if gosubs > MAX_GOSUBS:
                    raise PBasicError(145, e.start, e.length)
        self.bits.address(14 * (gosubs + 1))
        self.bits.write(0, 14 * gosubs)
        self.pos = 0
        self.instructions()
        for pos, e in self.pending:
            sym = self.symbols.get(e.value)  # type: ignore[arg-type]
            if sym is None or sym[0] != sy.LABEL:
                raise PBasicError(111, e.start, e.length)
            self.bits.patch(pos, int(sym[1]))  # type: ignore[call-overload]
        if not self.started:
            self.bits = BitStream()

    def _check_room(self) -> None:
        """The program ran into DATA (124) or past the EEPROM (127), as bits are entered."""
        length = self.bits.length
        low = 2047 - (length - 1) // 8 if length else 2048
        if low < 0:
            raise self.fail(127)
        if low < self._low_byte:
            for b in range(self._low_byte - 1, low - 1, -1):  # in the order bytes are entered
                if self.flags[b] & 3 in (1, 2):
                    raise PBasicError(124, *self._clash_span(b))
            self._low_byte = low

    def _clash_span(self, byte: int) -> tuple[int, int]:
        """Where 1.30 points error 124 (F4): it reads its per-byte DATA spans at four times the
        clashing bit index, in a table of two words per byte, so at the span of the DATA byte
        whose address is twice that bit index; a byte no DATA item filled gives 0/0.

        Past the table (bit index 1024 and up) 1.30 reads unrelated memory; 0/0 is ours there.
        """
        address = 2 * 8 * (2047 - byte)
        return self.data_spans.get(address, (0, 0)) if address < 2048 else (0, 0)

    def instructions(self) -> None:
        """The statements (tokens.md §5.2), the final END, and blocks left open (2.5)."""
        while self.more():
            e = self.get()
            sym = self.lookup(e) if e.kind == SYMBOL else None
            if sym is not None and sym[0] == sy.LABEL:
                raise self.fail(117)
            if e.kind == SYMBOL and sym is None:
                self.check_symbol_room()
                self.symbols[str(e.value)] = (sy.LABEL, self.bits.length)
                if self.lang250:
                    nxt = self.peek()
                    if not (nxt.kind == END and nxt.value == 1):
                        raise PBasicError(174, e.start, e.length)
            else:
                self.started = True
                if sym is not None and sym[0] in (sy.VAR, sy.PIN):
                    self.unget()
                    self._let()
                else:
                    kw = str(sym[1]) if sym is not None and sym[0] == sy.KEYWORD else None
                    handler = self._handlers.get(kw) if kw else None
                    if handler is None:
                        raise self.fail(149)
                    handler(e)
            self._end_of_statement()
        if self.started:
            try:
                self.op(oc.OP_END)
            except PBasicError as exc:
                if exc.code != 127:
                    raise
                # 1.30 enters the final END past its last element, where the element still
                # current is the last one that is not a line end (found by difffuzz)
                kept = [x for k, x in enumerate(self.elements[: self.end])
                        if x.kind != END and not self.cancelled[k]]
                last = kept[-1] if kept else self.last
                raise PBasicError(127, last.start, last.length) from None
        if self.lang250 and self.blocks:
            b = self.blocks[-1]
            e = self.elements[b.element]
            raise PBasicError(_UNCLOSED[b.kind], e.start, e.length)

    def _end_of_statement(self) -> None:
        top = self.blocks[-1] if self.blocks else None
        if self.counts["IF"] == 0 or top is None or not top.single:
            self.get_end()
        elif top.fresh:
            top.fresh = False  # the statement right after THEN / ELSE: no end element
        elif top.in_else or self.keyword(self.peek()) not in ("ELSE", "ELSEIF"):
            if not self.get_end():  # the hard line end closes a single-line IF
                self._close_if()

    def _close_if(self) -> None:
        b = self.blocks.pop()
        for pos in b.exits:
            self.patch_here(pos)
        if b.skip:
            self.patch_here(b.skip)
        self.counts["IF"] -= 1

    # ---- assignment ----------------------------------------------------------------------------
    def _let(self) -> None:
        """``var = value`` -> P(value) P(write var) OP(Done) (tokens.md §4.1)."""
        write = self.read_write(1, True)
        e = self.get()
        if not (e.kind == OPERATOR and e.value == "="):
            raise self.fail(150)
        self.push(self.value(0))
        self.push(write.expr)
        self.op(oc.DONE_BY_MODULE[self.module])

    # ---- simple instructions -------------------------------------------------------------------
    def _st_end(self, e: Element) -> None:
        self.op(oc.OP_END)

    def _st_stop(self, e: Element) -> None:
        self.op(oc.OP_STOP)

    def _st_return(self, e: Element) -> None:
        self.op(oc.OP_RETURN)

    def _pin_op(self, code: int) -> None:
        self.push(self.value(0, pin_const=True))
        self.op(code)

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
        self.push(self.value(0))
        self.op(oc.OP_PAUSE)

    def _st_nap(self, e: Element) -> None:
        self.push(self.value(0))
        self.op(oc.OP_NAP)
        self.next_address()

    def _st_sleep(self, e: Element) -> None:
        self.push(self.value(0))
        self.op(oc.OP_SLEEP)
        self.next_address()

    def _st_pulsout(self, e: Element) -> None:
        pin = self.value(1, pin_const=True)
        self.comma()
        self.push(self.value(0))
        self.push(pin)
        self.op(oc.OP_PULSOUT)

    def _pin_arg_var(self, code: int) -> None:
        """PULSIN / RCTIME / COUNT pin, value, variable."""
        pin = self.value(1, pin_const=True)
        self.comma()
        self.push(self.value(0))
        self.push(pin)
        self.comma()
        self.op(code)
        write = self.read_write(self.stack_idx, True)
        self.raw(write.expr)
        self.bit(0)

    def _st_pulsin(self, e: Element) -> None:
        self._pin_arg_var(oc.OP_PULSIN)

    def _st_rctime(self, e: Element) -> None:
        self._pin_arg_var(oc.OP_RCTIME)

    def _st_count(self, e: Element) -> None:
        self._pin_arg_var(oc.OP_COUNT)

    def _st_pwm(self, e: Element) -> None:
        pin = self.value(2, pin_const=True)
        self.comma()
        self.push(self.value(0))
        self.comma()
        self.push(self.value(1))
        self.push(pin)
        self.op(oc.OP_PWM)

    def _st_freqout(self, e: Element) -> None:
        self.push(self.value(0, pin_const=True))
        self.comma()
        self.push(self.value(1))
        self.comma()
        self.push(self.value(2))
        if self.is_punct(self.peek(), ","):
            self.get()
            self.push(self.value(3))
            self.op(oc.OP_FREQOUT2)
        else:
            self.op(oc.OP_FREQOUT1)

    def _st_dtmfout(self, e: Element) -> None:
        self.push(self.value(0, pin_const=True))
        self.comma()
        if self.is_punct(self.peek(), "["):
            self.push_const(50)
            self.push_const(200)
        else:
            on = self.value(2)
            self.comma()
            self.push(self.value(1))
            self.comma()
            self.push(on)
        self.op(oc.OP_DTMFOUT)
        self.expect("[", 121)
        while True:
            self.raw(self.value(3))
            self.bit(0)
            if self.comma_or_bracket():
                break

    def _st_xout(self, e: Element) -> None:
        self.push(self.value(0, pin_const=True))
        self.comma()
        self.push(self.value(1, pin_const=True))
        self.comma()
        self.op(oc.OP_XOUT)
        self.expect("[", 121)
        while True:
            self.raw(self.value(2))
            self.expect("\\", 118)
            self.push_const(16)
            self.emit(0x40 | oc.MOD, 7)
            self.push(self.value(3))
            self.push_const(16)
            self.emit(0x40 | oc.MUL, 7)
            self.emit(0x40 | oc.ADD, 7)
            if self.check("\\"):
                self.push(self.value(3))
            else:
                self.push_const(2)
            self.emit(0x40 | oc.NOT, 7)
            self.bit(0)
            if self.comma_or_bracket():
                break

    def _shift_head(self, code: int) -> None:
        dpin = self.value(1, pin_const=True)
        self.comma()
        cpin = self.value(2, pin_const=True)
        self.comma()
        self.push(self.value(0))
        self.comma()
        self.push(dpin)
        self.push(cpin)
        self.op(code)
        self.expect("[", 121)

    def _st_shiftout(self, e: Element) -> None:
        self._shift_head(oc.OP_SHIFTOUT)
        while True:
            value = self.value(4)
            self.raw(self.value(3) if self.check("\\") else constant_expr(8))
            self.push(value)
            self.bit(0)
            if self.comma_or_bracket():
                break

    def _st_shiftin(self, e: Element) -> None:
        self._shift_head(oc.OP_SHIFTIN)
        while True:
            write = self.read_write(5, True)
            self.raw(self.value(3) if self.check("\\") else constant_expr(8))
            self.push_const(0)
            self.bit(0)
            self.raw(write.expr)
            self.bit(0)
            if self.comma_or_bracket():
                break

    def _st_button(self, e: Element) -> None:
        pin = self.value(5, pin_const=True)
        self.comma()
        self.push(self.value(0))
        self.comma()
        self.push(self.value(1))
        self.comma()
        self.push(self.value(2))
        self.comma()
        start = self.pos
        read = self.read_write(4, False)
        self.pos = start
        write = self.read_write(1, True)
        self.comma()
        self.push(self.value(3))
        self.comma()
        self.push(read.expr)
        self.push(pin)
        self.op(oc.OP_BUTTON)
        self.raw(write.expr)
        self.bit(0)
        self.address_enter()

    def _st_random(self, e: Element) -> None:
        start = self.pos
        self.push(self.read_write(0, False).expr)
        self.op(oc.OP_RANDOM)
        self.pos = start
        self.raw(self.read_write(1, True).expr)
        self.bit(0)

    # ---- READ / WRITE (tokens.md §4.5) ---------------------------------------------------------
    def _size_switch(self, code: int) -> bool:
        """2.5's optional WORD before an item; another size word is error *code*."""
        if not self.lang250:
            return False
        e = self.peek()
        sym = self.lookup(e) if e.kind == SYMBOL else None
        if sym is None or sym[0] != sy.SIZE:
            return False
        self.get()
        if sym[1] != oc.SIZE_WORD:
            raise self.fail(code)
        return True

    def _list_end(self) -> None:
        """After a READ/WRITE list: in 2.5 anything but an end is error 130."""
        if self.lang250 and self.peek().kind != END:
            self.get()
            raise self.fail(130)

    def _st_read(self, e: Element) -> None:
        loc = self.value(0)
        self.push(loc)
        self.op(oc.OP_READ)
        self.comma()
        k = 0
        while True:
            self.next_address()
            word = self._size_switch(172)
            var_start = self.pos
            write = self.read_write(1, True)
            self.raw(write.expr)
            self.bit(0)
            if word:
                after = self.pos
                self.pos = var_start
                ve = self.get()
                vsym = self.lookup(ve) if ve.kind == SYMBOL else None
                if vsym is None or vsym[0] != sy.VAR or vsym[1][0] != oc.SIZE_WORD:  # type: ignore[index]
                    raise self.fail(173)
                if self.is_punct(self.get(), "."):
                    m = self.get()
                    raise PBasicError(173, ve.start, m.start + m.length - ve.start)
                self.pos = after
                k += 1
                self.push(_with_op(loc, k, oc.ADD))
                self.op(oc.OP_READ)
                self.next_address()
                self.raw(write.high_byte_write())
                self.bit(0)
            k += 1
            if self.lang250 and self.is_punct(self.peek(), ","):
                self.push(_with_op(loc, k, oc.ADD))
                self.op(oc.OP_READ)
                self.comma()
                continue
            break
        self._list_end()

    def _st_write(self, e: Element) -> None:
        loc = self.value(1)
        k = 0
        while True:
            self.comma()
            word = self._size_switch(227)
            value = self.value(0)
            self.push(value)
            self.push(_with_op(loc, k, oc.ADD) if k else loc)
            self.op(oc.OP_WRITE)
            self.next_address()
            if word:
                self.push(_with_op(value, 8, oc.SHR))
                k += 1
                self.push(_with_op(loc, k, oc.ADD))
                self.op(oc.OP_WRITE)
                self.next_address()
            k += 1
            if self.lang250 and self.is_punct(self.peek(), ","):
                continue
            break
        self._list_end()

    # ---- LOOKUP / LOOKDOWN / BRANCH ------------------------------------------------------------
    def _value_list(self, preset: int) -> None:
        self.expect("[", 121)
        while True:
            self.raw(self.value(preset))
            self.bit(0)
            if self.comma_or_bracket():
                return

    def _st_lookup(self, e: Element) -> None:
        self.push(self.value(0))
        self.op(oc.OP_LOOKUP)
        self.comma()
        self._value_list(2)
        self.comma()
        write = self.read_write(1, True)
        self.raw(write.expr)
        self.bit(0)

    def _st_lookdown(self, e: Element) -> None:
        self.push(self.value(0))
        self.op(oc.OP_LOOKDOWN)
        self.comma()
        c = self.get()
        if c.kind == OPERATOR and c.value in COMPARISONS:
            cmp = COMPARISONS[str(c.value)]
        else:
            if not self.is_punct(c, "["):
                raise self.fail(143)
            self.unget()
            cmp = oc.EQ
        self.emit(cmp & 7, 3)
        self._value_list(3)
        self.comma()
        write = self.read_write(1, True)
        self.raw(write.expr)
        self.bit(0)

    def _st_branch(self, e: Element) -> None:
        self.push(self.value(0))
        self.op(oc.OP_BRANCH)
        self.comma()
        self.expect("[", 121)
        while True:
            self.address_enter()
            if self.comma_or_bracket():
                return

    # ---- jumps ---------------------------------------------------------------------------------
    def _st_goto(self, e: Element) -> None:
        self.op(oc.OP_GOTO)
        self.address_enter()

    def _st_gosub(self, e: Element) -> None:
        self.op(oc.OP_GOSUB)
        self.gosub_id += 1
        self.emit(self.gosub_id, 8)
        self.address_enter()
        self.bits.patch(14 * self.gosub_id, self.bits.length)

    def _st_on(self, e: Element) -> None:
        index = self.value(0)
        kw = self.keyword(self.get())
        if kw not in ("GOTO", "GOSUB"):
            raise self.fail(185)
        if kw == "GOSUB":
            self.op(oc.OP_GOSUB)
            self.gosub_id += 1
            self.emit(self.gosub_id, 8)
            self.next_address()
        self.push(index)
        self.op(oc.OP_BRANCH)
        while True:
            self.address_enter()
            sep = self.get()
            if self.is_punct(sep, ","):
                self.bit(1)
                continue
            if sep.kind != END:
                raise self.fail(130)
            self.bit(0)
            break
        self.unget()
        if kw == "GOSUB":
            self.op(oc.OP_RETURN)
            self.bits.patch(14 * self.gosub_id, self.bits.length)

    # ---- IF / ELSEIF / ELSE / ENDIF (tokens.md §4.4) --------------------------------------------
    def _st_if(self, e: Element) -> None:
        self._if(e, elseif=False)

    def _st_elseif(self, e: Element) -> None:
        self._if(e, elseif=True)

    def _if(self, e: Element, elseif: bool) -> None:
        enhanced = self.lang250
        block: Block
        if not elseif:
            if self.counts["IF"] == MAX_NESTING:
                raise self.fail(158)
            element = self.pos - 1
            start = self.pos
            t = self.get()
            while self.more() and self.keyword(t) != "THEN" and t.kind != END:
                t = self.get()
            after = self.get()
            asym = self.lookup(after) if after.kind == SYMBOL else None
            if self.keyword(t) == "THEN" and (
                (after.kind == SYMBOL and (asym is None or asym[0] == sy.LABEL))
                or (self.keyword(after) == "GOTO" and self.more() and (self.get() or True)
                    and self.get().kind == END)
            ):
                enhanced = False
            self.pos = start
            block = Block("IF", element)
        else:
            if self.counts["IF"] == 0:
                raise self.fail(228)
            top = self.blocks[-1]
            if len(top.exits) == MAX_EXITS:
                raise self.fail(229)
            if top.kind != "IF":
                raise self.nesting_error()
            if top.in_else and not top.single:
                raise self.fail(230)
            self.op(oc.OP_GOTO)
            exit_pos = self.reserve()
            if top.skip:
                self.patch_here(top.skip)
                top.skip = 0
            top.exits.append(exit_pos)
            block = top
        cond = self.cond_expr(0)
        self.push(cond)
        self.op(oc.OP_IF)
        if self.keyword(self.get()) != "THEN":
            raise self.fail(151)
        if not enhanced:
            if self.lang250 and self.keyword(self.peek()) == "GOTO":
                self.get()
            self.address_enter()
            return
        if not elseif:
            block.single = block.fresh = self.peek().kind != END
        elif block.single and not block.in_else:
            block.fresh = True
        block.skip = self.skip_unless_true()
        if not elseif:
            self.blocks.append(block)
            self.counts["IF"] += 1

    def _st_else(self, e: Element) -> None:
        if self.counts["IF"] == 0:
            raise self.fail(159)
        top = self.blocks[-1]
        if top.kind != "IF":
            raise self.nesting_error()
        if top.in_else or top.fresh:
            raise self.fail(162 if top.single else 161)
        self.op(oc.OP_GOTO)
        pos = self.reserve()
        if top.skip:
            self.patch_here(top.skip)
        top.skip = pos
        top.in_else = True
        top.fresh = top.single

    def _st_endif(self, e: Element) -> None:
        if self.counts["IF"] == 0:
            raise self.fail(160)
        if self.blocks[-1].kind != "IF":
            raise self.nesting_error()
        self._close_if()

    # ---- FOR / NEXT ----------------------------------------------------------------------------
    def _st_for(self, e: Element) -> None:
        if self.counts["FOR"] == MAX_NESTING:
            raise self.fail(146)
        block = Block("FOR", self.pos - 1)
        self._let()
        block.jump = self.bits.length
        self.blocks.append(block)
        self.counts["FOR"] += 1
        if self.keyword(self.get()) != "TO":
            raise self.fail(152)
        self.value(0)
        t = self.get()
        if t.kind != END:
            if self.keyword(t) != "STEP":
                raise self.fail(131)
            self.value(0)
        else:
            self.unget()

    def _st_next(self, e: Element) -> None:
        block = self.innermost("FOR", 132)
        saved = self.pos
        self.pos = block.element + 1
        var_start = self.pos
        read = self.read_write(2, False)
        self.pos = var_start
        write = self.read_write(3, True)
        self.pos += 1  # '='
        start = self.value(1)
        self.pos += 1  # TO
        self.push(self.value(0))
        self.push(start)
        self.op(oc.OP_NEXT)
        self.raw(read.expr)
        if self.get().kind != END:
            self.push(self.value(3))
        else:
            self.push_const(1)
        self.bit(0)
        self.raw(write.expr)
        self.bit(0)
        self.emit_address(block.jump)
        for pos in block.exits:
            self.patch_here(pos)
        self.blocks.pop()
        self.counts["FOR"] -= 1
        self.pos = saved

    # ---- DO / LOOP / EXIT ----------------------------------------------------------------------
    def _st_do(self, e: Element) -> None:
        if self.counts["DO"] == MAX_NESTING:
            raise self.fail(163)
        block = Block("DO", self.pos - 1, jump=self.bits.length)
        self.blocks.append(block)
        self.counts["DO"] += 1
        if self.peek().kind != END:
            kw = self.keyword(self.get())
            if kw not in ("WHILE", "UNTIL"):
                raise self.fail(166)
            self.push(self.cond_expr(0))
            self.op(oc.OP_IF)
            if kw == "UNTIL":
                block.skip = self.reserve()
            else:
                block.skip = self.skip_unless_true()

    def _st_loop(self, e: Element) -> None:
        block = self.innermost("DO", 164)
        if self.peek().kind == END:
            self.op(oc.OP_GOTO)
            self.emit_address(block.jump)
            if block.skip:
                self.patch_here(block.skip)
        else:
            kw = self.keyword(self.get())
            if kw not in ("WHILE", "UNTIL"):
                raise self.fail(166)
            if block.skip:
                raise self.fail(165)
            self.push(self.cond_expr(0))
            self.op(oc.OP_IF)
            if kw == "WHILE":
                self.emit_address(block.jump)
            else:
                skip = self.reserve()
                self.op(oc.OP_GOTO)
                self.emit_address(block.jump)
                self.patch_here(skip)
        for pos in block.exits:
            self.patch_here(pos)
        self.blocks.pop()
        self.counts["DO"] -= 1

    def _st_exit(self, e: Element) -> None:
        if self.counts["FOR"] == 0 and self.counts["DO"] == 0:
            raise self.fail(167)
        k = len(self.blocks) - 1
        while k > 0 and self.blocks[k].kind not in ("FOR", "DO"):
            k -= 1
        loop = self.blocks[k]
        if len(loop.exits) == MAX_EXITS:
            raise self.fail(171)
        self.op(oc.OP_GOTO)
        loop.exits.append(self.reserve())

    # ---- SELECT / CASE / ENDSELECT -------------------------------------------------------------
    def _st_select(self, e: Element) -> None:
        if self.counts["SELECT"] == MAX_NESTING:
            raise self.fail(178)
        self.blocks.append(Block("SELECT", self.pos - 1, expr_pos=self.pos))
        self.counts["SELECT"] += 1
        self.value(0)
        if self.get().kind != END:
            raise self.fail(129)
        if self.keyword(self.get()) != "CASE":
            raise self.fail(179)
        self.pos -= 2

    def _case_condition(self, value_pos: int, auto_op: int) -> Expr:
        """One split condition: the SELECT expression, then this CASE value."""
        self.pos = self.blocks[-1].expr_pos
        out = Expr()
        self.op_stack = []
        self._machine(out, cond=True, pin_const=False, split=Split(value_pos, auto_op))
        return out

    def _append(self, base: Expr, extra: Expr, code: int) -> Expr:
        """``base extra op``: two CASE conditions joined (the operator gives one slot back)."""
        out = _cat(base, extra)
        self.enter_item(out, code)
        return out

    def _st_case(self, e: Element) -> None:
        self.stack_idx = 0
        block = self.innermost("SELECT", 180)
        if block.skip:
            if block.skip == self.bits.length - 14:
                raise self.fail(226)
            self.op(oc.OP_GOTO)
            if len(block.exits) == MAX_EXITS - 1:
                raise self.fail(181)
            block.exits.append(self.reserve())
            self.patch_here(block.skip)
            block.skip = 0
        first = self.get()
        if self.keyword(first) == "ELSE":
            return
        self.unget()
        previous: Expr | None = None
        while True:
            start = self.pos
            t = self.get()
            while self.more() and not (self.is_punct(t, ",") or self.keyword(t) == "TO"
                                       or t.kind == END):
                t = self.get()
            if self.keyword(t) == "TO":
                low = self._case_condition(start, oc.GE)
                if self.keyword(self.get()) != "TO":
                    raise self.fail(152)
                high = self._case_condition(self.pos, oc.LE)
                cond = self._append(low, high, oc.AND)
            else:
                cond = self._case_condition(start, oc.EQ)
            if previous is not None:
                cond = self._append(previous, cond, oc.OR)
            sep = self.get()
            if self.is_punct(sep, ","):
                previous = cond
                continue
            break
        if sep.kind != END:
            raise self.fail(130)
        self.unget()
        self.push(cond)
        self.op(oc.OP_IF)
        block.skip = self.skip_unless_true()

    def _st_endselect(self, e: Element) -> None:
        block = self.innermost("SELECT", 183)
        if block.skip == self.bits.length - 14:
            raise self.fail(226)
        if block.skip:
            self.patch_here(block.skip)
        for pos in block.exits:
            self.patch_here(pos)
        self.blocks.pop()
        self.counts["SELECT"] -= 1

    # ---- DEBUG / SEROUT output items (tokens.md §4.2) ------------------------------------------
    def _byte_variable(self) -> int:
        """A plain byte variable name (a word passes too, tokens.md §4.2); its address, else 136."""
        self.get()
        sym = self.lookup(self.last) if self.last.kind == SYMBOL else None
        if sym is None or sym[0] != sy.VAR or not (sym[1][0] & 2):  # type: ignore[index]
            raise self.fail(136)
        return int(sym[1][1])  # type: ignore[index]

    def _text(self, asc: bool) -> list[Expr]:
        """``?`` text: the source characters of the next expression, then ' = ' (and '"')."""
        first = self.get()
        self.unget()
        saved = self.pos
        self.value(0)
        self.pos -= 1
        last = self.get()
        self.pos = saved
        text = self.source[first.start : last.start + last.length]
        text = "".join("\x03" if ord(c) < 32 and c != "\t" else c for c in text)
        return [constant_expr(char_value(c)) for c in text + (' = "' if asc else " = ")]

    def output_sequence(self) -> None:
        """DEBUG/SEROUT items (tokens.md §4.2): each ``X 0``, joined by 1 and closed by 0.

        Each item is entered as soon as it is read, as 1.30 does, so that EEPROM full (127)
        points at the item that did not fit.
        """
        while True:
            items: list[Expr] = []
            e = self.get()
            sym = self.lookup(e) if e.kind == SYMBOL else None
            fmt = sym[1] if sym is not None and sym[0] == sy.FORMATTER else None
            kind = fmt[0] if fmt else None  # type: ignore[index]
            asc = question = False
            if kind == "ASC":
                if not self.is_punct(self.get(), "?"):
                    raise self.fail(116)
                asc = question = True
                items.extend(self._text(True))
                items.append(self.value(1))
            elif kind == "STR":
                if self.check("?"):
                    asc = question = True
                    items.extend(self._text(True))
                addr = self._byte_variable()
                if not self.check("\\"):
                    item = constant_expr(addr | oc.STR_NO_LENGTH)
                    item.item(*const_item(32))
                else:
                    item = constant_expr(addr)
                    item.extend(self.value(1))
                items.append(item)
            elif kind == "REP":
                item = self.value(0)
                item.item(*const_item(oc.REP_MARK))
                self.expect("\\", 118)
                item.extend(self.value(2))
                items.append(item)
            elif kind == "NUM" or self.is_punct(e, "?"):
                word = int(fmt[1]) if kind == "NUM" else 0x1B6  # type: ignore[index]
                if kind != "NUM" or self.check("?"):
                    question = True
                    items.extend(self._text(False))
                    if (word & 0xF) != 6:
                        word |= oc.FMT_INDICATED
                for text in items:  # entered before the value is read (127's position)
                    self.raw(text)
                    self.bit(0)
                    self.bit(1)
                items = []
                self.raw(constant_expr(word))
                value = self.value(1)
                self.bit(1)  # the formatter word is in; its value follows in the same item
                items.append(value)
            else:
                self.unget()
                items.append(self.value(1))
            if asc:
                items.append(constant_expr(34))
            if question:
                items.append(constant_expr(13))
            more = self.is_punct(self.peek(), ",")
            for k, item in enumerate(items):
                self.raw(item)
                self.bit(0)
                self.bit(1 if more or k < len(items) - 1 else 0)
            if not more:
                break
            self.get()

    def _st_debug(self, e: Element) -> None:
        self.debug = True
        self.push_const(oc.DEBUG_BAUD_BY_MODULE[self.module])
        self.push_const(oc.DEBUG_PIN)
        self.op(oc.OP_SEROUT_NOFLOW)
        self.output_sequence()

    def _st_serout(self, e: Element) -> None:
        dpin = self.value(3, pin_const=True)
        fpin = self.value(4, pin_const=True) if self.check("\\") else None
        self.comma()
        baud = self.value(2)
        self.comma()
        if not self.is_punct(self.peek(), "["):
            extra = self.value(1)
            self.comma()
            if fpin is not None:
                self.label_constant()
                self.comma()
            self.push(extra)
        self.push(baud)
        self.push(dpin)
        if fpin is not None:
            self.push(fpin)
            self.op(oc.OP_SEROUT_FLOW)
        else:
            self.op(oc.OP_SEROUT_NOFLOW)
        self.expect("[", 121)
        self.output_sequence()
        self.expect("]", 122)

    # ---- SERIN / DEBUGIN input items (tokens.md §4.3) ------------------------------------------
    def input_sequence(self) -> None:
        """SERIN/DEBUGIN items (tokens.md §4.3): a type bit each; 1 joins, 0 closes."""
        while True:
            e = self.get()
            sym = self.lookup(e) if e.kind == SYMBOL else None
            fmt = sym[1] if sym is not None and sym[0] == sy.FORMATTER else None
            kind = fmt[0] if fmt else None  # type: ignore[index]
            if kind == "STR":
                self.bit(1)
                addr = self._byte_variable()
                self.expect("\\", 118)
                length = self.value(2)
                if self.check("\\"):
                    self.raw(self.value(0))
                    self.bit(1)
                    addr |= oc.STR_NO_LENGTH
                    self.raw(constant_expr(addr))
                else:
                    self.raw(constant_expr(addr))
                self.push(length)
                self.bit(0)
            elif kind in ("SKIP", "SPSTR"):  # SPSTR: BS2p/pe only (modules.md §4)
                self.push_const(oc.SKIP_MARK if kind == "SKIP" else oc.SPSTR_MARK)
                self.push(self.value(1))
                self.bit(0)
            elif kind == "WAITSTR":
                addr = self._byte_variable()
                if not self.check("\\"):
                    self.push_const(addr | oc.WAITSTR_MARK)
                    self.push_const(32)
                else:
                    self.push_const(addr | oc.WAITSTR_LEN_MARK)
                    self.push(self.value(1))
                self.bit(0)
            elif kind == "WAIT":
                self._wait()
            elif kind in ("NUM", "INNUM"):
                self.push_const(int(fmt[1]))  # type: ignore[index]
                self.push_const(0)
                self.bit(0)
                self.raw(self.read_write(1, True).expr)
                self.bit(0)
            else:
                self.unget()
                self.bit(0)
                self.raw(self.read_write(1, True).expr)
                self.bit(0)
            if self.is_punct(self.peek(), ","):
                self.get()
                self.bit(1)
                continue
            break
        self.bit(0)

    def _wait(self) -> None:
        """WAIT(c1, ..., ck): up to 6 values, compiled last first."""
        self.bit(1)
        self.expect("(", 119)
        starts: list[int] = []
        while True:
            starts.append(self.pos)
            self.value(5 - (len(starts) - 1))
            sep = self.get()
            if not (self.is_punct(sep, ",") and len(starts) != 6):
                break
        if len(starts) == 6 and self.is_punct(sep, ","):
            raise self.fail(147)
        self.unget()
        self.expect(")", 120)
        after = self.pos
        for start in reversed(starts):
            self.pos = start
            self.raw(self.value(0))
            self.bit(1)
        self.pos = after
        self.raw(constant_expr(oc.WAIT_MARK))
        self.push_const(len(starts))
        self.bit(0)

    def _st_debugin(self, e: Element) -> None:
        self.debug = True
        self.push_const(1)
        self.push_const(oc.DEBUG_BAUD_BY_MODULE[self.module])
        self.push_const(oc.DEBUG_PIN)
        self.op(oc.OP_SERIN_NOFLOW)
        self.input_sequence()

    def _timeout(self) -> None:
        timeout = self.value(2)
        self.comma()
        self.label_constant()
        self.comma()
        self.push(timeout)

    def _st_serin(self, e: Element) -> None:
        dpin = self.value(4, pin_const=True)
        fpin = self.value(5, pin_const=True) if self.check("\\") else None
        self.comma()
        baud = self.value(3)
        self.comma()
        nxt = self.peek()
        if not self.is_punct(nxt, "["):
            nsym = self.lookup(nxt) if nxt.kind == SYMBOL else None
            if nxt.kind == SYMBOL and (nsym is None or nsym[0] == sy.LABEL):
                self.label_constant()
                self.comma()
                if self.is_punct(self.peek(), "["):
                    self.push_const(0)
                    self.push_const(1)
                else:
                    self._timeout()
            else:
                self._timeout()
        else:
            self.push_const(1)
        self.push(baud)
        self.push(dpin)
        if fpin is not None:
            self.push(fpin)
            self.op(oc.OP_SERIN_FLOW)
        else:
            self.op(oc.OP_SERIN_NOFLOW)
        self.expect("[", 121)
        self.input_sequence()
        self.expect("]", 122)


_HANDLER_NAMES = {name[4:].upper(): name for name in dir(Compiler) if name.startswith("_st_")}

__all__ = ["Compiler"]
