"""Sweep speed: the host float model over 10,000 (k1, k2) pairs x 60 s of robot time.

Goal (issue 6): at most 1 s of wall time for the whole grid (100 k1 values x 100 k2 values),
in the bundled `square` world (bounds checked, so the paths are sampled every 8 control
periods) and, for comparison, in an open world where only the final state is kept. A third
line, without a goal, sweeps `square_obstacle` the way `stampgen sweep` does there: the model
sees the can with its IR headlights and swerves by eq. (5) like the firmware.
Run: python bench/bench_sweep.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from stampgen.design.robot import DEFAULT_ROBOT  # noqa: E402
from stampgen.sim.commands import (  # noqa: E402
    avoidance_of,
    firmware_period_ms,
    reference_firmware,
)
from stampgen.sim.sweep import sweep  # noqa: E402
from stampgen.sim.world import World, load_world  # noqa: E402

GOAL_S = 1.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    k1 = np.linspace(0.1, 10.0, 100)
    k2 = np.linspace(0.0, 20.0, 100)
    square = load_world("square")
    open_floor = World(name="open", start=square.start, waypoints=square.waypoints)
    # the host model samples the control law as often as the firmware does (`sweep`'s default)
    period_s = firmware_period_ms(reference_firmware(square, DEFAULT_ROBOT, None, 2.0)) / 1000.0
    print(f"control period {1000 * period_s:.2f} ms ({60 / period_s:.0f} steps per pair)")
    obstacle = load_world("square_obstacle")
    avoid = avoidance_of(reference_firmware(obstacle, DEFAULT_ROBOT, None, 2.0).record)
    cases = [  # world, eq. (5) avoidance, held to the goal
        (square, None, True),
        (open_floor, None, True),
        (obstacle, avoid, False),
    ]
    ok = True
    for world, avoidance, goal in cases:
        walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = sweep(k1, k2, world, duration_s=60.0, period_s=period_s, avoidance=avoidance)
            walls.append(time.perf_counter() - t0)
        wall = statistics.median(walls)
        label = world.name + (" (eq. 5 IR avoidance)" if avoidance else "")
        print(
            f"{label:37s} {result.reached.size} pairs x 60 s: {wall:.3f} s wall (median of "
            f"{args.repeat}), {int(result.success.sum())} succeed"
            + (f" (goal <= {GOAL_S:g} s)" if goal else " (for comparison)")
        )
        ok = ok and (wall <= GOAL_S or not goal)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
