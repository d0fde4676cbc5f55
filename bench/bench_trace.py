"""Memory and speed of `stampgen emulate --trace` on a TOGGLE loop (the most events per second).

Goal: peak RSS independent of the trace's length (it is streamed to a temporary file, not held
in memory): within a few MiB of the same run without --trace. On main before issue 9 it grew
by about 360 bytes per event (600 virtual s, 1.3 million events: 237 MiB).

    python bench/bench_trace.py [VIRTUAL_SECONDS]     (default 120)
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TOGGLE = "' {$STAMP BS2}\n' {$PBASIC 2.5}\nDO\n  TOGGLE 0\nLOOP\n"
STAMPGEN = [sys.executable, "-c", "from stampgen.cli import main; main()"]
GOAL_EXTRA_MIB = 10.0


def run(args: list[str]) -> tuple[float, float]:
    """(wall seconds, peak RSS in MiB) of one stampgen process."""
    t0 = time.perf_counter()
    p = subprocess.Popen([*STAMPGEN, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode:
        raise SystemExit(f"stampgen {' '.join(args)}: exit {p.returncode}")
    return time.perf_counter() - t0, usage.ru_maxrss / 1024


def main() -> None:
    seconds = sys.argv[1] if len(sys.argv) > 1 else "120"
    with tempfile.TemporaryDirectory() as tmp:
        prog = Path(tmp) / "toggle.bs2"
        prog.write_text(TOGGLE)
        trace = Path(tmp) / "t.csv"
        plain = [run(["emulate", str(prog), "--max-time", seconds]) for _ in range(3)]
        traced = [run(["emulate", str(prog), "--max-time", seconds, "--trace", str(trace)])
                  for _ in range(3)]
        events = sum(1 for _ in trace.open()) - 1
        size = trace.stat().st_size
    base = statistics.median(r for _, r in plain)
    peak = statistics.median(r for _, r in traced)
    print(f"TOGGLE loop, {seconds} virtual s: {events} events, {size / 1e6:.1f} MB of CSV")
    print(f"  without --trace: median wall {statistics.median(w for w, _ in plain):.2f} s, "
          f"peak RSS {base:.1f} MiB")
    print(f"  with --trace:    median wall {statistics.median(w for w, _ in traced):.2f} s, "
          f"peak RSS {peak:.1f} MiB (+{peak - base:.1f}; goal < +{GOAL_EXTRA_MIB:g})")


if __name__ == "__main__":
    main()
