"""Virtual BS2 speed: emulated statements per wall second on compute-bound programs.

Goal (issue 4): at least 2,000,000 statements per second on the compute benchmark (nested FOR
loops with arithmetic, READ/WRITE and GOSUB), 500x a real BS2's ~4000/s. The figure is the one
`stampgen emulate --stats` reports (statements / wall seconds of Machine.run, compile included).
Each program is timed cold (every run with a fresh stampgen.vm.cache.CodeCache: compile
included) and warm (a cache already holding the program's blocks, as in a sweep); the goal is
held to the cold figure.
Run: python bench/bench_vm.py [--repeat N] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stampgen.pbasic import tokenize  # noqa: E402
from stampgen.vm import Machine, StopReason  # noqa: E402
from stampgen.vm.cache import CodeCache  # noqa: E402

GOAL = 2_000_000
HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"

PROGRAMS = {
    # the benchmark: nested FOR loops, arithmetic, READ/WRITE, GOSUB
    "compute": HEAD + """
i VAR Word
j VAR Byte
x VAR Word
y VAR Byte
z VAR Word
FOR i = 1 TO 2000
  FOR j = 0 TO 49
    x = x + j * 3 // 7
    WRITE j, x
    READ j, y
    GOSUB Mix
  NEXT
NEXT
DEBUG DEC z, CR
END
Mix:
  z = z ^ y + i
  RETURN
""",
    # pure arithmetic in a DO loop with an IF exit
    "arith": HEAD + """
a VAR Word
b VAR Word
c VAR Word
DO
  a = a + 1
  b = b + a * 3 & $FF
  c = c ^ b << 1
  IF a = 20000 THEN EXIT
LOOP
DEBUG DEC c, CR
END
""",
    # the Boe-Bot servo loop (I/O helpers on the hot path)
    "servo": HEAD + """
n VAR Word
FOR n = 1 TO 20000
  PULSOUT 13, 850
  PULSOUT 12, 650
  PAUSE 20
NEXT
END
""",
}


def run_once(image: bytes, cache: CodeCache) -> tuple[int, float, Machine]:
    m = Machine(image, cache=cache)
    t0 = time.perf_counter()
    reason = m.run(until_us=1e12)
    wall = time.perf_counter() - t0
    assert reason is StopReason.END, reason
    return m.statements, wall, m


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per program (default 5)")
    parser.add_argument("--profile", action="store_true", help="profile the compute benchmark")
    args = parser.parse_args()
    images = {name: tokenize(src).eeprom for name, src in PROGRAMS.items()}
    result = 0
    for name, image in images.items():
        cold, warm = [], []
        shared = CodeCache()
        run_once(image, shared)  # fills the warm cache
        for _ in range(args.repeat):  # interleaved, so that the machine's load hits both alike
            n, wall, m = run_once(image, CodeCache())
            cold.append(n / wall)
            n, wall, m = run_once(image, shared)
            warm.append(n / wall)
        med = statistics.median(cold)
        line = (f"{name:8s} {n:9d} statements  {m.time_us / 1e6:9.1f} virtual s  "
                f"median cold {med / 1e6:5.2f} M statements/s  = {med / 4000:6.0f}x a real BS2"
                f", warm {statistics.median(warm) / 1e6:5.2f} M")
        if name == "compute":
            ok = med >= GOAL
            line += f"  (goal {GOAL / 1e6:.1f} M: {'met' if ok else 'NOT met'})"
            result = 0 if ok else 1
        print(line)
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        run_once(images["compute"], CodeCache())
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(8)
    return result


if __name__ == "__main__":
    raise SystemExit(main())
