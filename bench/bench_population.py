"""Issue 11's acceptance numbers: real (drawn) robots, with and without calibration.

* baseline: the default firmware (built for the ideal robot) on N drawn robots, figure 6
  mission (square world, target (100, 50)): how many end within 5 cm, and within the world's
  3 cm tolerance;
* the loop, per robot random:S: `calibrate --robot random:S` -> `build --calibration` ->
  `simulate --robot random:S`, figure 6 (within 5 cm) and figure 8 (square_obstacle: the
  world's 3 cm tolerance, no collision);
* the ideal robot on 5 m (12 bearings) and 7 m (two 3.5 m legs, 8 bearings) missions.

    python bench/bench_population.py [--baseline 50] [--loop 20] [--seed 1] [--plot FILE.png]

`--plot` draws the README figure: the baseline robots next to the same robots calibrated.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stampgen.design.calibrate import SimRig, run_procedure  # noqa: E402
from stampgen.design.robot import load_calibration  # noqa: E402
from stampgen.sim.firmware import build_firmware  # noqa: E402
from stampgen.sim.loop import run_image  # noqa: E402
from stampgen.sim.montecarlo import RobotRun  # noqa: E402
from stampgen.sim.population import draw  # noqa: E402
from stampgen.sim.world import Pose, World, load_world  # noqa: E402


def run_on(image: bytes, world: World, seed: int) -> RobotRun:
    truth = draw(seed)
    r = run_image(image, world, max_time_s=60.0, robot=truth.robot(), params=truth.params())
    _, x, y, _ = r.arrays()
    s = r.summary
    return RobotRun(seed, s.reached, s.collisions, s.final_error_cm, x, y)


def calibrated(seed: int, folder: Path) -> Path:
    cal = run_procedure(SimRig(draw(seed), seed=seed))
    path = folder / f"cal_{seed}.toml"
    path.write_text(cal.toml(f"random:{seed}"), encoding="utf-8")
    return path


def line(label: str, runs: list[RobotRun], within: float | None = None) -> str:
    errs = [r.final_error_cm for r in runs]
    if within is None:
        ok = sum(1 for r in runs if r.success)
    else:
        ok = sum(1 for r in runs if r.final_error_cm <= within and r.collisions == 0)
    rule = f"within {within:g} cm, no collision" if within is not None else "reached, no collision"
    return (f"{label}: {ok} of {len(runs)} {rule}; final error median "
            f"{statistics.median(errs):.1f} cm, max {max(errs):.1f} cm; "
            f"{sum(1 for r in runs if r.collisions)} collided")


def missions() -> list[str]:
    out = []
    worst = {}
    for dist, goals_of in (
        ("5 m", lambda a: ((round(500 * math.cos(a), 1), round(500 * math.sin(a), 1)),)),
        ("7 m", lambda a: (
            (round(350 * math.cos(a), 1), round(350 * math.sin(a), 1)),
            (round(350 * math.cos(a) - 350 * math.sin(a), 1),
             round(350 * math.sin(a) + 350 * math.cos(a), 1)))),
    ):
        bearings = ((0, 10, 20, 30, 45, 60, 75, 90, 135, 180, -100, -45) if dist == "5 m"
                    else (0, 30, 60, 90, 135, 180, -100, -45))
        errs = []
        for deg in bearings:
            world = World(name=dist, start=Pose(0.0, 0.0, 0.0),
                          waypoints=goals_of(math.radians(deg)), tolerance_cm=5.0)
            fw = build_firmware(1.0, 10.0, world)
            errs.append(run_image(fw.image, world, max_time_s=120.0).summary.final_error_cm)
        worst[dist] = max(errs)
        out.append(f"ideal robot, {dist} missions at {len(errs)} bearings: "
                   f"{sum(e <= 5.0 for e in errs)} within 5 cm; final error median "
                   f"{statistics.median(errs):.2f} cm, max {max(errs):.2f} cm")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=int, default=50)
    ap.add_argument("--loop", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--plot", default=None)
    ap.add_argument("--no-missions", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    fig6, fig8 = load_world("square"), load_world("square_obstacle")
    default6 = build_firmware(1.0, 10.0, fig6).image
    default8 = build_firmware(1.0, 10.0, fig8).image
    seeds = range(args.seed, args.seed + args.baseline)
    base6 = [run_on(default6, fig6, s) for s in seeds]
    print(line(f"uncalibrated, figure 6, {args.baseline} robots", base6, 5.0))
    print(line(f"uncalibrated, figure 6, {args.baseline} robots", base6))
    base8 = [run_on(default8, fig8, s) for s in seeds[: args.loop]]
    print(line(f"uncalibrated, figure 8, {args.loop} robots", base8))
    cal6, cal8 = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds[: max(args.loop, args.baseline if args.plot else 0)]:
            path = calibrated(s, Path(tmp))
            robot = load_calibration(path)
            fw6 = build_firmware(1.0, 10.0, fig6, robot=robot, calibration=str(path))
            cal6.append(run_on(fw6.image, fig6, s))
            if len(cal8) < args.loop:
                fw8 = build_firmware(1.0, 10.0, fig8, robot=robot, calibration=str(path))
                cal8.append(run_on(fw8.image, fig8, s))
    loop6 = cal6[: args.loop]
    print(line(f"calibrated, figure 6, {args.loop} robots", loop6, 5.0))
    print(line(f"calibrated, figure 6, {args.loop} robots", loop6))
    print(line(f"calibrated, figure 8, {args.loop} robots", cal8))
    if args.plot:
        from stampgen.sim.plot import plot_population

        plot_population(args.plot, fig6, [
            (base6, f"{len(base6)} drawn robots, default firmware (built for the ideal robot)"),
            (cal6, f"the same {len(cal6)} robots, each calibrated (stampgen calibrate)"),
        ], title="Figure 6 mission (k1 = 1, k2 = 10) on real robots: uncalibrated vs calibrated")
        print(f"wrote {args.plot}")
    if not args.no_missions:
        for text in missions():
            print(text)
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
