"""The virtual BS2's device interface: how simulated hardware sees the Stamp's pins.

A device is attached to a Machine and receives the pins' output events, each stamped with the
virtual time (microseconds since reset) at which it *starts*. When the program reads an input
pin (IN0..IN15, INS, PULSIN, RCTIME, COUNT, SERIN, BUTTON, ...) the machine asks its devices for
the level at the virtual time of the read; the first device that answers (not None) wins, and an
undriven input reads 0.

Every method has a do-nothing default, so a device overrides only what it cares about. Events
are delivered in virtual-time order. Pin numbers are 0..15; DEBUG and SEROUT 16 are reported as
serial bytes on pin 16.

Event order inside one instruction: a pin that an instruction makes an output reports `level`
first, then the instruction's own event (`pulse`, `tone`, `serial`, `pwm`). A PULSOUT is only a
`pulse` (the pin returns to its level), not two `level` events. DEBUG bytes are `serial(t, 16,
byte, 9600)`, one per byte, 1.04 ms apart. In 7E1 baud modes `byte` is the 8-bit frame (even
parity in bit 7). A NAP, and each 2.304 s of a SLEEP, ends with every output reported as an input
(`level(..., output=False)`) for 18 ms and then as an output again: the watchdog reset's glitch.
Flow-control pins of SERIN/SEROUT are plain `level` events (SERIN) and `sample` reads (SEROUT).
"""

from __future__ import annotations


class Device:
    """Base class for anything plugged into the virtual BS2's pins."""

    def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
        """The pin's driven state changed: `value` 0/1, `output` False when it became an input."""

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        """PULSOUT: the pin is inverted for `width_us` starting at `t_us`, then restored."""

    def tone(self, t_us: float, pin: int, duration_us: float, freq1: int, freq2: int) -> None:
        """FREQOUT / DTMFOUT burst: `freq2` is 0 for a single tone (Hz as the program gave them)."""

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        """One byte sent by SEROUT on `pin`, or by DEBUG (pin 16, 9600 baud)."""

    def sample(self, t_us: float, pin: int) -> int | None:
        """Level (0/1) this device drives on input `pin` at `t_us`, or None if it does not."""
        return None

    def pwm(self, t_us: float, pin: int, duration_us: float, duty: int) -> None:
        """PWM: `duration_us` of output averaging duty/256 of 5 V, then the pin becomes an input."""

    def receive(self, t_us: float, pin: int, baud: int) -> int | None:
        """The next byte this device sends to SERIN on `pin` (0..15), or None if it has none now.

        SERIN asks again every virtual millisecond until its timeout. Pin 16 (DEBUGIN) is fed with
        `Machine.feed_input` instead.
        """
        return None

    def finish(self, t_us: float) -> None:
        """`Machine.run` returned at `t_us` (END, STOP, time limit, waiting for input): flush
        state up to then. Called at the end of every `run`, so possibly many times."""


class EventLog(Device):
    """Records every output event as a tuple `(kind, t_us, pin, ...)`, in delivery order.

    For tests and tools that want to see what a program did to its pins; it drives no input.
    """

    def __init__(self) -> None:
        self.events: list[tuple[object, ...]] = []

    def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
        self.events.append(("level", t_us, pin, value, output))

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.events.append(("pulse", t_us, pin, width_us))

    def tone(self, t_us: float, pin: int, duration_us: float, freq1: int, freq2: int) -> None:
        self.events.append(("tone", t_us, pin, duration_us, freq1, freq2))

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        self.events.append(("serial", t_us, pin, byte, baud))

    def pwm(self, t_us: float, pin: int, duration_us: float, duty: int) -> None:
        self.events.append(("pwm", t_us, pin, duration_us, duty))

    def of(self, kind: str, pin: int) -> list[tuple[object, ...]]:
        """The events of one kind on one pin."""
        return [e for e in self.events if e[0] == kind and e[2] == pin]
