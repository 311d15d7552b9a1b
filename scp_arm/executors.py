"""Where independent solves run: serially, on forked worker processes, on any
``concurrent.futures.Executor``, or on a ``dask.distributed.Client`` (anything with ``submit``).

Three primitives, used by the global search and by sweeps: :func:`run_tasks` (results in order),
:func:`completed` (results as they finish, with their index) and :class:`RollingTasks` (tasks
submitted as earlier ones finish). The answers never depend on where the work ran: every task
is a pure function of its argument.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

__all__ = ["RollingTasks", "completed", "run_tasks", "workers"]


def _is_dask(executor: Any) -> bool:
    return hasattr(executor, "gather") and hasattr(executor, "scheduler_info")


def _pool(jobs: int, n_tasks: int) -> Any:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    return ProcessPoolExecutor(max_workers=min(jobs, n_tasks), mp_context=ctx, initializer=_quiet_worker)


def _submit(executor: Any, fn: Callable[[Any], Any], task: Any, retries: int = 1) -> Any:
    """``fn(task)`` submitted to a concurrent.futures executor or (impure, retried ``retries``
    times when its worker is lost) to a Dask client; its future."""
    if _is_dask(executor):
        return executor.submit(fn, task, pure=False, retries=retries)
    return executor.submit(fn, task)


@contextmanager
def workers(executor: Any = None, jobs: int | None = None) -> Iterator[Any]:
    """An executor for several :func:`run_tasks` calls in a row: ``executor`` itself when given,
    None (serial) when ``jobs`` is 1 or the machine has one core, else ``jobs`` forked worker
    processes (None: all cores) kept for the block — one fork instead of one per call."""
    if executor is not None or jobs == 1 or (jobs is None and (os.cpu_count() or 1) == 1):
        yield executor
        return
    pool = _pool(jobs or os.cpu_count() or 1, jobs or os.cpu_count() or 1)
    try:
        yield pool
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any], executor: Any = None,
              jobs: int | None = None, on_done: Callable[[], None] | None = None) -> list[Any]:
    """``[fn(t) for t in tasks]`` in order — serially, on ``executor`` (a concurrent.futures
    Executor, or a dask.distributed Client), or on ``jobs`` forked worker processes made for the
    call (None: all cores). ``on_done()`` is called as each task finishes (a progress bar)."""
    out: list[Any] = [None] * len(tasks)
    for i, r in completed(fn, tasks, executor, jobs):
        out[i] = r
        if on_done is not None:
            on_done()
    return out


def completed(fn: Callable[[Any], Any], tasks: Sequence[Any], executor: Any = None,
              jobs: int | None = None, retries: int = 1) -> Iterator[tuple[int, Any]]:
    """``(i, fn(tasks[i]))`` as each task finishes, in completion order. On a Dask client a task
    lost with its worker is retried ``retries`` times by Dask; an exception raised by ``fn`` is
    raised here. Serial when ``jobs`` is 1 (None: all cores) and no executor is given."""
    if executor is None and (jobs == 1 or len(tasks) <= 1 or (jobs is None and (os.cpu_count() or 1) == 1)):
        for i, t in enumerate(tasks):
            yield i, fn(t)
        return
    own = executor is None
    ex = _pool(jobs or os.cpu_count() or 1, len(tasks)) if own else executor
    try:
        futures = {_submit(ex, fn, t, retries): i for i, t in enumerate(tasks)}
        if _is_dask(ex):
            from distributed import as_completed as dask_completed

            for fut in dask_completed(list(futures)):
                yield futures[fut], fut.result()
        else:
            from concurrent.futures import as_completed

            for cf in as_completed(futures):
                yield futures[cf], cf.result()
    finally:
        if own:
            ex.shutdown(wait=True, cancel_futures=True)


class RollingTasks:
    """Tasks submitted while others run, collected as they finish: on ``executor`` (a
    concurrent.futures Executor or a dask.distributed Client), or (None) run at submission."""

    def __init__(self, executor: Any = None) -> None:
        self.executor = executor
        self._pending: dict[Any, int] = {}
        self._done: list[tuple[int, Any]] = []
        self._failed: list[Exception] = []
        self._count = 0

    def submit(self, fn: Callable[[Any], Any], task: Any) -> int:
        """Start ``fn(task)``; its key (0, 1, … in submission order)."""
        key, self._count = self._count, self._count + 1
        if self.executor is None:
            try:
                self._done.append((key, fn(task)))
            except Exception as exc:  # raised by finished(), as on an executor
                self._failed.append(exc)
        else:
            self._pending[_submit(self.executor, fn, task)] = key
        return key

    @property
    def busy(self) -> bool:
        """Are results left to collect?"""
        return bool(self._pending or self._done or self._failed)

    def finished(self) -> list[tuple[int, Any]]:
        """(key, result) of the tasks that have finished since the last call, at least one
        (waiting for it); an exception raised by a task is raised here."""
        if self._failed:
            raise self._failed.pop(0)
        if not self._done and self._pending:
            if _is_dask(self.executor):
                from distributed import wait as dask_wait

                done = dask_wait(list(self._pending), return_when="FIRST_COMPLETED").done
            else:
                from concurrent.futures import FIRST_COMPLETED, wait

                done = wait(list(self._pending), return_when=FIRST_COMPLETED).done
            # in submission order, so that a serial and a parallel run see equal batches alike
            for fut in sorted(done, key=lambda f: self._pending[f]):
                self._done.append((self._pending.pop(fut), fut.result()))
        out, self._done = self._done, []
        return out


def _quiet_worker() -> None:
    """Workers ignore Ctrl-C (the parent handles it: one line, exit 130, no tracebacks), die
    quietly on SIGTERM (the parent's handler, inherited by fork, is not theirs) and with their
    parent."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent()


def _die_with_parent() -> None:
    """Linux: the worker is killed when its parent dies (a SIGKILLed run leaves no orphans)."""
    import signal

    from ._io import linux_libc

    libc = linux_libc()
    if libc is None or not hasattr(libc, "prctl"):  # pragma: no cover - not Linux
        return
    libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() == 1:  # pragma: no cover - the parent died before the call
        os._exit(1)
