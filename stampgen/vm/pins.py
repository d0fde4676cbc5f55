"""The virtual BS2's pins and the devices on them: every pin and device instruction's helper.

`PinIO` owns the pin state the devices were last told of and the devices' event handlers; the
code the block compiler generates calls its methods (through the Machine's environment) for
HIGH/LOW/..., PULSOUT, PULSIN, RCTIME, COUNT, FREQOUT, DTMFOUT, XOUT, PWM, NAP/SLEEP, SHIFTIN/
SHIFTOUT, BUTTON, and for every read of INS and write of OUTS/DIRS. The 16 RAM words are the
Machine's list, shared.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from stampgen.vm.devices import Device

#: the Device methods the machine calls, and their do-nothing defaults
EVENTS = ("level", "pulse", "tone", "serial", "sample", "pwm", "receive", "finish")
_DEFAULTS = {name: getattr(Device, name) for name in EVENTS}
_GLITCH_US = 18_000  # outputs float while the watchdog resets the chip (NAP, SLEEP)
#: DTMF tones (low, high) for keys 0-9, 10 = '*', 11 = '#', 12-15 = A-D
_DTMF = {
    1: (697, 1209), 2: (697, 1336), 3: (697, 1477), 12: (697, 1633),
    4: (770, 1209), 5: (770, 1336), 6: (770, 1477), 13: (770, 1633),
    7: (852, 1209), 8: (852, 1336), 9: (852, 1477), 14: (852, 1633),
    10: (941, 1209), 0: (941, 1336), 11: (941, 1477), 15: (941, 1633),
}


@dataclass(frozen=True)
class Pins:
    """A snapshot of the 16 I/O pins: DIRS (1 = output) and OUTS latches."""

    dirs: int
    outs: int

    def is_output(self, pin: int) -> bool:
        return bool(self.dirs >> pin & 1)

    def level(self, pin: int) -> int | None:
        """The level the Stamp drives on `pin`, or None when the pin is an input."""
        return (self.outs >> pin & 1) if self.is_output(pin) else None


class PinIO:
    """P0..P15 and the attached devices: what the Stamp drives, what the devices drive back."""

    def __init__(self, words: list[int]) -> None:
        self.words = words  # the Machine's RAM words (1 = OUTS, 2 = DIRS)
        self.ldirs = 0  # pin state last reported to devices
        self.louts = 0
        self.devices: list[Device] = []
        # per event kind, the bound methods of the attached devices that handle it (a device
        # that keeps Device's do-nothing default is left out): bound once, at attach time,
        # because these are called once per pin event in the closed loop's hot path
        self.handlers: dict[str, list[Callable]] = {name: [] for name in EVENTS}
        self.on_level = self.handlers["level"]
        self.on_pulse = self.handlers["pulse"]
        self.on_tone = self.handlers["tone"]
        self.on_serial = self.handlers["serial"]
        self.on_sample = self.handlers["sample"]
        self.on_pwm = self.handlers["pwm"]

    def attach(self, device: Device) -> Device:
        """Plug a device into the pins; it sees every event from now on."""
        self.devices.append(device)
        for name, handlers in self.handlers.items():
            method = getattr(device, name, None)
            if method is not None and getattr(method, "__func__", None) is not _DEFAULTS[name]:
                handlers.append(method)
        return device

    def sample(self, t: int, pin: int) -> int:
        """Level of an input pin at time t: the first device that drives it, else 0."""
        for sample in self.on_sample:
            v = sample(t, pin)
            if v is not None:
                return v & 1
        return 0

    def ins_value(self, t: int) -> int:
        """INS: output pins read their own latch, inputs read the devices."""
        dirs, outs = self.words[2], self.words[1]
        value = outs & dirs
        if self.on_sample:  # else every input reads 0
            for p in range(16):
                if not dirs >> p & 1 and self.sample(t, p):
                    value |= 1 << p
        return value

    def in_bit(self, t: int, pin: int) -> int:
        """One pin read (IN9, ...): an output reads its latch, an input asks the devices."""
        w = self.words
        if w[2] >> pin & 1:
            return w[1] >> pin & 1
        for sample in self.on_sample:  # _sample, inlined: this is the sensor loop's read
            v = sample(t, pin)
            if v is not None:
                return v & 1
        return 0

    def sync(self, t: int) -> None:
        """Tell the devices about every pin whose direction or driven level changed."""
        dirs, outs = self.words[2], self.words[1]
        ld, lo = self.ldirs, self.louts
        changed = (dirs ^ ld) | ((outs ^ lo) & dirs)
        self.ldirs, self.louts = dirs, outs
        if changed and self.on_level:
            for p in range(16):
                if changed >> p & 1:
                    out = bool(dirs >> p & 1)
                    v = outs >> p & 1
                    for level in self.on_level:
                        level(t, p, v, out)

    def set_pin(self, t: int, pin: int, direction: int | None, out: int | None) -> None:
        pin &= 15
        bit = 1 << pin
        w = self.words
        if direction is not None:
            w[2] = (w[2] | bit) if direction else (w[2] & ~bit & 0xFFFF)
        if out is not None:
            w[1] = (w[1] | bit) if out else (w[1] & ~bit & 0xFFFF)
        if w[2] != self.ldirs or w[1] != self.louts:  # else _sync has nothing to tell
            self.sync(t)

    def pin_op(self, t: int, pin: int, what: str) -> None:
        """HIGH LOW TOGGLE INPUT OUTPUT REVERSE (pin numbers above 15 use their low 4 bits)."""
        p = pin & 15
        if what == "HIGH":
            self.set_pin(t, p, 1, 1)
        elif what == "LOW":
            self.set_pin(t, p, 1, 0)
        elif what == "TOGGLE":
            self.set_pin(t, p, 1, (self.words[1] >> p & 1) ^ 1)
        elif what == "INPUT":
            self.set_pin(t, p, 0, None)
        elif what == "OUTPUT":
            self.set_pin(t, p, 1, None)
        else:  # REVERSE
            self.set_pin(t, p, (self.words[2] >> p & 1) ^ 1, None)

    def pulsout(self, t: int, pin: int, d: int) -> int:
        """PULSOUT: pin made an output, inverted for d × 2 µs, restored."""
        p = pin & 15
        w = self.words
        w[2] |= 1 << p  # the pin becomes an output (in a servo loop it is one already)
        if w[2] != self.ldirs or w[1] != self.louts:
            self.sync(t)
        width = 2 * d
        if width:
            for pulse in self.on_pulse:
                pulse(t, p, width)
        return t + width

    def wait_level(self, t: int, pin: int, level: int, limit_us: int, step: int = 2) -> int | None:
        """First time ≥ t (in `step` µs) at which the pin reads `level`, or None within limit_us."""
        if not self.on_sample:  # no device drives any pin: all read 0
            return t if level == 0 else None
        end = t + limit_us
        while t <= end:
            if self.sample(t, pin) == level:
                return t
            t += step
        return None

    def pulsin(self, t: int, pin: int, state: int) -> tuple[int, int]:
        """PULSIN: wait for an edge into `state`, time the pulse in 2 µs units; 0 after 131 ms."""
        p = pin & 15
        self.set_pin(t, p, 0, None)
        s = state & 1
        limit = 131_070
        # the start edge: the pin must first be in the other state, then change to s
        t0 = self.wait_level(t, p, 1 - s, limit)
        if t0 is None:
            return t + limit, 0
        t1 = self.wait_level(t0, p, s, limit - (t0 - t))
        if t1 is None:
            return t + limit, 0
        t2 = self.wait_level(t1, p, 1 - s, limit)
        if t2 is None:
            return t1 + limit, 0
        return t2, min((t2 - t1) // 2, 0xFFFF)

    def rctime(self, t: int, pin: int, state: int) -> tuple[int, int]:
        """RCTIME: 2 µs units while the pin stays in `state`; 1 if it is not in it; 0 past 65535."""
        p = pin & 15
        self.set_pin(t, p, 0, None)
        s = state & 1
        level = self.sample(t, p) if self.on_sample else 0
        if level != s:
            return t + 2, 1
        t1 = self.wait_level(t, p, 1 - s, 131_070)
        if t1 is None:
            return t + 131_072, 0
        return t1, max(1, (t1 - t) // 2)

    def count(self, t: int, pin: int, ms: int) -> tuple[int, int]:
        """COUNT: full cycles seen on the pin during ms milliseconds (sampled every 4 µs)."""
        p = pin & 15
        self.set_pin(t, p, 0, None)
        end = t + ms * 1000
        if not self.on_sample:
            return end, 0
        cycles = 0
        first = last = self.sample(t, p)
        edges = 0
        tt = t + 4
        while tt < end:
            v = self.sample(tt, p)
            if v != last:
                edges += 1
                last = v
                if v == first and edges % 2 == 0:
                    cycles += 1
            tt += 4
        return end, min(cycles, 0xFFFF)

    def freqout(self, t: int, pin: int, ms: int, f1: int, f2: int) -> int:
        """FREQOUT: a tone burst event; the pin is an output (left low) for ms milliseconds."""
        p = pin & 15
        bit = 1 << p
        w = self.words
        w[2] |= bit  # an output (in a sensor loop it is one already) ...
        w[1] &= ~bit & 0xFFFF  # ... left low
        if w[2] != self.ldirs or w[1] != self.louts:
            self.sync(t)
        dur = ms * 1000
        for tone in self.on_tone:
            tone(t, p, dur, f1, f2)
        return t + dur

    def dtmfout(self, t: int, pin: int, on: int, off: int, keys: Iterable[int]) -> int:
        """DTMFOUT: each key a two-tone burst of `on` ms, then `off` ms of silence; pin -> input."""
        p = pin & 15
        self.set_pin(t, p, 1, 0)
        for k in keys:
            lo, hi = _DTMF[k & 15]
            for tone in self.on_tone:
                tone(t, p, on * 1000, lo, hi)
            t += (on + off) * 1000
        self.set_pin(t, p, 0, None)
        return t

    def xout(self, t: int, mpin: int, zpin: int, items: Iterable[tuple[int, int]]) -> int:
        """XOUT: mpin a low output, zpin an input; assumes 60 Hz mains, 11 cycles per code sent."""
        self.set_pin(t, mpin, 1, 0)
        self.set_pin(t, zpin, 0, None)
        for _code, inv_cycles in items:
            cycles = inv_cycles ^ 0xFFFF  # each item carries ~cycles (tokens.md §4.1)
            t += cycles * 11 * 16_667
        return t

    def pwm(self, t: int, pin: int, duty: int, cycles: int) -> int:
        """PWM: `cycles` × 1.152 ms of output, then the pin becomes an input (EME-PWM)."""
        p = pin & 15
        self.set_pin(t, p, 1, None)
        dur = (cycles & 255) * 1152
        for pwm in self.on_pwm:
            pwm(t, p, dur, duty & 255)
        t += dur
        self.set_pin(t, p, 0, None)
        return t

    def nap(self, t: int, n: int) -> int:
        """NAP n: (2^n) x 18 ms of low power, ended by a watchdog reset (M22 p.285-286)."""
        return self.watchdog_sleep(t, 1, 18_000 << (n & 7))

    def sleep(self, t: int, s: int) -> int:
        """SLEEP: seconds rounded up to 2.304 s periods, one watchdog wake each (M22 p.441)."""
        return self.watchdog_sleep(t, -(-s * 1000 // 2304), 2_304_000)

    def watchdog_sleep(self, t: int, naps: int, period_us: int) -> int:
        """`naps` watchdog periods of low power. Each ends with the reset's output glitch: for
        the last 18 ms of the period every output pin is an input, then the outputs come back
        (M22 p.286: "all pins are inputs for ~18 ms, then restored")."""
        w = self.words
        for _ in range(naps):
            t += period_us - _GLITCH_US
            dirs = w[2]
            if dirs:
                w[2] = 0
                self.sync(t)
                w[2] = dirs
                self.sync(t + _GLITCH_US)
            t += _GLITCH_US
        return t

    def shiftout(self, t: int, dpin: int, cpin: int, mode: int,
                  items: Iterable[tuple[int, int]]) -> int:
        """SHIFTOUT: clock and data outputs; per bit: data set, clock high 14 µs, low 46 µs."""
        self.set_pin(t, cpin, 1, 0)
        self.set_pin(t, dpin, 1, None)
        for bits, value in items:
            bits = bits & 31 or 16
            order = range(bits - 1, -1, -1) if mode & 1 else range(bits)
            for i in order:
                self.set_pin(t, dpin, 1, value >> i & 1)
                self.set_pin(t, cpin, 1, 1)
                t += 14
                self.set_pin(t, cpin, 1, 0)
                t += 46
        return t

    def shiftin(self, t: int, dpin: int, cpin: int, mode: int,
                 counts: Iterable[int]) -> tuple[int, list[int]]:
        """SHIFTIN: MSBPRE 0, LSBPRE 1, MSBPOST 2, LSBPOST 3; bits land in the low end."""
        self.set_pin(t, cpin, 1, 0)
        self.set_pin(t, dpin, 0, None)
        out = []
        for bits in counts:
            bits = bits & 31 or 16
            value = 0
            for i in range(bits):
                if mode & 2:  # POST: clock, then sample
                    self.set_pin(t, cpin, 1, 1)
                    t += 14
                    self.set_pin(t, cpin, 1, 0)
                    b = self.in_bit(t, dpin & 15)
                    t += 46
                else:
                    b = self.in_bit(t, dpin & 15)
                    self.set_pin(t, cpin, 1, 1)
                    t += 14
                    self.set_pin(t, cpin, 1, 0)
                    t += 46
                if mode & 1:  # LSB first
                    value |= b << i
                else:
                    value = (value << 1) | b
            out.append(value & 0xFFFF)
        return t, out

    def button(self, t: int, pin: int, down: int, delay: int, rate: int, ws: int,
                target: int) -> tuple[int, int, bool]:
        """BUTTON (workspace algorithm chosen, see stampgen.vm): returns (t, new ws, branch)."""
        p = pin & 15
        self.set_pin(t, p, 0, None)
        pressed = self.in_bit(t, p) == (down & 1)
        delay &= 255
        ws &= 255
        if not pressed:
            act, ws = False, 0
        elif delay == 0:
            act = True
        elif ws == 0:
            act, ws = True, delay
        elif delay == 255:
            act = False
        else:
            ws -= 1
            act = ws == 0
            if act:
                ws = max(1, rate & 255)
        return t, ws, act == bool(target & 1)
