"""`stampgen sweep --firmware`: the exact generated firmware over gains x robots x worlds.

The host float model (`sweep.py`) misses what only the firmware does: the distance cap, the
rounding, the pulse quantisation. Here every grid point is *built* (`stampgen build` for the
world's goals) and its EEPROM image runs on the virtual BS2 with each robot in each world.

* Build once per distinct set of constants. The gains reach the firmware only as the
  multipliers Kv, Ka, Kb (and DistCap, from Kv), which quantise: points with the same
  multipliers share one build (their sources differ only in the comments naming the gains),
  and the built images are deduplicated by their bytes (what the VM runs).
* Robot i of `--robots N --seed S` is `random:S+i` (`population.draw`), as in `simulate
  --robots`; without `--robots` the ideal robot. A run's `reached` is the simulator's: within
  the world's tolerance at the end with no collision on the way.
* Deterministic: every run is a pure function of (image, world, robot, max time), so the CSV
  (rows in canonical order: k1, k2, world as given, robot) is byte-identical whatever executor
  or number of jobs ran it, and after any number of interruptions and `--resume`s.
* Resumable: finished runs are appended to the CSV as whole rows, flushed and fsynced per
  batch; `--resume` reads them back (a torn last line is dropped) and runs only the rest. The
  finished CSV is rewritten atomically in canonical order. A side file CSV.sweep.json records
  the arguments, so a resume with different ones is refused rather than mixed.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stampgen.design.robot import DEFAULT_ROBOT, Robot
from stampgen.errors import Interrupted, StampgenError, UsageError
from stampgen.files import write_atomic
from stampgen.report import no_progress
from stampgen.sim.executor import Executor
from stampgen.sim.world import World

COLUMNS = ("k1", "k2", "world", "robot", "reached", "final_error_cm", "time_s", "collisions",
           "refused")
HEADER = ",".join(COLUMNS) + "\n"
#: runs per task: large enough that Dask's per-task cost (a few ms) stays under 1 %, small
#: enough that every worker gets several tasks and a lost one costs little
MAX_BATCH = 64
#: builds per task (a build costs about 0.15 s)
MAX_BUILD_BATCH = 8
Progress = Callable[[int, str], AbstractContextManager[Any]]


def gain_text(x: float) -> str:
    """A gain as it appears in the CSV (and keys the resume): at most 6 decimals."""
    return repr(round(float(x), 6) + 0.0)


@dataclass(frozen=True)
class BuildSpec:
    """What `build` needs besides the gains (the same for every point)."""

    robot: Robot = DEFAULT_ROBOT
    calibration: str | None = None
    stop_radius: float | None = None


@dataclass(frozen=True)
class BuildTask:
    """Build these (k1, k2) for one world; all share one constants key."""

    points: tuple[tuple[float, float], ...]
    world: World
    spec: BuildSpec


@dataclass(frozen=True)
class RunBatch:
    """Closed-loop runs: (row key, image id, world index, robot seed or None)."""

    images: dict[str, bytes]
    worlds: tuple[World, ...]
    max_time_s: float
    ideal: Robot  #: the robot the firmware was built for (its ideal robot)
    runs: tuple[tuple[tuple[str, str, str, str], str, int, int | None], ...]


@dataclass
class BatchResult:
    rows: list[tuple[str, ...]]
    cpu_s: float  #: CPU time of the worker spent in the runs themselves
    wall_s: float


def constants_key(k1: float, k2: float, robot: Robot) -> tuple[Any, ...]:
    """The firmware multipliers (Kv, Ka, Kb) the gains become, as `build` chooses them.

    Two points with the same key build the same code (only the comments differ); a point
    `build` refuses gets a key of its own (and is refused again by its build).
    """
    from stampgen.design.fixedpoint import fixed_multiplier
    from stampgen.design.plan import POS_PER_CM, SPEED_UNIT

    half_l = robot.wheelbase_cm / 2
    try:
        kv = fixed_multiplier("Kv", "", k1 / POS_PER_CM / SPEED_UNIT)
        kb = fixed_multiplier("Kb", "", k1 * half_l / SPEED_UNIT / 127**2)
        ka = None if k2 == 0 else fixed_multiplier(
            "Ka", "", k2 * (2 * math.pi / 256) * half_l / SPEED_UNIT)
    except UsageError:
        return ("refused", k1, k2)
    return tuple(None if g is None else (g.op, g.constant, g.shift) for g in (kv, ka, kb))


def build_task(task: BuildTask) -> list[tuple[str | None, bytes | None, str | None]]:
    """Build the task's first point (the others share its constants): (digest, image, error)
    repeated once per point. Runs in a worker."""
    k1, k2 = task.points[0]
    return [_build(k1, k2, task.world, task.spec)] * len(task.points)


@functools.lru_cache(maxsize=256)
def _build(k1: float, k2: float, world: World, spec: BuildSpec
           ) -> tuple[str | None, bytes | None, str | None]:
    """One build (kept: a resumed or repeated sweep in the same process reuses it)."""
    from stampgen.sim.commands import build_firmware

    try:
        fw = build_firmware(k1, k2, world, robot=spec.robot, calibration=spec.calibration,
                            stop_radius=spec.stop_radius)
    except StampgenError as exc:
        return None, None, str(exc)
    return hashlib.sha256(fw.image).hexdigest()[:16], fw.image, None


def build_batch(tasks: Sequence[BuildTask]) -> list[list[tuple[str | None, bytes | None,
                                                                   str | None]]]:
    """Several build tasks in one worker call."""
    return [build_task(t) for t in tasks]


def run_batch(batch: RunBatch) -> BatchResult:
    """Run the batch's closed-loop runs; one CSV row each. Runs in a worker."""
    from stampgen.sim.loop import run_image
    from stampgen.sim.population import draw

    c0, w0 = time.process_time(), time.perf_counter()
    rows = []
    for key, image_id, w, seed in batch.runs:
        if seed is None:
            result = run_image(batch.images[image_id], batch.worlds[w],
                               max_time_s=batch.max_time_s, robot=batch.ideal)
        else:
            truth = draw(seed)
            result = run_image(batch.images[image_id], batch.worlds[w],
                               max_time_s=batch.max_time_s, robot=truth.robot(),
                               params=truth.params())
        s = result.summary
        rows.append((*key, str(int(s.reached)), f"{s.final_error_cm:.3f}",
                     "" if s.time_s is None else f"{s.time_s:.3f}", str(s.collisions), "0"))
    return BatchResult(rows, time.process_time() - c0, time.perf_counter() - w0)


# ---- the CSV: appended while running, canonical at the end ------------------------------------


def read_done(path: Path) -> dict[tuple[str, ...], tuple[str, ...]]:
    """The rows already in a partial CSV, by key; a torn last line is cut off the file."""
    data = path.read_bytes()
    if not data:
        return {}
    if not data.endswith(b"\n"):  # interrupted mid-write: drop the torn line for good
        data = data[: data.rfind(b"\n") + 1]
        with open(path, "r+b") as fh:
            fh.truncate(len(data))
            os.fsync(fh.fileno())
    text = data.decode("utf-8", errors="replace")
    if not text:
        return {}
    lines = text.splitlines()
    if lines[0] != HEADER.rstrip("\n"):
        raise StampgenError(f"{path}: not a sweep --firmware CSV (header {lines[0][:60]!r}); "
                            "remove it or leave out --resume")
    done = {}
    for n, row in enumerate(csv.reader(lines[1:]), start=2):
        if len(row) != len(COLUMNS):
            raise StampgenError(f"{path}:{n}: expected {len(COLUMNS)} fields, got {len(row)}")
        done[tuple(row[:4])] = tuple(row)
    return done


def csv_rows(rows: Sequence[tuple[str, ...]]) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    return out.getvalue()


class Appender:
    """Appends whole rows to the partial CSV; flush + fsync per batch."""

    def __init__(self, path: Path, fresh: bool) -> None:
        self._fh = open(path, "w" if fresh else "a", encoding="utf-8", newline="")  # noqa: SIM115
        if fresh:
            self._fh.write(HEADER)
            self._sync()

    def add(self, rows: Sequence[tuple[str, ...]]) -> None:
        self._fh.write(csv_rows(rows))
        self._sync()

    def _sync(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


# ---- the sweep -------------------------------------------------------------------------------


@dataclass
class FleetResult:
    """Every row (canonical order) and what it cost."""

    k1s: tuple[float, ...]
    k2s: tuple[float, ...]
    worlds: tuple[str, ...]
    robots: tuple[str, ...]
    rows: list[tuple[str, ...]]
    images: int  #: distinct firmware images run
    builds: int  #: builds done (one per distinct set of constants and world)
    ran: int  #: runs done by this call (the others came from the CSV)
    wall_s: float
    sim_cpu_s: float  #: worker CPU time inside the runs
    workers: int
    executor: str
    extra: dict[str, Any] = field(default_factory=dict)

    def success_rate(self) -> np.ndarray:
        """(world, k2, k1) fraction of robots that reached the target with no collision."""
        ok = np.zeros((len(self.worlds), len(self.k2s), len(self.k1s)))
        i1 = {gain_text(k): i for i, k in enumerate(self.k1s)}
        i2 = {gain_text(k): i for i, k in enumerate(self.k2s)}
        iw = {w: i for i, w in enumerate(self.worlds)}
        for r in self.rows:
            ok[iw[r[2]], i2[r[1]], i1[r[0]]] += r[4] == "1"
        return ok / len(self.robots)


class Order:
    """The canonical row order (k1, k2, world as given, robot) and each key's place in it,
    computed from four small tables rather than stored per run (a 3 x 10^6-run sweep)."""

    def __init__(self, *axes: Sequence[str]) -> None:
        self.axes = tuple(tuple(dict.fromkeys(a)) for a in axes)  # each value once, in order
        self._pos = tuple({v: i for i, v in enumerate(a)} for a in self.axes)

    def __len__(self) -> int:
        return math.prod(len(a) for a in self.axes)

    def __iter__(self) -> Iterator[tuple[str, ...]]:
        return itertools.product(*self.axes)

    def index(self, key: Sequence[str]) -> int | None:
        """The key's place in the order, None if it is not a run of this sweep."""
        n = 0
        for value, pos in zip(key, self._pos, strict=True):
            i = pos.get(value)
            if i is None:
                return None
            n = n * len(pos) + i
        return n


def batch_size(runs: int, workers: int, max_batch: int = MAX_BATCH) -> int:
    """At least four tasks per worker (load balance), at most `max_batch` runs per task."""
    return max(1, min(max_batch, math.ceil(runs / (4 * workers))))


def _chunks(items: Sequence[Any], n: int) -> list[Sequence[Any]]:
    return [items[i : i + n] for i in range(0, len(items), n)]


def fleet_sweep(
    k1s: Sequence[float],
    k2s: Sequence[float],
    worlds: Sequence[World],
    *,
    robots: int | None,
    seed: int = 1,
    max_time_s: float = 60.0,
    spec: BuildSpec = BuildSpec(),  # noqa: B008 - frozen
    executor: Executor,
    csv_path: str | None = None,
    resume: bool = False,
    progress: Progress | None = None,
    max_batch: int = MAX_BATCH,
    on_batch: Callable[[int], None] | None = None,
) -> FleetResult:
    """Build, run and collect; see the module docstring. `on_batch(n_saved)` after each batch
    is saved (tests use it to interrupt or kill a worker at a known point)."""
    if not (math.isfinite(max_time_s) and max_time_s > 0):
        raise UsageError(f"--max-time must be a positive number of seconds, got {max_time_s:g}")
    if robots is not None and not 1 <= robots <= 100_000:
        raise UsageError(f"--robots must be in [1, 100000], got {robots}")
    names = [w.name for w in worlds]
    if len(set(names)) != len(names):
        raise UsageError(f"--world: each world once (names {', '.join(names)})")
    if resume and not csv_path:
        raise UsageError("--resume continues the sweep in --csv FILE: give --csv")
    k1s, k2s = _unique(k1s), _unique(k2s)  # --k1 1:1:3 is one column, not three
    seeds: list[int | None] = [None] if robots is None else list(range(seed, seed + robots))
    labels = tuple("ideal" if s is None else f"random:{s}" for s in seeds)
    order = Order([gain_text(k) for k in k1s], [gain_text(k) for k in k2s], names, labels)
    t0 = time.perf_counter()

    done: dict[tuple[str, ...], tuple[str, ...]] = {}
    path = Path(csv_path) if csv_path else None
    if path is not None:
        manifest = {"k1": [gain_text(k) for k in k1s], "k2": [gain_text(k) for k in k2s],
                    "worlds": [w.name for w in worlds], "robots": list(labels),
                    "max_time_s": max_time_s, "build": _spec_dict(spec)}
        side = path.with_name(path.name + ".sweep.json")
        if resume and path.exists():
            _check_manifest(side, manifest)
            done = read_done(path)
            stray = [k for k in done if order.index(k) is None]
            if stray:
                raise StampgenError(f"{path}: row {','.join(stray[0])} is not a run of this "
                                    "sweep; remove the file or leave out --resume")
        write_atomic(side, json.dumps(manifest, indent=1) + "\n")
    todo_keys = [k for k in order if k not in done]

    # builds: one per (world, constants key) still needed
    wi = {w.name: i for i, w in enumerate(worlds)}
    needed = sorted({(wi[k[2]], k[0], k[1]) for k in todo_keys})
    gains = {gain_text(k): float(k) for k in (*k1s, *k2s)}
    groups: dict[tuple[int, Any], list[tuple[float, float]]] = {}
    for w, a, b in needed:
        ck = constants_key(gains[a], gains[b], spec.robot)
        groups.setdefault((w, ck), []).append((gains[a], gains[b]))
    build_tasks = [BuildTask(tuple(pts), worlds[w], spec) for (w, _), pts in groups.items()]
    image_of: dict[tuple[int, str, str], tuple[str | None, str | None]] = {}
    images: dict[str, bytes] = {}
    bar = progress or no_progress
    total_runs = len(todo_keys)
    sim_cpu, ran = 0.0, 0
    appender = None
    try:
        with bar(len(build_tasks), "build") as built:
            batches = _chunks(build_tasks, max(1, min(MAX_BUILD_BATCH, math.ceil(
                len(build_tasks) / (4 * executor.workers)))))
            for bi, results in executor.map_unordered(build_batch, batches):
                for task, outs in zip(batches[bi], results, strict=True):
                    w = wi[task.world.name]
                    for (a, b), (digest, image, error) in zip(task.points, outs, strict=True):
                        if digest is not None and image is not None:
                            images.setdefault(digest, image)
                        image_of[(w, gain_text(a), gain_text(b))] = (digest, error)
                built.update(len(batches[bi]))
        if path is not None:
            appender = Appender(path, fresh=not done)
        refused = []
        runs = []
        for k in todo_keys:
            digest, _ = image_of[(wi[k[2]], k[0], k[1])]
            if digest is None:
                refused.append((*k, "0", "", "", "", "1"))
            else:
                r = labels.index(k[3])
                runs.append((k, digest, wi[k[2]], seeds[r]))
        for row in refused:
            done[row[:4]] = row
        if appender is not None and refused:
            appender.add(refused)
        runs.sort(key=lambda r: (r[1], r[2], order.index(r[0])))  # one image per worker: warm code
        size = batch_size(len(runs), executor.workers, max_batch)
        batches = [
            RunBatch({d: images[d] for d in {r[1] for r in chunk}}, tuple(worlds), max_time_s,
                     spec.robot, tuple(chunk))
            for chunk in _chunks(runs, size)
        ]
        with bar(total_runs, "runs") as bar_runs:
            bar_runs.update(len(refused))
            for _, res in executor.map_unordered(run_batch, batches):
                if appender is not None:
                    appender.add(res.rows)
                for row in res.rows:
                    done[row[:4]] = row
                sim_cpu += res.cpu_s
                ran += len(res.rows)
                bar_runs.update(len(res.rows))
                if on_batch is not None:
                    on_batch(ran)
    finally:
        if appender is not None:
            appender.close()
    rows = sorted(done.values(), key=lambda row: order.index(row[:4]))
    if path is not None:
        write_atomic(path, HEADER + csv_rows(rows))
    return FleetResult(
        k1s=tuple(float(k) for k in k1s), k2s=tuple(float(k) for k in k2s),
        worlds=tuple(names), robots=labels, rows=rows, images=len(images),
        builds=len(build_tasks), ran=ran, wall_s=time.perf_counter() - t0,
        sim_cpu_s=sim_cpu, workers=executor.workers, executor=executor.name,
    )


def _unique(gains: Sequence[float]) -> list[float]:
    """Each gain once (as the CSV writes it), in the given order."""
    seen: dict[str, float] = {}
    for g in gains:
        seen.setdefault(gain_text(g), float(g))
    return list(seen.values())


def _spec_dict(spec: BuildSpec) -> dict[str, Any]:
    return {"robot": asdict(spec.robot), "calibration": spec.calibration,
            "stop_radius": spec.stop_radius}


def _check_manifest(side: Path, manifest: dict[str, Any]) -> None:
    try:
        old = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return  # no record of the arguments: the row keys are still checked
    for name, value in manifest.items():
        if json.loads(json.dumps(value)) != old.get(name):
            raise UsageError(f"--resume: {side} says this CSV was written by a sweep with other "
                             f"{name.replace('_', ' ')}; use the same arguments or a new --csv")




# ---- report and plot -------------------------------------------------------------------------


def summary(result: FleetResult, top: int) -> dict[str, Any]:
    """The `--json` document: per world the best points by success rate, and the costs."""
    rate = result.success_rate()
    times: dict[tuple[str, str, str], list[float]] = {}
    for r in result.rows:
        if r[4] == "1" and r[6]:
            times.setdefault((r[2], r[0], r[1]), []).append(float(r[6]))
    worlds = []
    for w, name in enumerate(result.worlds):
        points = []
        for j, k2 in enumerate(result.k2s):
            for i, k1 in enumerate(result.k1s):
                t = times.get((name, gain_text(k1), gain_text(k2)))
                points.append({"k1": float(gain_text(k1)), "k2": float(gain_text(k2)),
                               "success_rate": round(float(rate[w, j, i]), 4),
                               "median_time_s": round(float(np.median(t)), 3) if t else None})
        points.sort(key=lambda p: (-p["success_rate"], p["median_time_s"] or math.inf,
                                   p["k1"] + p["k2"]))
        worlds.append({"world": name, "best": points[:top]})
    cores_s = result.wall_s * result.workers
    return {
        "points": len(result.k1s) * len(result.k2s), "worlds": list(result.worlds),
        "robots": len(result.robots), "runs": len(result.rows), "ran": result.ran,
        "builds": result.builds, "images": result.images, "executor": result.executor,
        "wall_s": round(result.wall_s, 3), "sim_cpu_s": round(result.sim_cpu_s, 3),
        "runs_per_cpu_s": round(result.ran / result.sim_cpu_s, 2) if result.sim_cpu_s else None,
        "sim_share": round(result.sim_cpu_s / cores_s, 3) if cores_s > 0 else None,
        "by_world": worlds,
    }


def summary_text(out: dict[str, Any]) -> str:
    lines = [
        f"{out['runs']} runs ({out['points']} (k1, k2) points x {len(out['worlds'])} world(s) "
        f"x {out['robots']} robot(s)), {out['ran']} of them run now on {out['executor']} in "
        f"{out['wall_s']:.1f} s; {out['builds']} builds, {out['images']} distinct images"
    ]
    for w in out["by_world"]:
        lines.append(f"{w['world']}: best points (success rate, median time to target):")
        lines.append("      k1       k2  success  time_s")
        for p in w["best"]:
            t = "-" if p["median_time_s"] is None else f"{p['median_time_s']:.2f}"
            lines.append(f"{p['k1']:8.3f} {p['k2']:8.3f}  {p['success_rate']:7.0%} {t:>7}")
    return "\n".join(lines)


def plot_success(path: str, result: FleetResult) -> None:
    """One map per world: the fraction of robots that succeeded at each (k1, k2)."""
    from stampgen.sim.plot import pyplot

    plt = pyplot()
    rate = result.success_rate()
    n = len(result.worlds)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n + 0.8, 4.2), dpi=110, squeeze=False)
    try:
        k1, k2 = np.asarray(result.k1s), np.asarray(result.k2s)

        def edges(v: np.ndarray) -> tuple[float, float]:
            step = (v[-1] - v[0]) / (len(v) - 1) if len(v) > 1 else 1.0
            return float(v[0] - step / 2), float(v[-1] + step / 2)

        extent = (*edges(k1), *edges(k2))
        im = None
        for w, ax in enumerate(axes[0]):
            im = ax.imshow(rate[w], origin="lower", extent=extent, aspect="auto",
                           cmap="RdYlGn", vmin=0, vmax=1, interpolation="nearest")
            ax.set_title(f"{result.worlds[w]}", fontsize=10)
            ax.set_xlabel("k1")
            ax.set_ylabel("k2")
        fig.colorbar(im, ax=list(axes[0]), label="success rate")
        who = ("ideal robot" if result.robots == ("ideal",)
               else f"{len(result.robots)} drawn robots ({result.robots[0]}..)")
        fig.suptitle(f"exact firmware on the virtual BS2, {who}", fontsize=10)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        write_atomic(path, buf.getvalue())
    finally:
        plt.close(fig)


def fleet_command(
    k1_spec: str,
    k2_spec: str,
    world_specs: Sequence[str],
    *,
    robots: int | None,
    seed: int,
    max_time: float,
    robot: Robot,
    calibration: str | None,
    stop_radius: float | None,
    jobs: int | None,
    executor: str,
    resume: bool,
    csv_path: str | None,
    plot: str | None,
    top: int,
    as_json: bool,
    echo: Callable[[str], None],
    progress: Progress | None,
) -> FleetResult:
    """`stampgen sweep --firmware`: validate, sweep, write the CSV and plot, print."""
    from stampgen.sim.executor import make_executor
    from stampgen.sim.sweep import parse_range
    from stampgen.sim.world import load_world

    k1s, k2s = parse_range(k1_spec, "--k1"), parse_range(k2_spec, "--k2")
    worlds = [load_world(w) for w in world_specs]
    if plot:
        from stampgen.sim.plot import pyplot

        pyplot()  # fail before the sweep, not after it
    spec = BuildSpec(robot=robot, calibration=calibration, stop_radius=stop_radius)
    try:
        with make_executor(executor, jobs) as ex:
            result = fleet_sweep(k1s, k2s, worlds, robots=robots, seed=seed,
                                 max_time_s=max_time, spec=spec, executor=ex,
                                 csv_path=csv_path, resume=resume, progress=progress)
    except KeyboardInterrupt:
        saved = f"finished runs are saved in {csv_path}: continue with --resume" if csv_path \
            else "nothing saved (no --csv)"
        raise Interrupted(f"interrupted; {saved}") from None
    if plot:
        plot_success(plot, result)
    out = summary(result, top)
    echo(json.dumps(out) if as_json else summary_text(out))
    return result
