"""How the virtual BS2 hands events to its devices: bound once at attach time, in attach order.

The machine keeps, per event kind, only the devices that override Device's do-nothing default
(the closed loop's hot path calls them once per pin event). These tests pin down that the
shortcut changes nothing a device can see.
"""

from __future__ import annotations

from stampgen.pbasic import tokenize
from stampgen.vm.codegen import N_ADDRESSES
from stampgen.vm.devices import Device
from stampgen.vm.machine import Machine

#: one PULSOUT of 750 units (1500 µs) on P13 and one read of P9
SRC = """' {$STAMP BS2}
' {$PBASIC 2.5}
x VAR Bit
PULSOUT 13, 750
x = IN9
DEBUG BIN1 x
END
"""


class PulseOnly(Device):
    def __init__(self, log: list) -> None:
        self.log = log

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.log.append(("pulse", self, pin, width_us))


class Reader(Device):
    def __init__(self, log: list, value: int | None) -> None:
        self.log, self.value = log, value

    def sample(self, t_us: float, pin: int) -> int | None:
        self.log.append(("sample", self, pin))
        return self.value


def run(*devices: Device) -> Machine:
    m = Machine(tokenize(SRC).eeprom)
    for d in devices:
        m.attach(d)
    m.run(until_us=1_000_000)
    return m


def test_events_reach_the_devices_that_handle_them_in_attach_order() -> None:
    log: list = []
    a, b = PulseOnly(log), PulseOnly(log)
    quiet = Reader(log, None)  # answers no read: the next device decides
    loud = Reader(log, 1)
    never = Reader(log, 0)  # after the first answer nobody else is asked
    m = run(a, quiet, b, loud, never)
    assert log == [
        ("pulse", a, 13, 1500), ("pulse", b, 13, 1500),
        ("sample", quiet, 9), ("sample", loud, 9),
    ]
    assert m.debug_output == b"1"
    assert m.devices == (a, quiet, b, loud, never)


def test_a_handler_set_on_the_instance_is_called() -> None:
    log: list = []
    d = Device()
    d.sample = lambda t_us, pin: log.append(pin) or 1  # type: ignore[method-assign]
    m = run(d)
    assert log == [9]
    assert m.debug_output == b"1"


def test_devices_that_do_not_drive_the_pin_read_as_0() -> None:
    """An attached device that keeps Device.sample's default leaves the input undriven."""
    m = run(PulseOnly([]))
    assert m.debug_output == b"0"


# ---- operators the code generator inlines instead of calling a helper -------------------------

OPS_SRC = """' {$STAMP BS2}
' {$PBASIC 2.5}
w VAR Word
r VAR Word
n VAR Nib
f VAR Bit
w = %d
n = %d
f = %d
r = ABS w
DEBUG DEC r, " "
r = w >> n
DEBUG DEC r, " "
r = w << n
DEBUG DEC r, " "
r = w >> (n + 8 & 7)
DEBUG DEC r, " "
r = w << f
DEBUG DEC r
END
"""


def test_inlined_abs_and_shifts_match_the_operator_helpers() -> None:
    """ABS of a word variable and shifts by a NIB/BIT variable or a value ANDed with 7 are
    generated inline; they must give what ops.op_abs / op_shr / op_shl give."""
    from stampgen.vm import ops

    for w in (0, 1, 0x7FFF, 0x8000, 0x8001, 0xFFFF, 12345):
        for n in (0, 1, 7, 8, 15):
            f = n & 1
            m = Machine(tokenize(OPS_SRC % (w, n, f)).eeprom)
            m.run(until_us=10_000_000)
            want = [ops.op_abs(w), ops.op_shr(w, n), ops.op_shl(w, n),
                    ops.op_shr(w, (n + 8) & 7), ops.op_shl(w, f)]
            assert m.debug_output.decode() == " ".join(map(str, want)), (w, n)
    compiled = [pc for pc in range(N_ADDRESSES) if m._fns[pc] is not None]
    source = "".join(m.block_source(pc) for pc in compiled)
    assert "ABS(" not in source and "SHR(" not in source and "SHL(" not in source
