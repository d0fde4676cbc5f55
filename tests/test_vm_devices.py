"""Pin I/O instructions against simulated hardware: PULSIN, RCTIME, COUNT, SERIN/SEROUT on pins,
SHIFTOUT/SHIFTIN, DTMFOUT, PWM. The devices implement stampgen.vm.devices.Device."""

from __future__ import annotations

from stampgen.pbasic import tokenize
from stampgen.vm import Device, Machine, StopReason

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\nw VAR Word\nb VAR Byte\n"


def machine(body: str, *devices: Device) -> Machine:
    m = Machine(tokenize(HEAD + body + "\nEND\n").eeprom)
    for d in devices:
        m.attach(d)
    m.close_input()
    m.run(until_us=10e6)
    return m


class Wave(Device):
    """Drives `pin` from a function of time; remembers when it was first sampled."""

    def __init__(self, pin: int, fn) -> None:
        self.pin, self.fn = pin, fn
        self.first: float | None = None

    def sample(self, t_us: float, pin: int) -> int | None:
        if pin != self.pin:
            return None
        if self.first is None:
            self.first = t_us
        return self.fn(t_us)


def test_pulsin_measures_a_pulse_in_2_us_units() -> None:
    # high from 10 000 µs to 11 500 µs: 1500 µs = 750 units (M22 p.343)
    dev = Wave(4, lambda t: int(10_000 <= t < 11_500))
    m = machine("PULSIN 4, 1, w\nDEBUG DEC w", dev)
    assert m.debug_output == b"750"
    assert not m.pins.is_output(4)


def test_pulsin_ignores_a_pulse_already_in_progress_and_times_out() -> None:
    # the pin is already high when PULSIN starts and stays high: no start edge -> 0
    dev = Wave(4, lambda t: 1)
    m = machine("PULSIN 4, 1, w\nDEBUG DEC w", dev)
    assert m.debug_output == b"0"
    assert m.time_us > 131_000  # it waited the 131 ms maximum


def test_pulsin_byte_variable_gets_the_low_8_bits() -> None:
    # 512 µs = 256 units: 256 in a word, 0 in a byte (M22 p.343)
    dev = Wave(4, lambda t: int(5000 <= t < 5512))
    assert machine("PULSIN 4, 1, b\nDEBUG DEC b", dev).debug_output == b"0"


def test_rctime_counts_while_the_pin_stays_in_state() -> None:
    dev = Wave(6, lambda t: int(t < 3000))
    m = machine("RCTIME 6, 1, w\nDEBUG DEC w", dev)
    start = dev.first
    assert start is not None
    expected = (3000 - start) // 2  # 2 µs units from the start of the measurement
    assert abs(int(m.debug_output) - expected) <= 1
    # not in the state at the start: 1 (M22 p.363)
    assert machine("RCTIME 6, 0, w\nDEBUG DEC w", Wave(6, lambda t: 1)).debug_output == b"1"


def test_count_counts_cycles_for_the_duration() -> None:
    dev = Wave(2, lambda t: int(t // 500) % 2)  # 1 kHz square wave
    m = machine("COUNT 2, 100, w\nDEBUG DEC w", dev)
    assert abs(int(m.debug_output) - 100) <= 1  # 100 ms of 1 kHz


class Sender(Device):
    """Sends bytes to SERIN on a pin."""

    def __init__(self, pin: int, data: bytes) -> None:
        self.pin, self.data = pin, list(data)

    def receive(self, t_us: float, pin: int, baud: int) -> int | None:
        if pin == self.pin and self.data:
            return self.data.pop(0)
        return None


def test_serin_on_a_pin_reads_from_a_device() -> None:
    m = machine("SERIN 1, 84, [DEC w]\nDEBUG DEC w + 1", Sender(1, b"x122\r"))
    assert m.debug_output == b"123"


def test_serin_on_a_pin_times_out_without_data() -> None:
    m = machine('SERIN 1, 84, 100, Late, [b]\nDEBUG "got"\nEND\nLate: DEBUG "late"',
                Sender(1, b""))
    assert m.debug_output == b"late"


class Recorder(Device):
    def __init__(self) -> None:
        self.events: list[tuple] = []

    def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
        self.events.append(("level", t_us, pin, value, output))

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        self.events.append(("serial", t_us, pin, byte, baud))

    def tone(self, t_us: float, pin: int, duration_us: float, f1: int, f2: int) -> None:
        self.events.append(("tone", t_us, pin, duration_us, f1, f2))

    def pwm(self, t_us: float, pin: int, duration_us: float, duty: int) -> None:
        self.events.append(("pwm", t_us, pin, duration_us, duty))


def test_serout_on_a_pin_sends_bytes_at_its_baud() -> None:
    rec = Recorder()
    m = machine('SEROUT 3, 396, ["OK", DEC 42]', rec)  # 396 = 2400 baud, 8N1 true
    ser = [e for e in rec.events if e[0] == "serial"]
    assert [e[3] for e in ser] == list(b"OK42")
    assert all(e[2] == 3 and e[4] == 2400 for e in ser)
    assert ser[1][1] - ser[0][1] == 10 * (396 + 20)  # 10 bits of 416 µs
    assert m.debug_output == b""  # not the programming port
    assert m.pins.level(3) == 1  # true mode idles high


def test_shiftout_msbfirst_bits_at_rising_clock_edges() -> None:
    rec = Recorder()
    machine("SHIFTOUT 1, 2, MSBFIRST, [$A5]", rec)
    data = 0
    bits = []
    for e in rec.events:
        if e[0] != "level":
            continue
        if e[2] == 1:
            data = e[3]
        elif e[2] == 2 and e[3] == 1:
            bits.append(data)
    assert bits == [1, 0, 1, 0, 0, 1, 0, 1]


def test_shiftin_msbpre_from_a_shift_register() -> None:
    class Register(Device):
        """Presents bit 7 first and shifts on each rising clock edge (P2 clock, P1 data)."""

        def __init__(self, value: int) -> None:
            self.value, self.clocks, self.clk = value, 0, 0

        def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
            if pin == 2:
                if value == 1 and self.clk == 0:
                    self.clocks += 1
                self.clk = value

        def sample(self, t_us: float, pin: int) -> int | None:
            return (self.value >> (7 - self.clocks)) & 1 if pin == 1 else None

    m = machine("SHIFTIN 1, 2, MSBPRE, [b]\nDEBUG HEX2 b", Register(0xC3))
    assert m.debug_output == b"C3"


def test_dtmfout_tones_and_pin_left_input() -> None:
    rec = Recorder()
    m = machine("DTMFOUT 5, [1, 11]", rec)
    tones = [e for e in rec.events if e[0] == "tone"]
    # key 1 = 697 + 1209 Hz, key 11 = '#' = 941 + 1477 Hz; default 200 ms on, 50 ms off
    assert [(e[3], e[4], e[5]) for e in tones] == [(200_000, 697, 1209), (200_000, 941, 1477)]
    assert tones[1][1] - tones[0][1] == 250_000
    assert not m.pins.is_output(5)


def test_pwm_duration_and_pin_left_input() -> None:
    rec = Recorder()
    m = machine("PWM 7, 64, 200", rec)
    (ev,) = [e for e in rec.events if e[0] == "pwm"]
    # 200 cycles of 256 slots x 4.5 µs = 0.23 s (EME-PWM)
    assert ev[3] == 200 * 1152 and ev[4] == 64
    assert not m.pins.is_output(7)


class FlowPin(Device):
    """A receiver's flow-control line: drives `pin` at "go" while `ready(t)`, else "stop"."""

    def __init__(self, pin: int, ready, go: int = 1) -> None:
        self.pin, self.ready, self.go = pin, ready, go

    def sample(self, t_us: float, pin: int) -> int | None:
        if pin != self.pin:
            return None
        return self.go if self.ready(t_us) else 1 - self.go


def test_serout_with_flow_control_waits_for_go_before_each_byte() -> None:
    # M18 p.317: inverted mode (16468), go = 1; the receiver is ready 2 ms out of every 100 ms,
    # so each byte leaves at the start of a ready window (one per window at 1.04 ms a byte)
    rec = Recorder()
    ready = FlowPin(0, lambda t: t % 100_000 < 1_000)
    m = machine('SEROUT 1\\0, 16468, ["HELLO!"]\nDEBUG "sent"', rec, ready)
    ser = [e for e in rec.events if e[0] == "serial" and e[2] == 1]
    assert bytes(e[3] for e in ser) == b"HELLO!"
    assert all(e[1] % 100_000 < 1_000 for e in ser)
    assert len({e[1] // 100_000 for e in ser}) == 6  # one byte per ready window
    assert m.debug_output == b"sent"
    assert not m.pins.is_output(0) and m.pins.is_output(1)


def test_serout_flow_timeout_jumps_to_its_label() -> None:
    rec = Recorder()
    src = 'SEROUT 1\\0, 16468, 50, NoGo, ["A"]\nDEBUG "sent"\nEND\nNoGo: DEBUG "timeout"'
    m = machine(src, rec, FlowPin(0, lambda t: False))
    assert m.debug_output == b"timeout"
    assert not [e for e in rec.events if e[0] == "serial" and e[2] == 1]
    first_debug = next(e[1] for e in rec.events if e[0] == "serial" and e[2] == 16)
    # fetch of the SEROUT (0.44 ms), the 50 ms timeout, fetch of the DEBUG (0.56 ms)
    assert 51_000 <= first_debug < 51_200


def test_serout_flow_wait_resumes_in_the_next_run_without_resending() -> None:
    rec = Recorder()
    m = Machine(tokenize(HEAD + 'SEROUT 1\\0, 16468, ["abc"]\nEND\n').eeprom)
    m.attach(rec)
    m.attach(FlowPin(0, lambda t: t < 1_000 or t >= 300_000))
    assert m.run(until_us=200_000) is StopReason.INPUT  # waiting for the receiver
    assert [e[3] for e in rec.events if e[0] == "serial"] == [ord("a")]
    assert m.run(until_us=1e6) is StopReason.END
    ser = [e for e in rec.events if e[0] == "serial"]
    assert bytes(e[3] for e in ser) == b"abc"
    assert ser[1][1] >= 300_000 and ser[2][1] - ser[1][1] == 1040
    assert m.statements == 2  # the SEROUT counts once


def test_serin_with_flow_control_holds_go_while_receiving() -> None:
    rec = Recorder()
    m = machine("SERIN 1\\0, 16468, [b]\nDEBUG b", rec, Sender(1, b"Q"))
    flow = [(e[3], e[4]) for e in rec.events if e[0] == "level" and e[2] == 0]
    assert flow == [(1, True), (0, True)]  # inverted: go = 1 during the SERIN, then stop = 0
    assert m.debug_output == b"Q"


def test_serin_7e1_parity_error_jumps_to_the_parity_label() -> None:
    # 24660 = 9600 baud, 7E1, inverted (semantics.md §5.1); 'C' = %1000011 has three 1s, so its
    # even-parity frame is $C3; a frame of $43 has odd parity
    src = ('SERIN 1, 24660, BadParity, [b]\nDEBUG "ok ", b\nEND\n'
           'BadParity: DEBUG "parity"')
    assert machine(src, Sender(1, b"\xc3")).debug_output == b"ok C"
    assert machine(src, Sender(1, b"\x43")).debug_output == b"parity"
    # without a parity label the 7 data bits are taken as they are
    assert machine("SERIN 1, 24660, [b]\nDEBUG b", Sender(1, b"\x43")).debug_output == b"C"


def test_serout_7e1_sends_even_parity_frames() -> None:
    rec = Recorder()
    machine('SEROUT 3, 8276, ["CA"]', rec)  # 8276 = 9600 baud, 7E1, true
    # 'C' (three 1s) gets parity bit 7 set; 'A' = %1000001 (two 1s) does not
    assert [e[3] for e in rec.events if e[0] == "serial"] == [0xC3, 0x41]


def test_output_reverse_and_the_latch_of_an_input_pin() -> None:
    # M18 p.276: OUTS written while the pin is an input shows when it becomes an output;
    # REVERSE inverts the direction (M18 p.305); TOGGLE works on OUTS and makes an output
    rec = Recorder()
    m = machine("OUT5 = 1\nOUTPUT 5\nREVERSE 5\nREVERSE 6\nTOGGLE 6\nINPUT 6", rec)
    levels = [(e[2], e[3], e[4]) for e in rec.events if e[0] == "level"]
    assert levels == [(5, 1, True), (5, 1, False), (6, 0, True), (6, 1, True), (6, 1, False)]
    assert m.pins.dirs == 0 and m.pins.outs == 1 << 5 | 1 << 6


def test_xout_pins_and_duration_with_60_hz_mains() -> None:
    # M094 p.68 / M22 p.465: mpin a low output, zpin an input; each code is an 11-cycle X-10
    # frame sent `cycles` times (default 2), at 60 Hz = 16 667 µs per cycle (stampgen.vm item 14)
    rec = Recorder()
    m = machine("HIGH 1\nXOUT 1, 0, [0\\UNITON, 2\\3\\5]\nHIGH 2", rec)
    levels = [(e[1], e[2], e[3], e[4]) for e in rec.events if e[0] == "level"]
    assert [x[1:] for x in levels] == [(1, 1, True), (1, 0, True), (2, 1, True)]
    assert not m.pins.is_output(0)
    assert levels[2][0] - levels[1][0] == (2 + 5) * 11 * 16_667 + 140  # then HIGH's fetch


def _clocked_bits(events: list[tuple]) -> list[int]:
    """Data-pin (P1) level at each rising edge of the clock (P2)."""
    data, bits = 0, []
    for e in events:
        if e[0] == "level" and e[2] == 1:
            data = e[3]
        elif e[0] == "level" and e[2] == 2 and e[3] == 1:
            bits.append(data)
    return bits


def test_shiftout_lsbfirst_sends_the_rightmost_bits() -> None:
    # M22 p.435: \4 sends the rightmost 4 bits; LSBFIRST starts at bit 0
    rec = Recorder()
    machine("SHIFTOUT 1, 2, LSBFIRST, [%1011\\4, 1\\1]", rec)
    assert _clocked_bits(rec.events) == [1, 1, 0, 1, 1]
    # M22 p.435 (BS2): the clock is high 14 µs and low 46 µs per bit
    edges = [(e[1], e[3]) for e in rec.events if e[0] == "level" and e[2] == 2]
    rises = [t for t, v in edges if v == 1]
    assert [b - a for a, b in zip(rises, rises[1:], strict=False)] == [60] * 4
    assert all(t_fall - t_rise == 14 for (t_rise, _), (t_fall, _) in zip(edges[1::2], edges[2::2],
                                                                        strict=False))


def test_shiftin_post_clock_modes_land_in_the_low_bits() -> None:
    class Register(Device):
        """Shifts out `bits` (MSB first) once per rising clock edge; before any edge, bit 0."""

        def __init__(self, bits: list[int]) -> None:
            self.bits, self.clocks, self.clk = bits, 0, 0

        def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
            if pin == 2:
                self.clocks += value == 1 and self.clk == 0
                self.clk = value

        def sample(self, t_us: float, pin: int) -> int | None:
            return self.bits[min(self.clocks, len(self.bits) - 1)] if pin == 1 else None

    # POST modes clock first, then sample: they see bits[1..4]; PRE modes see bits[0..3]
    # (M22 p.432: with \4 the bits land in the low end, %00001010)
    bits = [0, 1, 0, 1, 0, 0]
    post = machine("SHIFTIN 1, 2, MSBPOST, [b\\4]\nDEBUG BIN8 b", Register(bits))
    assert post.debug_output == b"00001010"
    pre = machine("SHIFTIN 1, 2, MSBPRE, [b\\4]\nDEBUG BIN8 b", Register(bits))
    assert pre.debug_output == b"00000101"
    lsb = machine("SHIFTIN 1, 2, LSBPOST, [b\\4]\nDEBUG BIN8 b", Register(bits))
    assert lsb.debug_output == b"00000101"  # bits[1..4] = 1,0,1,0 with the first as bit 0


def test_serout_open_mode_leaves_the_pin_to_its_pull_resistor() -> None:
    # M22 p.397: bit 15 ($8000) = open drain/source; the idle level is not driven
    rec = Recorder()
    m = machine('SEROUT 3, 396 + $8000, ["A"]', rec)
    assert [e[3] for e in rec.events if e[0] == "serial"] == [65]
    assert not m.pins.is_output(3)
    assert not [e for e in rec.events if e[0] == "level" and e[2] == 3 and e[4]]
