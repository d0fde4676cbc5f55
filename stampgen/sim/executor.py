"""Where `sweep --firmware` runs its batches: this process, a local process pool, or Dask.

Every executor maps a picklable top-level function over a list of tasks and yields
`(index, result)` as they finish, in whatever order; the caller orders the results itself, so
the output never depends on the executor. A lost worker is survived: the process pool is
restarted and the unfinished tasks resubmitted; Dask reschedules a dead worker's tasks itself
(its `distributed.scheduler.allowed-failures`, 3 by default) and we ask for `retries` on top.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from stampgen.errors import StampgenError, UsageError

#: how often a broken local pool is restarted before the sweep gives up
POOL_RESTARTS = 5
EXECUTORS = "local, dask:local or dask://HOST:PORT"


def cores() -> int:
    """The cores this process may use (the default --jobs)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class Executor:
    """Runs tasks in this process, one after the other (`--jobs 1`)."""

    workers = 1
    name = "this process"

    def map_unordered(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        for i, task in enumerate(tasks):
            yield i, fn(task)

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PoolExecutor(Executor):
    """A local process pool of `jobs` workers, restarted when a worker dies."""

    def __init__(self, jobs: int) -> None:
        self.workers = jobs
        self.name = f"{jobs} local processes"
        self._pool: ProcessPoolExecutor | None = None

    def map_unordered(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        todo = set(range(len(tasks)))
        restarts = 0
        while todo:
            self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                             initializer=_ignore_sigint)
            futures: dict[Future[Any], int] = {
                self._pool.submit(fn, tasks[i]): i for i in sorted(todo)
            }
            try:
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        result = f.result()  # BrokenProcessPool when a worker died
                        todo.discard(futures[f])
                        yield futures[f], result
            except BrokenProcessPool:
                restarts += 1
                if restarts > POOL_RESTARTS:
                    raise StampgenError(
                        f"the local process pool broke {restarts} times (a worker was killed "
                        "or ran out of memory); finished runs are kept: continue with --resume"
                    ) from None
            except BaseException:  # Ctrl-C, or the caller stopped: don't wait for the batches
                self._stop_workers()
                raise
            finally:
                self.close()

    def _stop_workers(self) -> None:
        """End the pool's processes now (ProcessPoolExecutor has no public way before 3.14)."""
        procs = getattr(self._pool, "_processes", None) or {}
        for proc in list(procs.values()):
            proc.terminate()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which saves what is done and stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class DaskExecutor(Executor):
    """A Dask distributed scheduler at `address`, or a LocalCluster of `jobs` processes."""

    def __init__(self, address: str | None, jobs: int, retries: int = 3) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise UsageError(
                "--executor dask...: needs dask and distributed: pip install 'stampgen[cluster]'"
            ) from None
        self._cluster = None
        self.retries = retries
        if address is None:
            self._cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            self._client = Client(self._cluster)
            self.name = f"a Dask LocalCluster of {jobs} worker processes"
        else:
            try:
                self._client = Client(address, timeout="20s")
            except OSError as exc:
                raise StampgenError(
                    f"--executor dask://{address.removeprefix('tcp://')}: cannot reach the "
                    f"scheduler ({exc})"
                ) from None
            self.name = f"the Dask scheduler at {address}"
        threads = sum(self._client.nthreads().values())
        self.workers = max(1, threads)

    @property
    def client(self) -> Any:
        return self._client

    def map_unordered(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed

        futures = [self._client.submit(fn, t, pure=False, retries=self.retries) for t in tasks]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for f in as_completed(futures):
                yield index[f.key], f.result()
        finally:
            self._client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(spec: str | None, jobs: int | None) -> Executor:
    """`--executor SPEC --jobs N`: local (the default), dask:local or dask://HOST:PORT."""
    if jobs is not None and not 1 <= jobs <= 4096:
        raise UsageError(f"--jobs must be in [1, 4096], got {jobs}")
    spec = spec or "local"
    if spec == "local":
        n = jobs or cores()
        return Executor() if n == 1 else PoolExecutor(n)
    if spec == "dask:local":
        return DaskExecutor(None, jobs or cores())
    if spec.startswith("dask://") and len(spec) > len("dask://"):
        return DaskExecutor("tcp://" + spec[len("dask://"):], jobs or 0)
    raise UsageError(f"--executor {spec!r}: expected {EXECUTORS}")
