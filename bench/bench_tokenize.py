"""Tokenize every program of the golden corpus in one process; print the median time per program.

Goal (issue 3): a median of at most 2 ms per program on the project machine.
Run: python bench/bench_tokenize.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stampgen.pbasic import PBasicError, tokenize  # noqa: E402

CORPUS = ROOT.parent / "shared" / "corpus"
GOAL_MS = 2.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="passes over the corpus (default 5)")
    args = parser.parse_args()
    sources = [p.read_text(encoding="latin-1") for p in sorted(CORPUS.glob("*.bs2"))]
    if not sources:
        print(f"no corpus at {CORPUS}", file=sys.stderr)
        return 1
    per_program: list[float] = []  # best of the passes, per program
    ok_times: list[float] = []
    for src in sources:
        best = float("inf")
        compiled = True
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            try:
                tokenize(src)
            except PBasicError:
                compiled = False
            best = min(best, time.perf_counter() - t0)
        per_program.append(best)
        if compiled:
            ok_times.append(best)
    median_ms = statistics.median(per_program) * 1000
    print(f"programs: {len(sources)} ({len(ok_times)} compile)")
    print(f"median per program: {median_ms:.3f} ms (goal <= {GOAL_MS} ms)")
    print(f"median per compiling program: {statistics.median(ok_times) * 1000:.3f} ms")
    print(f"slowest program: {max(per_program) * 1000:.3f} ms")
    print(f"total, one pass: {sum(per_program) * 1000:.1f} ms")
    print(f"ratio to goal: {median_ms / GOAL_MS:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
