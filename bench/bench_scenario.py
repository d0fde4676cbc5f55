"""`stampgen test` speed: 10-minute scenarios (virtual time) in wall seconds, and files in
parallel.

Goal (issue 12): a 10-minute scenario runs in seconds. Four 600 s scenarios, each ending with
a step that waits the whole 10 minutes:

* pause: a program in PAUSE 60000 ten times, waiting for its final "done";
* input: a program waiting 10 minutes for DEBUGIN that never comes (the bench jumps the wait);
* servo: a servo loop sending a DEBUG counter every pass (24 000 passes, ~150 000 DEBUG bytes),
  waiting for a text it never sends (a check every virtual ms while bytes are on the wire);
* robot: the servo loop on the simulated Boe-Bot, waiting to reach a target it never reaches.

Then four copies of the servo scenario cut to 60 s, one process vs a pool (what `--jobs`
changes; the pool pays for its start-up).
Run: python bench/bench_scenario.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stampgen.scenario.parse import load_scenario  # noqa: E402
from stampgen.scenario.runner import available_cores, run_all, run_scenario  # noqa: E402

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
PROGRAMS = {
    "pause": 'i VAR Byte\nFOR i = 1 TO 10\n  PAUSE 60000\nNEXT\nDEBUG "done"\nEND\n',
    "input": "n VAR Byte\nDEBUGIN DEC n\n",
    "servo": "i VAR Word\nDO\n  PULSOUT 13, 850\n  PULSOUT 12, 650\n  DEBUG DEC i, CR\n"
    "  i = i + 1\n  PAUSE 20\nLOOP\n",
}
STEPS = {
    "pause": 'wait_debug = "done"\ntimeout = 601',
    "input": 'wait_debug = "never"\ntimeout = 600',
    "servo": 'wait_debug = "never"\ntimeout = 600',
    "robot": "expect_reached = {}\ntimeout = 600",
}


def write(folder: Path, name: str) -> Path:
    prog = "servo" if name == "robot" else name
    (folder / f"{prog}.bs2").write_text(HEAD + PROGRAMS[prog])
    world = 'world = "square"\n' if name == "robot" else ""
    path = folder / f"{name}.toml"
    path.write_text(f'program = "{prog}.bs2"\n{world}[[step]]\n{STEPS[name]}\n')
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name in STEPS:
            sc = load_scenario(write(folder, name))
            walls, virtual = [], 0.0
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                result = run_scenario(sc)
                walls.append(time.perf_counter() - t0)
                virtual = result.virtual_s
            wall = statistics.median(walls)
            print(f"{name:6s} {virtual:7.1f} s virtual in {wall:6.3f} s wall (median of "
                  f"{args.repeat}): {virtual / wall:8.0f}x real time")
        STEPS["servo"] = STEPS["servo"].replace("600", "60")
        copies = [load_scenario(write(folder, "servo"))] * 4
        for jobs in (1, available_cores()):
            walls = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                run_all(copies, jobs)
                walls.append(time.perf_counter() - t0)
            print(f"4 servo scenarios, --jobs {jobs}: {statistics.median(walls):6.3f} s wall")


if __name__ == "__main__":
    main()
