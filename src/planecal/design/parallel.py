"""Independent tasks of a study, run here, in local worker processes, or on a dask cluster.

``map_tasks(fn, tasks, jobs=..., scheduler=...)`` is ``[fn(t) for t in tasks]``, in order:

- ``scheduler`` given (a dask.distributed scheduler address, e.g. ``tcp://host:8786``): the
  tasks run on that cluster's workers (``pip install 'planecal[dask]'`` on the client and on
  every worker; the workers need planecal too);
- otherwise ``jobs`` > 1: local worker processes (``concurrent.futures``);
- otherwise in this process.

The studies (``studies.experiment.montecarlo``, ``design.poses.pose_study``,
``design.benefit.selection_benefit``) give each task its own seed, so their results do not
depend on where or in which order the tasks run. ``fn`` and the tasks must be picklable
(module-level functions, plain data).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.context
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from planecal.core.kinematics import numba_loaded
from planecal.errors import PlanecalError

T = TypeVar("T")
R = TypeVar("R")

DASK_MISSING = ("--scheduler needs dask.distributed, which is not installed: "
                "pip install 'planecal[dask]' (or pip install 'dask[distributed]')")


class SchedulerError(PlanecalError):
    """The dask scheduler cannot be used: dask missing, or the address cannot be reached."""


def map_tasks(fn: Callable[[T], R], tasks: Iterable[T], *, jobs: int = 1,
              scheduler: str | None = None,
              progress: Callable[[int], object] | None = None) -> list[R]:
    """``[fn(t) for t in tasks]``, on a dask cluster, local processes or here (see module).

    ``progress(1)`` is called after each finished task (in task order); the results are
    in task order whatever the backend.
    """
    items = list(tasks)
    if scheduler:
        return _map_dask(fn, items, scheduler, progress)
    out: list[R] = []
    if jobs <= 1 or len(items) <= 1:
        for t in items:
            out.append(fn(t))
            if progress:
                progress(1)
        return out
    with ProcessPoolExecutor(max_workers=jobs, mp_context=_pool_context(fn)) as ex:
        for r in ex.map(fn, items, chunksize=max(1, len(items) // (8 * jobs))):
            out.append(r)
            if progress:
                progress(1)
    return out


def _pool_context(fn: Callable) -> multiprocessing.context.BaseContext | None:
    """The start method of local workers: the platform's (fork on Linux: no start-up cost),
    unless this process has run the numba kernel, whose OpenMP threads make a forked worker
    abort ("fork() called from a process already using GNU OpenMP"): then forkserver, whose
    workers are forked from a clean server process with ``fn``'s module preloaded."""
    if not numba_loaded() or "forkserver" not in multiprocessing.get_all_start_methods():
        return None
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([fn.__module__])
    return ctx


def dask_client(scheduler: str) -> Any:
    """A ``distributed.Client`` connected to ``scheduler`` (``SchedulerError`` if it cannot)."""
    try:
        from distributed import Client  # optional dependency (the 'dask' extra)
    except ImportError:
        raise SchedulerError(DASK_MISSING) from None
    try:
        return Client(scheduler, set_as_default=False, timeout="10s")
    except (OSError, TimeoutError, ValueError) as err:
        raise SchedulerError(f"--scheduler {scheduler}: cannot connect to the dask "
                             f"scheduler ({err})") from None


def _map_dask(fn: Callable[[T], R], items: list[T], scheduler: str,
              progress: Callable[[int], object] | None) -> list[R]:
    client = dask_client(scheduler)
    try:
        futures = client.map(fn, items, pure=False)  # pure=False: equal tasks still all run
        out: list[R] = []
        for fut in futures:  # in task order (the workers run them in any order)
            out.append(fut.result())
            if progress:
                progress(1)
        return out
    finally:
        client.close()
