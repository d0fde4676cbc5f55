"""Speed of the design package: the host reference model and `stampgen build`.

Goal: the reference model runs 10,000 (k1, k2) pairs x 60 s of robot time in about 1 s (the
simulation engineer's sweep uses it); one build (render, time, tokenize, measure on the VM)
takes well under a second.

    python bench/bench_design.py
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from stampgen.design import plan
from stampgen.design.plan import BuildOptions, build
from stampgen.design.reference import simulate
from stampgen.design.render import environment
from stampgen.design.robot import DEFAULT_ROBOT


def median_time(fn, repeats: int = 3) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


GOAL_REFERENCE_S = 1.0  # 10,000 pairs x 60 s of the reference model
GOAL_BUILD_S = 1.0  # one build, "well under a second"


def main() -> None:
    rng = np.random.default_rng(0)
    k1 = rng.uniform(0.1, 10, 10_000)
    k2 = rng.uniform(0, 20, 10_000)
    ideal = median_time(lambda: simulate(k1, k2, duration=60, record_every=None))
    sat = median_time(lambda: simulate(k1, k2, duration=60, record_every=None,
                                       v_max=DEFAULT_ROBOT.v_max_cm_s, stop_radius=1.0))
    steps = round(60 / 0.0246)
    print(f"reference model, 10000 pairs x 60 s ({steps} steps): ideal {ideal:.3f} s, "
          f"saturated with stop radius {sat:.3f} s (median of 3; "
          f"{sat / GOAL_REFERENCE_S:.2f} x the {GOAL_REFERENCE_S:g} s goal)")
    print(f"  = {10_000 * steps / sat / 1e6:.1f} M robot-steps per second")
    # figure 8's can on the way to (100, 50): the IR headlights and eq. (5) in every run
    can = median_time(lambda: simulate(k1, k2, duration=60, record_every=None,
                                       v_max=DEFAULT_ROBOT.v_max_cm_s, stop_radius=1.0,
                                       obstacles=[(50.0, 25.0, 8.0)]))
    print(f"  with IR and eq. (5) past a can: {can:.3f} s ({can / sat:.1f} x without)")
    def cold_build(opts: BuildOptions) -> None:
        """What `stampgen build` does in its process: nothing compiled or tokenized yet."""
        environment.cache_clear()
        plan._compile.cache_clear()
        build(opts)

    for timing in ("model", "vm"):
        for template in ("path_following", "obstacle_avoidance"):
            opts = BuildOptions(template=template, telemetry=10, timing=timing)
            t = median_time(lambda opts=opts: cold_build(opts))
            print(f"build {template:18s} --telemetry 10 --timing {timing:5s}: {t * 1000:6.1f} ms "
                  f"({t / GOAL_BUILD_S:.3f} x the {GOAL_BUILD_S:g} s goal)")


if __name__ == "__main__":
    main()
