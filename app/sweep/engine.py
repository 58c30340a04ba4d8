"""Scheduling of sweep cases: in this process, on joblib's loky processes, or on Dask.

Only where a case runs changes with the backend: each case's rows come from ``run_block``
alone, so they are the same whatever the backend and the number of workers. A worker takes a
block of cases at a time (:data:`BLOCK_CASES` on the batch engine, whose assisted runs of the
block are stepped together; one on the reference engine).
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from enum import StrEnum
from typing import Any

from threadpoolctl import threadpool_limits

from app.sim.batch import Engine
from app.sweep.spec import Case

Rows = list[dict[str, Any]]
CLUSTER_HINT = "pip install -e '.[cluster]'"
BLOCK_CASES = 8  # cases a worker takes at a time on the batch engine (48 Table 1 runs)


class Backend(StrEnum):
    """Where the cases run (``--backend``)."""

    LOKY = "loky"
    DASK = "dask"


class EngineError(ValueError):
    """The backend cannot start (missing package, unreachable scheduler)."""


def run_one(case: Case, engine: Engine = Engine.REFERENCE) -> tuple[int, Rows]:
    """One case (see :func:`run_some`)."""
    return run_some([case], engine)[0]


def run_some(cases: Sequence[Case], engine: Engine) -> list[tuple[int, Rows]]:
    """A block of cases with BLAS limited to one thread, so that N workers use N cores (and a
    reduction's order, hence its last bits, never depends on the thread count)."""
    from app.sweep.case import run_block  # here: the CLI's parser imports Backend only

    with threadpool_limits(limits=1):
        return run_block(cases, engine)


def blocks(cases: Sequence[Case], engine: Engine) -> list[list[Case]]:
    """The cases in the blocks the workers take, in order."""
    size = BLOCK_CASES if engine is Engine.BATCH else 1
    return [list(cases[i : i + size]) for i in range(0, len(cases), size)]


def _serial(cases: Sequence[Case], engine: Engine) -> Iterator[tuple[int, Rows]]:
    for block in blocks(cases, engine):
        yield from run_some(block, engine)


def _loky(cases: Sequence[Case], workers: int, engine: Engine) -> Iterator[tuple[int, Rows]]:
    from joblib import Parallel, delayed

    parallel = Parallel(
        n_jobs=workers, backend="loky", return_as="generator_unordered", batch_size=1
    )
    for done in parallel(delayed(run_some)(b, engine) for b in blocks(cases, engine)):
        yield from done


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while processes are started (an ignored signal stays ignored across
    fork and exec), so that a terminal's Ctrl-C reaches this process only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _dask(
    cases: Sequence[Case], workers: int, scheduler: str | None, engine: Engine
) -> Iterator[tuple[int, Rows]]:
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler is None:
            with _sigint_ignored():  # the workers inherit it: Ctrl-C stops them through us
                cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,  # no web server on a shared machine's port 8787
                    silence_logs=logging.ERROR,  # not the warnings of tasks cancelled by Ctrl-C
                )
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="20s")
    except OSError as e:
        if cluster is not None:
            cluster.close()
        raise EngineError(f"cannot reach the Dask scheduler {scheduler}: {e}") from None
    futures = [
        client.submit(run_some, b, engine, key=f"sweep-cases-{b[0].index}-{len(b)}", pure=False)
        for b in blocks(cases, engine)
    ]
    try:
        for _future, result in as_completed(futures, with_results=True):
            yield from result
    finally:
        client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()


def run_cases(
    cases: Sequence[Case],
    workers: int = 1,
    backend: Backend = Backend.LOKY,
    scheduler: str | None = None,
    engine: Engine = Engine.BATCH,
) -> Iterator[tuple[int, Rows]]:
    """``(case index, rows)`` of every case, in the order they finish (blocks of cases on the
    batch ``engine``).

    loky with one worker runs the cases in this process; Dask starts a LocalCluster of
    ``workers`` single-threaded processes, or connects to ``scheduler`` (its workers then run
    the cases and must have this package installed).
    """
    check_backend(workers, backend, scheduler)
    if backend is Backend.DASK:
        return _dask(cases, workers, scheduler, engine)
    return _serial(cases, engine) if workers == 1 else _loky(cases, workers, engine)


def check_backend(workers: int, backend: Backend, scheduler: str | None) -> None:
    """Raise EngineError now, before any output, if the backend cannot run as asked."""
    if workers < 1:
        raise EngineError(f"--workers must be at least 1, got {workers}")
    if backend is Backend.DASK:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise EngineError(
                f"--backend dask needs Dask distributed, which is not installed: {CLUSTER_HINT} "
                "(or pip install 'dask[distributed]')"
            ) from None
    elif scheduler is not None:
        raise EngineError("--scheduler is for --backend dask")
