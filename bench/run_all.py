"""Run every benchmark in bench/, one process each, and show their figures.

Exits 1 when any benchmark does, and says why: which script failed, its exit code and the
lines it printed about a missed goal (or its last line when it printed none).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

#: lines a benchmark prints about a goal it missed
_MISSED = re.compile(r"NOT met|MISSED|FAIL|goal", re.IGNORECASE)


def reasons(output: str, code: int) -> list[str]:
    """Why a benchmark failed, from its own output: its goal lines, else its last line."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    missed = [ln for ln in lines if re.search(r"NOT met|MISSED|FAIL", ln)]
    goals = missed or [ln for ln in lines if _MISSED.search(ln)]
    return goals or lines[-1:] or [f"exit code {code} and no output"]


def main() -> int:
    here = Path(__file__).resolve().parent
    failures: list[tuple[str, int, list[str]]] = []
    for script in sorted(here.glob("bench_*.py")):
        print(f"== {script.name}", flush=True)
        proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True)
        sys.stdout.write(proc.stdout)
        sys.stderr.write(proc.stderr)
        if proc.returncode != 0:
            failures.append((script.name, proc.returncode,
                             reasons(proc.stdout + proc.stderr, proc.returncode)))
    if not failures:
        print("== all benchmarks met their goals")
        return 0
    print(f"== {len(failures)} benchmark(s) failed:")
    for name, code, why in failures:
        print(f"{name} (exit {code}):")
        for line in why:
            print(f"  {line}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
