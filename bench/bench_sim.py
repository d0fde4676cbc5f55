"""Closed-loop speed: virtual seconds of Boe-Bot mission per wall second.

Goal (issue 6): a 60 s virtual mission in closed loop (the generated firmware on the virtual
BS2, the simulated robot, the world) at least 1000x real time, i.e. in 60 ms of wall time.
Two missions, both built with `stampgen build` defaults (k1 = 1, k2 = 10) and long enough to
keep the robot driving for the whole 60 s:

* path following on a waypoint tour (servo pulses only: the robot model's motion core);
* obstacle avoidance on the same tour inside walls with a can by the first leg (one IR burst
  and one cone query per loop as well).

A third line, for comparison and without a goal, runs RBB's IR roaming program (golden
corpus) in the walled box: two IR bursts per loop and a turn every few loops.

Each mission is timed cold (the process-wide compiled-code cache cleared before the run:
compile included) and warm (its blocks already compiled, as in a sweep); the goal is held to
the cold figure.
Run: python bench/bench_sim.py [--repeat N] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stampgen.sim.firmware import build_firmware  # noqa: E402
from stampgen.sim.geometry import Circle  # noqa: E402
from stampgen.sim.loop import run_image  # noqa: E402
from stampgen.sim.world import Bounds, Pose, World, load_world  # noqa: E402
from stampgen.vm.cache import DEFAULT_CACHE  # noqa: E402

GOAL = 1000.0
MISSION_S = 60.0
CORPUS = ROOT.parent / "shared" / "corpus"

# three laps of an 80 cm square: ~960 cm, more than 60 s at the Boe-Bot's ~16 cm/s
TOUR = World(
    name="tour",
    start=Pose(0.0, 0.0, 0.0),
    waypoints=tuple([(80.0, 0.0), (80.0, 80.0), (0.0, 80.0), (0.0, 0.0)] * 3),
    bounds=Bounds(-40.0, -40.0, 120.0, 120.0),
)
# the same tour between walls the IR sees, with a can just beside the first leg
WALLED_TOUR = replace(
    TOUR,
    name="walled tour",
    bounds=Bounds(-40.0, -40.0, 120.0, 120.0, walls=True),
    obstacles=(Circle(40.0, -2.0, 6.0, "can"),),
)


def timed(image: bytes, world: World, repeat: int,
          cold: bool) -> tuple[float, float, float]:
    """(median wall s, median CPU s, virtual s) of `repeat` full runs, each with the code
    cache cleared first if `cold`.

    The goal is on wall time; the process's CPU time is printed beside it because on a busy
    machine (this one is shared) the wall time also counts the time others had the core.
    """
    walls, cpus, virtual = [], [], 0.0
    for _ in range(repeat):
        if cold:
            DEFAULT_CACHE.clear()
        t0, c0 = time.perf_counter(), time.process_time()
        result = run_image(image, world, max_time_s=MISSION_S, stop_at_rest=False)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        virtual = result.virtual_s
    return statistics.median(walls), statistics.median(cpus), virtual


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()

    follow = build_firmware(1.0, 10.0, TOUR).image
    avoid = build_firmware(1.0, 10.0, WALLED_TOUR, template="obstacle_avoidance").image
    roam = bytes.fromhex(json.loads((CORPUS / "boebot_ir_roam.json").read_text())["eeprom"])
    cases = [  # label, image, world, held to the goal
        ("path following, waypoint tour", follow, TOUR, True),
        ("obstacle avoidance, walled tour", avoid, WALLED_TOUR, True),
        ("RBB IR roaming, walled box", roam, load_world("waypoints_box"), False),
    ]
    ok = True
    for label, image, world, goal in cases:
        if args.profile:
            prof = cProfile.Profile()
            prof.runcall(run_image, image, world, max_time_s=MISSION_S, stop_at_rest=False)
            print(label)
            pstats.Stats(prof).sort_stats("tottime").print_stats(12)
        for cold in (True, False):
            wall, cpu, virtual = timed(image, world, args.repeat, cold)
            ratio = virtual / wall
            print(
                f"{label:32s} {'cold' if cold else 'warm'} {virtual:4.0f} s virtual in "
                f"{1000 * wall:5.1f} ms wall, {1000 * cpu:5.1f} ms CPU "
                f"(medians of {args.repeat}): {ratio:5.0f}x real time"
                + ((f" (goal {GOAL:.0f}x)" if cold else "") if goal else " (for comparison)")
            )
            if cold:
                ok = ok and (ratio >= GOAL or not goal)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
