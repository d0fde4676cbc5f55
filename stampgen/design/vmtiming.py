"""Measure the servo-loop passes of a built program on the virtual BS2 (`build --timing vm`).

The statement model of timing.py is an estimate; the virtual BS2 (stampgen.vm) runs the exact
token image with its own instruction timing. This runs the image for a few virtual seconds on a
bench (wheels free, nothing in front of the IR headlights), records when each left-servo pulse
starts and how wide both pulses are, and returns T_exe for every kind of pass:
T_exe = pulse-to-pulse time - both widths - the pass's PAUSE (eq. 3 solved for T_exe).
"""

from __future__ import annotations

import statistics

from stampgen.errors import StampgenError

LEFT, RIGHT = 13, 12
IR_RECEIVERS = (9, 0)  # read 1 = nothing seen


def measure_passes(image: bytes, sequence: list[str], pauses: dict[str, int],
                   seconds: float = 4.0, ir_level: int = 1) -> dict[str, float] | None:
    """Median T_exe (ms) of each pass name, None if some pass never ran (program ended).

    `sequence` is the order the passes repeat in, starting with the loop's first pass.
    `ir_level` is what the IR receivers read: 1 = nothing in front, 0 = an obstacle always.
    """
    try:
        from stampgen.vm.devices import Device
        from stampgen.vm.machine import Machine
    except ImportError as exc:  # pragma: no cover - the VM is part of the package
        raise StampgenError(f"--timing vm: the virtual BS2 is not available ({exc})") from None

    class Bench(Device):
        """Remembers the servo pulses; the IR receivers read `ir_level`."""

        def __init__(self) -> None:
            self.starts: list[float] = []
            self.widths: dict[int, list[float]] = {LEFT: [], RIGHT: []}

        def pulse(self, t_us: float, pin: int, width_us: float) -> None:
            if pin == LEFT:
                self.starts.append(t_us)
            if pin in self.widths:
                self.widths[pin].append(width_us)

        def sample(self, t_us: float, pin: int) -> int | None:
            return ir_level if pin in IR_RECEIVERS else None

    bench = Bench()
    machine = Machine(image)
    machine.attach(bench)
    machine.run(until_us=seconds * 1e6)
    samples: dict[str, list[float]] = {name: [] for name in sequence}
    n = min(len(bench.starts), len(bench.widths[RIGHT])) - 1
    for k in range(n):
        name = sequence[k % len(sequence)]
        gap_ms = (bench.starts[k + 1] - bench.starts[k]) / 1000
        pulses_ms = (bench.widths[LEFT][k] + bench.widths[RIGHT][k]) / 1000
        samples[name].append(gap_ms - pulses_ms - pauses[name])
    if any(not v for v in samples.values()):
        return None
    return {name: statistics.median(v) for name, v in samples.items()}
