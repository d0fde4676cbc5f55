"""`simulate --robots N`: one firmware image on N robots drawn from the population.

Robot i (0-based) of `--robots N --seed S` is `random:S+i`, so any robot of a Monte-Carlo run
can be replayed alone with `simulate --robot random:SEED`. A robot succeeds when it reached
the target with no collision.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stampgen.sim.errors import SimValueError
from stampgen.sim.loop import SimResult, run_image
from stampgen.sim.population import draw
from stampgen.sim.world import World


@dataclass(frozen=True)
class RobotRun:
    """One robot's outcome (the trace kept for the plot)."""

    seed: int
    reached: bool
    collisions: int
    final_error_cm: float
    x: np.ndarray
    y: np.ndarray

    @property
    def success(self) -> bool:
        return self.reached and self.collisions == 0


def run_population(
    image: bytes, world: World, n: int, seed: int, *, max_time_s: float, centred: bool = True
) -> list[RobotRun]:
    """Run `image` on robots random:seed .. random:seed+n-1 in `world`."""
    if not 1 <= n <= 100_000:
        raise SimValueError(f"robots must be in [1, 100000], got {n}", name="robots", value=n)
    runs = []
    for i in range(n):
        truth = draw(seed + i, centred=centred)
        result: SimResult = run_image(
            image, world, max_time_s=max_time_s, robot=truth.robot(), params=truth.params()
        )
        _, x, y, _ = result.arrays()
        s = result.summary
        runs.append(RobotRun(seed + i, s.reached, s.collisions, s.final_error_cm, x, y))
    return runs


def _stat(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {
        "median": round(float(np.median(a)), 3),
        "p90": round(float(np.percentile(a, 90)), 3),
        "max": round(float(a.max()), 3),
    }


def population_summary(runs: list[RobotRun], world: World, label: str) -> dict[str, Any]:
    """The `--json` document: counts, the final error's distribution, who failed."""
    ok = [r for r in runs if r.success]
    return {
        "robots": len(runs),
        "reached": len(ok),
        "success_rate": round(len(ok) / len(runs), 4),
        "final_error_cm": _stat([r.final_error_cm for r in runs]),
        "collided": sum(1 for r in runs if r.collisions),
        "seeds": [runs[0].seed, runs[-1].seed],
        "failed_seeds": [r.seed for r in runs if not r.success],
        "world": world.name,
        "tolerance_cm": world.tolerance_cm,
        "firmware": label,
    }


def population_text(out: dict[str, Any]) -> str:
    e = out["final_error_cm"]
    lines = [
        f"{out['world']}: {out['reached']} of {out['robots']} drawn robots (random:"
        f"{out['seeds'][0]}..{out['seeds'][1]}) reached the target within "
        f"{out['tolerance_cm']:g} cm with no collision",
        f"final error: median {e['median']:.1f} cm, 90th percentile {e['p90']:.1f} cm, "
        f"max {e['max']:.1f} cm; {out['collided']} robot(s) touched an obstacle or left the "
        "platform",
    ]
    if out["failed_seeds"]:
        shown = ", ".join(str(s) for s in out["failed_seeds"][:12])
        more = " ..." if len(out["failed_seeds"]) > 12 else ""
        lines.append(f"failed: random:{shown}{more} (replay one with --robot random:SEED)")
    return "\n".join(lines)


def verdict(out: dict[str, Any], min_success: float | None) -> tuple[int, str]:
    """Exit code and last line: 0 if every robot succeeded (or at least `min_success` did)."""
    n, k = out["robots"], out["reached"]
    if min_success is None:
        if k == n:
            return 0, f"ok: all {n} robots reached the target with no collision"
        return 1, f"FAILED: {n - k} of {n} robots did not reach the target with no collision"
    if not (math.isfinite(min_success) and 0.0 <= min_success <= 1.0):
        raise SimValueError(f"min_success must be a fraction in [0, 1], got {min_success:g}",
                            name="min_success", value=min_success)
    if k >= min_success * n - 1e-9:
        return 0, f"ok: {k} of {n} robots succeeded (at least {min_success:g} of them needed)"
    return 1, (f"FAILED: only {k} of {n} robots succeeded ({k / n:.2f}; --min-success "
               f"{min_success:g})")


def population_command(
    image: bytes,
    label: str,
    world: World,
    n: int,
    seed: int,
    *,
    max_time: float,
    plot: str | None,
    as_json: bool,
    min_success: float | None,
    echo: Any,
    echo_err: Any,
) -> int:
    """Run, print (text or JSON), plot; return the exit code (the last line says why)."""
    if min_success is not None:
        verdict({"robots": 1, "reached": 1}, min_success)  # validate before the runs
    if plot:
        from stampgen.sim.plot import pyplot

        pyplot()
    runs = run_population(image, world, n, seed, max_time_s=max_time)
    out = population_summary(runs, world, label)
    if plot:
        from stampgen.sim.plot import plot_population

        plot_population(plot, world, [(runs, f"{label} on {n} drawn robots")],
                        title=f"{world.name}: {label}, {n} drawn robots (random:{seed}..)")
    code, last = verdict(out, min_success)
    if as_json:  # stdout stays one JSON document; the verdict is stderr's last line
        echo(json.dumps(out))
        echo_err(last)
    else:
        echo(population_text(out))
        echo(last)
    return code
