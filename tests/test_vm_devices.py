"""Pin I/O instructions against simulated hardware: PULSIN, RCTIME, COUNT, SERIN/SEROUT on pins,
SHIFTOUT/SHIFTIN, DTMFOUT, PWM. The devices implement stampgen.vm.devices.Device."""

from __future__ import annotations

from stampgen.pbasic import tokenize
from stampgen.vm import Device, Machine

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
