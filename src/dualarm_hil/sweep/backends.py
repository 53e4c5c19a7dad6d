"""Where the runs of a sweep go: a local process pool (default) or a Dask distributed cluster.

Both yield each run's result as soon as it completes, in completion order; a run that raises in its worker
(or whose worker dies) comes back as a row with its error, never as an exception that ends the sweep.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from typing import Any

from dualarm_hil.sweep.grid import GridPoint
from dualarm_hil.sweep.rows import base_row, run_point

Result = tuple[dict[str, Any], dict[str, Any] | None]


def default_workers() -> int:
    """One worker per CPU."""
    return os.cpu_count() or 1


def _failed(point: GridPoint, exc: BaseException) -> Result:
    row = base_row(point)
    row.update(status="failed", captured=False, error=f"worker: {type(exc).__name__}: {exc}")
    return row, None


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C is the parent's to handle (it stops the workers itself)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now (an interrupted sweep does not wait for them)."""
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them: take them first
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=5)


def run_local(points: Sequence[GridPoint], workers: int) -> Iterator[Result]:
    """Run the points on ``workers`` fresh (spawned) processes, yielding results as they complete."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that holds MuJoCo and rich's threads
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_ignore_sigint)
    finished = False
    try:
        futures: dict[Future[Result], GridPoint] = {pool.submit(run_point, p): p for p in points}
        for fut in as_completed(futures):
            exc = fut.exception()
            yield _failed(futures[fut], exc) if exc is not None else fut.result()
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # interrupted (KeyboardInterrupt, or the consumer stopped early)
            _stop_pool(pool)


def run_dask(points: Sequence[GridPoint], scheduler: str) -> Iterator[Result]:
    """Run the points on the Dask distributed cluster at ``scheduler`` (``tcp://host:8786``).

    The workers must be able to import dualarm_hil (install the package on every worker host).
    """
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_as_completed
    except ImportError as exc:
        raise RuntimeError("--scheduler needs dask.distributed: pip install 'dualarm-hil[dask]'") from exc
    client = Client(scheduler)  # connect timeout: dask's distributed.comm.timeouts.connect (30 s)
    futures = []
    try:
        futures = [client.submit(run_point, p, pure=False, key=f"dualarm-sweep-{p.index}-{os.getpid()}-{id(p)}")
                   for p in points]
        by_key = {f.key: p for f, p in zip(futures, points, strict=True)}
        for fut in dask_as_completed(futures):
            point = by_key[fut.key]
            try:
                yield fut.result()
            except Exception as exc:  # the task raised on the worker, or the worker died
                yield _failed(point, exc)
            fut.release()
    finally:
        client.cancel([f for f in futures if not f.done()])
        client.close()


def run_points(points: Sequence[GridPoint], workers: int | None, scheduler: str | None) -> Iterator[Result]:
    """Run ``points`` where a sweep or a campaign says: on the Dask cluster at ``scheduler``, else on a local pool
    of ``workers`` processes (default: one per CPU, never more than there are points)."""
    if not points:
        return iter(())
    if scheduler:
        return run_dask(points, scheduler)
    return run_local(points, min(workers or default_workers(), len(points)))
