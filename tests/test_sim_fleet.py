"""sweep --firmware: the exact firmware over gains x robots x worlds, on any executor.

The yardstick is an independent run: each CSV row must equal what `run_image` gives for that
point's own build on that robot (`population.draw`), and every executor (this process, a
process pool, a real Dask LocalCluster), an interrupted-and-resumed sweep and a sweep that
lost a worker must write the byte-identical CSV. Bounded: a 2 x 2 grid, 2 worlds, 2 robots,
8 s missions.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import threading
from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main
from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.errors import StampgenError, UsageError
from stampgen.sim.commands import build_firmware
from stampgen.sim.executor import Executor, PoolExecutor, make_executor
from stampgen.sim.fleet import HEADER, constants_key, fleet_sweep, read_done
from stampgen.sim.loop import run_image
from stampgen.sim.population import draw
from stampgen.sim.world import load_world

K1, K2 = [1.0, 4.0], [5.0, 12.0]
WORLDS = [load_world("square"), load_world("square_obstacle")]
ARGS = {"robots": 2, "seed": 3, "max_time_s": 8.0}


def sweep(tmp: Path, name: str, executor: Executor, **kw: object) -> tuple[bytes, object]:
    path = tmp / name
    result = fleet_sweep(K1, K2, WORLDS, executor=executor, csv_path=str(path), max_batch=2,
                         **{**ARGS, **kw})
    return path.read_bytes(), result


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """The sweep in this process, one run after the other."""
    data, result = sweep(tmp_path_factory.mktemp("ref"), "ref.csv", Executor())
    assert result.ran == 2 * 2 * 2 * 2 and result.builds == 8
    return data


def test_rows_are_the_runs_themselves(reference: bytes) -> None:
    lines = reference.decode().splitlines()
    assert lines[0] + "\n" == HEADER and len(lines) == 1 + 16
    # canonical order: k1, k2, world as given, robot
    assert [ln.split(",")[:4] for ln in lines[1:3]] == [
        ["1.0", "5.0", "square", "random:3"], ["1.0", "5.0", "square", "random:4"]]
    # an independent run of one row: k1 4, k2 12, square_obstacle, robot random:4
    fw = build_firmware(4.0, 12.0, WORLDS[1])
    truth = draw(4)
    s = run_image(fw.image, WORLDS[1], max_time_s=8.0, robot=truth.robot(),
                  params=truth.params()).summary
    want = (f"4.0,12.0,square_obstacle,random:4,{int(s.reached)},{s.final_error_cm:.3f},"
            f"{'' if s.time_s is None else f'{s.time_s:.3f}'},{s.collisions},0")
    assert want in lines


def test_process_pool_gives_the_same_csv(tmp_path: Path, reference: bytes) -> None:
    data, result = sweep(tmp_path, "pool.csv", PoolExecutor(2))
    assert data == reference and result.workers == 2


def test_killed_pool_worker_is_survived(tmp_path: Path, reference: bytes) -> None:
    killed = []

    def kill_one(saved: int) -> None:
        if not killed:
            child = multiprocessing.active_children()[0]
            os.kill(child.pid, signal.SIGKILL)
            killed.append(child.pid)

    data, _ = sweep(tmp_path, "killed.csv", PoolExecutor(2), on_batch=kill_one)
    assert killed and data == reference


def test_resume_after_an_interrupt(tmp_path: Path, reference: bytes) -> None:
    def interrupt(saved: int) -> None:
        if saved >= 6:
            raise KeyboardInterrupt

    path = tmp_path / "resumed.csv"
    with pytest.raises(KeyboardInterrupt):
        sweep(tmp_path, "resumed.csv", Executor(), on_batch=interrupt)
    partial = path.read_bytes()
    done = read_done(path)
    assert 6 <= len(done) < 16 and partial.startswith(HEADER.encode())
    # a reboot mid-write leaves a torn last line: it is dropped, the rest is kept
    with open(path, "ab") as fh:
        fh.write(b"4.0,12.0,square,rand")
    data, result = sweep(tmp_path, "resumed.csv", Executor(), resume=True)
    assert data == reference
    assert result.ran == 16 - len(done)  # the finished runs were not redone
    # resuming a finished sweep runs nothing and changes nothing
    data, result = sweep(tmp_path, "resumed.csv", Executor(), resume=True)
    assert data == reference and result.ran == 0


def test_resume_with_other_arguments_is_refused(tmp_path: Path, reference: bytes) -> None:
    sweep(tmp_path, "a.csv", Executor(), robots=1)
    with pytest.raises(UsageError, match="robots"):
        sweep(tmp_path, "a.csv", Executor(), resume=True)
    with pytest.raises(UsageError, match="max time"):
        sweep(tmp_path, "a.csv", Executor(), resume=True, robots=1, max_time_s=9.0)
    (tmp_path / "b.csv").write_text("x,y\n1,2\n")
    with pytest.raises(StampgenError, match="not a sweep --firmware CSV"):
        sweep(tmp_path, "b.csv", Executor(), resume=True)


def test_equal_constants_share_one_build() -> None:
    # Kv = k1 * 8192 in ** units: 1.0 and 1.00001 give the same multipliers, 1.001 does not
    assert constants_key(1.0, 10.0, DEFAULT_ROBOT) == constants_key(1.00001, 10.0, DEFAULT_ROBOT)
    assert constants_key(1.0, 10.0, DEFAULT_ROBOT) != constants_key(1.001, 10.0, DEFAULT_ROBOT)
    a = build_firmware(1.0, 10.0, WORLDS[0]).image
    assert build_firmware(1.00001, 10.0, WORLDS[0]).image == a
    assert build_firmware(1.001, 10.0, WORLDS[0]).image != a
    result = fleet_sweep([1.0, 1.00001, 1.0], [10.0], WORLDS[:1], robots=None, max_time_s=2.0,
                         executor=Executor())
    assert result.builds == 1 and result.images == 1 and len(result.rows) == 2  # 1.0 once
    assert result.rows[0][4:] == result.rows[1][4:] and result.rows[0][3] == "ideal"


def test_refused_gains_are_rows_not_successes() -> None:
    # k1 = 100, k2 = 100: the turning term overflows 16 bits, build refuses it
    result = fleet_sweep([100.0], [100.0], WORLDS[:1], robots=None, max_time_s=2.0,
                         executor=Executor())
    assert result.rows == [("100.0", "100.0", "square", "ideal", "0", "", "", "", "1")]
    assert result.ran == 0


def test_cli_errors_and_output(tmp_path: Path) -> None:
    runner = CliRunner()
    r = runner.invoke(main, ["sweep", "--k1", "1", "--k2", "10", "--resume"])
    assert r.exit_code == 2 and "go with --firmware" in r.output
    r = runner.invoke(main, ["sweep", "--firmware", "--k1", "1", "--k2", "10",
                             "--executor", "ray://x"])
    assert r.exit_code == 2 and "expected local, dask:local or dask://HOST:PORT" in r.output
    r = runner.invoke(main, ["sweep", "--firmware", "--k1", "1", "--k2", "10", "--resume"])
    assert r.exit_code == 2 and "give --csv" in r.output
    csv, png = tmp_path / "s.csv", tmp_path / "s.png"
    r = runner.invoke(main, ["sweep", "--firmware", "--k1", "1", "--k2", "10", "--max-time",
                             "20", "--jobs", "1", "--csv", str(csv), "--plot", str(png),
                             "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["runs"] == 1 and out["by_world"][0]["best"][0]["success_rate"] == 1.0
    assert png.read_bytes()[:4] == b"\x89PNG" and csv.read_text().startswith(HEADER)


def test_make_executor() -> None:
    assert type(make_executor("local", 1)) is Executor
    assert make_executor("local", 3).workers == 3
    with pytest.raises(UsageError, match="--jobs"):
        make_executor("local", 0)


def test_simulate_json_times_the_run() -> None:
    r = CliRunner().invoke(main, ["simulate", "--k1", "1", "--k2", "10", "--max-time", "20",
                                  "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["virtual_s"] > 5 and 0 < out["cpu_s"] and 0 < out["wall_s"]
    # cpu_s is rounded to 0.1 ms in the output: the ratio agrees to about 1 %
    assert abs(out["speedup_cpu"] - out["virtual_s"] / out["cpu_s"]) <= 1 + 0.01 * out[
        "speedup_cpu"]


# ---- Dask: a real LocalCluster (scheduler and worker processes) -----------------------------

@pytest.fixture(scope="module")
def cluster():  # type: ignore[no-untyped-def]
    """Skips (only the Dask tests) when dask/distributed, the 'cluster' extra, are missing."""
    distributed = pytest.importorskip("distributed")
    c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                 dashboard_address=None)
    try:
        yield c
    finally:
        c.close()


def test_dask_cluster_gives_the_same_csv(tmp_path: Path, reference: bytes, cluster) -> None:
    address = cluster.scheduler_address.removeprefix("tcp://")
    with make_executor(f"dask://{address}", None) as ex:
        data, result = sweep(tmp_path, "dask.csv", ex)
    assert data == reference and result.workers == 2


def test_dask_lost_worker_is_survived(tmp_path: Path, reference: bytes, cluster) -> None:
    address = cluster.scheduler_address.removeprefix("tcp://")
    killed = threading.Event()
    with make_executor(f"dask://{address}", None) as ex:
        pids = ex.client.run(os.getpid)

        def kill_one(saved: int) -> None:
            if not killed.is_set():  # a worker dies while the others' batches are running
                os.kill(next(iter(pids.values())), signal.SIGKILL)
                killed.set()

        data, _ = sweep(tmp_path, "lost.csv", ex, on_batch=kill_one)
        after = ex.client.run(os.getpid)
    assert killed.is_set() and data == reference
    assert next(iter(pids.values())) not in after.values()  # that worker really died

