"""sweep --firmware at scale: runs per CPU-second, Dask's per-task cost, the simulation share.

Three figures for docs/scaling.md, each saying what it measures:

* runs per CPU-second of 60 s missions (`square`, drawn robots, the firmware built for
  k1 = 1, k2 = 10), cold (the VM compiles the image in that run: a fresh process's first run
  of an image) and warm (the image's code already compiled in this process, as for every run
  of a batch after its first), in process CPU time;
* Dask's overhead per task on a LocalCluster of 2 worker processes: the wall time of 200
  trivial tasks submitted at once, per task (scheduler, serialisation, transfer);
* the share of the 2 workers' CPU time spent in simulation in a real `sweep --firmware` on
  that LocalCluster (the builds, deserialising, Dask's own threads are the rest; cluster
  start-up excluded). Goal (issue 13): >= 80 %. The share of 2 cores x wall time is printed
  beside it with the load average: this machine is shared, so that one also counts the time
  other users' processes had the cores.

Exits 1 with the reason when the goal is missed (or 0 with a note when dask is missing).
Run: python bench/bench_fleet.py [--robots N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stampgen.sim import loop as loop_mod  # noqa: E402
from stampgen.sim.commands import build_firmware  # noqa: E402
from stampgen.sim.population import draw  # noqa: E402
from stampgen.sim.world import load_world  # noqa: E402

GOAL_SHARE = 0.80


def runs_per_cpu_s(repeat: int) -> tuple[float, float]:
    """(cold, warm) runs per CPU-second: median of `repeat` runs each."""
    from stampgen.vm import machine

    world = load_world("square")
    image = build_firmware(1.0, 10.0, world).image
    cold, warm = [], []
    for i in range(repeat):
        truth = draw(100 + i)
        for out, clear in ((cold, True), (warm, False)):
            if clear:
                _drop_cache(machine)
            c0 = time.process_time()
            loop_mod.run_image(image, world, max_time_s=60.0, robot=truth.robot(),
                               params=truth.params())
            out.append(time.process_time() - c0)
    return 1 / statistics.median(cold), 1 / statistics.median(warm)


def _drop_cache(machine: object) -> None:
    """The VM's compiled-code cache (a dict per image), emptied so the next run is cold."""
    for name in ("_CODE_CACHE", "_CACHE", "_code_caches"):
        cache = getattr(machine, name, None)
        if isinstance(cache, dict):
            cache.clear()
            return
    raise SystemExit("bench_fleet: cannot find the VM's code cache to measure a cold run")


def _noop(x: int) -> int:
    return x


def dask_figures(robots: int) -> tuple[float, float, dict]:
    """(overhead per task s, simulation share, sweep summary) on a 2-worker LocalCluster."""
    from distributed import Client, LocalCluster

    from stampgen.sim.executor import DaskExecutor
    from stampgen.sim.fleet import fleet_sweep, summary

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        client.gather(client.map(_noop, range(20), pure=False))  # warm up
        t0 = time.perf_counter()
        client.gather(client.map(_noop, range(200), pure=False))
        per_task = (time.perf_counter() - t0) / 200
        ex = DaskExecutor(cluster.scheduler_address, 0)
        try:
            before = client.run(time.process_time)
            load0 = os.getloadavg()[0]
            result = fleet_sweep([0.8, 1.0, 1.5], [8.0, 12.0], [load_world("square")],
                                 robots=robots, max_time_s=60.0, executor=ex)
            after = client.run(time.process_time)
            load1 = os.getloadavg()[0]
        finally:
            ex.close()
    out = summary(result, 1)
    worker_cpu = sum(after[w] - before[w] for w in after if w in before)
    out["worker_cpu_s"] = worker_cpu
    out["load"] = (load0, load1)
    return per_task, result.sim_cpu_s / worker_cpu, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--robots", type=int, default=30)
    args = ap.parse_args()
    cold, warm = runs_per_cpu_s(args.repeat)
    print(f"runs per CPU-second, 60 s square mission, drawn robots (medians of {args.repeat}): "
          f"cold {cold:.1f} ({1000 / cold:.0f} ms/run), warm {warm:.1f} "
          f"({1000 / warm:.0f} ms/run)")
    try:
        import distributed  # noqa: F401
    except ImportError:
        print("dask/distributed not installed (pip install 'stampgen[cluster]'): "
              "the Dask figures are skipped")
        return 0
    per_task, share, out = dask_figures(args.robots)
    print(f"Dask LocalCluster, 2 worker processes: {1000 * per_task:.2f} ms wall per trivial "
          "task (200 at once)")
    print(f"sweep --firmware on it: {out['runs']} runs ({out['builds']} builds) in "
          f"{out['wall_s']:.1f} s wall; the 2 workers used {out['worker_cpu_s']:.1f} s CPU, "
          f"{out['sim_cpu_s']:.1f} s of it in the runs ({out['runs_per_cpu_s']:.1f} runs per "
          "simulation CPU-second)")
    print(f"share of the workers' CPU time in simulation: {share:.1%} (goal >= "
          f"{GOAL_SHARE:.0%}); of 2 cores x wall time: {out['sim_share']:.1%} (load average "
          f"{out['load'][0]:.1f} -> {out['load'][1]:.1f} on this shared machine: other users' "
          "processes take the rest)")
    if share < GOAL_SHARE:
        print(f"GOAL MISSED: the workers spent only {share:.1%} of their CPU time in simulation "
              f"(goal >= {GOAL_SHARE:.0%})")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
