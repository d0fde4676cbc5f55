"""The module-only commands of the BS2e/sx (GET PUT RUN) and BS2p/pe (the rest), modules.md §3-4.

Each is compiled as tokenizer 1.30 compiles it: arguments pushed as ``1 X(e)``, then ``0`` and the
module's opcode (:data:`~stampgen.pbasic.opcodes.FAMILY_OPCODES`), in 1.30's order of reading and
entering so that the first error found is the one 1.30 reports. The words are only in the symbol
table on the modules that have them (:func:`stampgen.pbasic.symbols.builtin_symbols`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import symbols as sy
from stampgen.pbasic.errors import PBasicError
from stampgen.pbasic.expr import Expr, ExpressionMixin, const_item, constant_expr
from stampgen.pbasic.lexer import SYMBOL, Element

_OP = oc.FAMILY_OPCODES


def _plus(e: Expr, value: int, op: int) -> Expr:
    """``e value op`` (location + k, value >> 8)."""
    out = Expr()
    out.extend(e)
    out.item(*const_item(value))
    out.item(op)
    return out


class FamilyMixin(ExpressionMixin):
    """GET PUT RUN STORE I2CIN I2COUT LCDCMD LCDIN LCDOUT OWIN OWOUT POLL* AUXIO MAINIO IOTERM."""

    if TYPE_CHECKING:  # the compiler's emitting helpers (stampgen.pbasic.compiler.Compiler)
        def push(self, expr: Expr) -> None: ...
        def raw(self, expr: Expr) -> None: ...
        def op(self, code: int) -> None: ...
        def bit(self, b: int) -> None: ...
        def comma(self) -> None: ...
        def expect(self, ch: str, code: int) -> None: ...
        def check(self, ch: str) -> bool: ...
        def is_punct(self, e: Element, ch: str) -> bool: ...
        def next_address(self) -> None: ...
        def input_sequence(self) -> None: ...
        def output_sequence(self) -> None: ...
        def _size_switch(self, code: int) -> bool: ...
        def _list_end(self) -> None: ...

    def _word_variable(self, var_start: int) -> None:
        """After ``WORD var``: the variable must be a whole word variable (173)."""
        after = self.pos
        self.pos = var_start
        ve = self.get()
        vsym = self.lookup(ve) if ve.kind == SYMBOL else None
        if vsym is None or vsym[0] != sy.VAR or vsym[1][0] != oc.SIZE_WORD:
            raise self.fail(173)
        if self.is_punct(self.get(), "."):
            m = self.get()
            raise PBasicError(173, ve.start, m.start + m.length - ve.start)
        self.pos = after

    def _st_get(self, e: Element) -> None:
        """``GET location, {WORD} var {, ...}``: 1 loc 0 GET then the write, per byte."""
        loc = self.value(0)
        self.push(loc)
        self.op(_OP["GET"])
        self.comma()
        k = 0
        while True:
            word = self._size_switch(172)
            var_start = self.pos
            write = self.read_write(1, True)
            self.raw(write.expr)
            self.bit(0)
            if word:
                self._word_variable(var_start)
                k += 1
                self.push(_plus(loc, k, oc.ADD))
                self.op(_OP["GET"])
                self.raw(write.high_byte_write())
                self.bit(0)
            k += 1
            if self.lang250 and self.is_punct(self.peek(), ","):
                self.push(_plus(loc, k, oc.ADD))
                self.op(_OP["GET"])
                self.comma()
                continue
            break
        self._list_end()

    def _st_put(self, e: Element) -> None:
        """``PUT location, {WORD} value {, ...}``: 1 loc 1 value 0 PUT, per byte."""
        loc = self.value(0)
        k = 0
        while True:
            self.comma()
            word = self._size_switch(227)
            self.push(_plus(loc, k, oc.ADD) if k else loc)
            value = self.value(1)
            self.push(value)
            self.op(_OP["PUT"])
            if word:
                k += 1
                self.push(_plus(loc, k, oc.ADD))
                self.push(_plus(value, 8, oc.SHR))
                self.op(_OP["PUT"])
            k += 1
            if self.lang250 and self.is_punct(self.peek(), ","):
                continue
            break
        self._list_end()

    def _one_value(self, name: str) -> None:
        self.push(self.value(0))
        self.op(_OP[name])

    def _st_run(self, e: Element) -> None:
        self._one_value("RUN")

    def _st_store(self, e: Element) -> None:
        self._one_value("STORE")

    def _st_ioterm(self, e: Element) -> None:
        self._one_value("IOTERM")

    def _st_pollrun(self, e: Element) -> None:
        self._one_value("POLLRUN")

    def _st_pollmode(self, e: Element) -> None:
        self._one_value("POLLMODE")

    def _st_pollwait(self, e: Element) -> None:
        self._one_value("POLLWAIT")
        self.next_address()

    def _st_auxio(self, e: Element) -> None:
        self.op(_OP["AUXIO"])

    def _st_mainio(self, e: Element) -> None:
        self.op(_OP["MAINIO"])

    def _pin_value(self, name: str, bracket: bool) -> None:
        """``pin, value`` -> 1 value 1 pin; with *bracket* a comma follows before the opcode."""
        pin = self.value(1, pin_const=True)
        self.comma()
        self.push(self.value(0))
        self.push(pin)
        if bracket:
            self.comma()
        self.op(_OP[name])

    def _st_pollin(self, e: Element) -> None:
        self._pin_value("POLLIN", False)

    def _st_pollout(self, e: Element) -> None:
        self._pin_value("POLLOUT", False)

    def _st_lcdcmd(self, e: Element) -> None:
        self._pin_value("LCDCMD", False)

    def _bracketed(self, inputs: bool) -> None:
        self.expect("[", 121)
        if inputs:
            self.input_sequence()
        else:
            self.output_sequence()
        self.expect("]", 122)

    def _st_lcdin(self, e: Element) -> None:
        self._pin_value("LCDIN", True)
        self._bracketed(True)

    def _st_lcdout(self, e: Element) -> None:
        self._pin_value("LCDOUT", True)
        self._bracketed(False)

    def _st_owin(self, e: Element) -> None:
        self._pin_value("OWIN", True)
        self._bracketed(True)

    def _st_owout(self, e: Element) -> None:
        self._pin_value("OWOUT", True)
        self._bracketed(False)

    def _i2c(self, name: str, inputs: bool) -> None:
        """``pin, slaveid, {address {\\lowaddress},} [data]``: 1 {low} 1 addr 1 id 1 pin 0 op,
        or without an address 1 id 1 0 1 pin 0 op."""
        pin = self.value(3, pin_const=True)
        self.comma()
        slave = self.value(2)
        self.comma()
        low = False
        if not self.is_punct(self.peek(), "["):
            address = self.value(1)
            if self.check("\\"):
                self.push(self.value(0))
                low = True
            self.comma()
            self.push(address)
            self.push(slave)
        else:
            self.push(slave)
            self.push(constant_expr(0))
        self.push(pin)
        self.op(_OP[name + "_LOW"] if low else _OP[name])
        self._bracketed(inputs)

    def _st_i2cin(self, e: Element) -> None:
        self._i2c("I2CIN", True)

    def _st_i2cout(self, e: Element) -> None:
        self._i2c("I2COUT", False)
