"""Scheduling of sweep cases: in this process, on joblib's loky processes, or on Dask.

Only where a case runs changes with the backend: each case's rows come from ``run_case`` alone,
so they are the same whatever the backend and the number of workers.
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

from app.sweep.spec import Case

Rows = list[dict[str, Any]]
CLUSTER_HINT = "pip install -e '.[cluster]'"


class Backend(StrEnum):
    """Where the cases run (``--backend``)."""

    LOKY = "loky"
    DASK = "dask"


class EngineError(ValueError):
    """The backend cannot start (missing package, unreachable scheduler)."""


def run_one(case: Case) -> tuple[int, Rows]:
    """One case with BLAS limited to one thread, so that N workers use N cores (and a
    reduction's order, hence its last bits, never depends on the thread count)."""
    from app.sweep.case import run_case  # here: the CLI's parser imports Backend only

    with threadpool_limits(limits=1):
        return case.index, run_case(case)


def _serial(cases: Sequence[Case]) -> Iterator[tuple[int, Rows]]:
    for case in cases:
        yield run_one(case)


def _loky(cases: Sequence[Case], workers: int) -> Iterator[tuple[int, Rows]]:
    from joblib import Parallel, delayed

    parallel = Parallel(
        n_jobs=workers, backend="loky", return_as="generator_unordered", batch_size=1
    )
    yield from parallel(delayed(run_one)(c) for c in cases)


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


def _dask(cases: Sequence[Case], workers: int, scheduler: str | None) -> Iterator[tuple[int, Rows]]:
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
    futures = [client.submit(run_one, c, key=f"sweep-case-{c.index}", pure=False) for c in cases]
    try:
        for _future, result in as_completed(futures, with_results=True):
            yield result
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
) -> Iterator[tuple[int, Rows]]:
    """``(case index, rows)`` of every case, in the order they finish.

    loky with one worker runs the cases in this process; Dask starts a LocalCluster of
    ``workers`` single-threaded processes, or connects to ``scheduler`` (its workers then run
    the cases and must have this package installed).
    """
    check_backend(workers, backend, scheduler)
    if backend is Backend.DASK:
        return _dask(cases, workers, scheduler)
    return _serial(cases) if workers == 1 else _loky(cases, workers)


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
