"""The global layer above the local solver: many deterministic starts, screened on a coarse grid,
the best few refined on the problem's grid, distinct local optima merged and kept.

The engine is a local solver: which optimum it reaches depends on its start. Rest-to-rest arm
moves have many local optima, and the cheapest usually swing the upper arm past hanging and let
gravity do the work — a straight-line start almost never finds them. The search:

1. makes the deterministic starts of :func:`~scp_arm.guesses.starting_guesses` (the default
   guess, then guesses over the arm's path classes);
2. solves them on the problem's grid (``explore_iterations`` convex solves at most per start)
   or, when that grid is finer than ``screen_N`` intervals, screens them on a grid of
   ``screen_N`` intervals of ``screen_substeps`` RK4 steps each;
3. refines the best ``refine`` distinct screening optima on the problem's grid, warm-started
   by interpolation, together with the default guess (so the answer is never worse than the
   single local solve from it);
4. merges the optima found into distinct ones (objective and trajectory distance) and returns
   the best, with every start and every distinct optimum recorded, saying what it is:
   "local (best of K starts)".

Starts run on an executor (worker processes by default, any ``concurrent.futures.Executor``,
or a ``dask.distributed.Client``); the answer does not depend on the number of workers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .executors import run_tasks
from .guesses import Guess, starting_guesses
from .model import Array
from .problem import Problem
from .progress import progress_bar
from .result import LocalOptimum, Result, StartRecord, Status

__all__ = ["SearchSettings", "SolveLocal", "distinct_optima", "path_description", "run_tasks", "search",
           "start_record"]

#: one local solve of a joint-space problem from a guess (picklable for worker processes)
SolveLocal = Callable[[Problem, Guess], Result]


@dataclass(frozen=True)
class SearchSettings:
    """Options of the global search."""

    screen_N: int = 100  # noqa: N815 - intervals of the screening grid (no screening when the problem's N ≤ this)
    screen_substeps: int = 2  # RK4 steps per screening interval (the coarse grid keeps the fine grid's basins)
    explore_iterations: int = 100  # convex solves allowed per exploring start (measured: 60 loses 3 of 30 optima)
    refine: int = 6  # distinct screening optima refined on the problem's grid
    same_objective: float = 1e-6  # two optima are one when their objectives agree to this (relative) ...
    same_path: float = 0.05  # ... and their angles to this [rad] at every node
    jobs: int | None = None  # worker processes; None: all cores; 1: in this process
    progress: bool | None = False  # a progress bar over the starts on stderr (None: when stderr is a terminal)


def start_record(name: str, r: Result) -> StartRecord:
    return StartRecord(name, r.status, r.objective if r.status is Status.OPTIMAL else None, r.iterations, r.N)


def path_description(x: Array) -> str:
    """The path class of a trajectory ``(N+1, ≥2)``: where the upper arm goes relative to hanging
    (θ1 = −π/2 mod 2π) and upright (π/2 mod 2π), and what the elbow does."""
    th1, th2 = x[:, 0], x[:, 1]
    lo, hi = float(np.min(th1)), float(np.max(th1))
    hanging = [-math.pi / 2 + 2 * math.pi * k for k in range(-3, 4)]
    upright = [h + math.pi for h in hanging]
    parts = []
    if any(lo < h < hi for h in hanging):
        parts.append(f"upper arm swings past hanging (θ1 from {lo:.2f} to {hi:.2f})")
    elif any(lo < u < hi for u in upright):
        parts.append(f"upper arm passes upright (θ1 from {lo:.2f} to {hi:.2f})")
    else:
        parts.append(f"upper arm within θ1 ∈ [{lo:.2f}, {hi:.2f}]")
    if np.min(th2) < -0.1 and np.max(th2) > 0.1:
        parts.append("elbow flips")
    else:
        parts.append("elbow " + ("+" if np.mean(th2) >= 0 else "−"))
    return ", ".join(parts)


def distinct_optima(results: Sequence[tuple[str, Result]], st: SearchSettings) -> list[LocalOptimum]:
    """The distinct optimal results, best first: one entry per (objective, path) cluster, naming
    the starts that reached it and their convex solves."""
    groups: list[tuple[Result, list[str], int]] = []
    for name, r in sorted((nr for nr in results if nr[1].status is Status.OPTIMAL), key=lambda nr: nr[1].objective):
        for i, (rep, names, its) in enumerate(groups):
            same_j = abs(r.objective - rep.objective) <= st.same_objective * (1.0 + abs(rep.objective))
            if same_j and r.N == rep.N and float(np.max(np.abs(r.x[:, :2] - rep.x[:, :2]))) <= st.same_path:
                groups[i] = (rep, [*names, name], its + r.iterations)
                break
        else:
            groups.append((r, [name], r.iterations))
    return [LocalOptimum(rep.objective, path_description(rep.x), tuple(names), its, rep.status)
            for rep, names, its in groups]


def _interpolated(coarse: Result, problem: Problem, name: str) -> Guess:
    """A coarse solution on the problem's grid: states interpolated linearly between the coarse
    nodes, controls held (ZOH) as on the coarse grid."""
    T = coarse.T
    t_fine = np.linspace(0.0, T, problem.N + 1)
    x = np.stack([np.interp(t_fine, coarse.t, coarse.x[:, i]) for i in range(coarse.x.shape[1])], axis=1)
    k = np.minimum((t_fine[:-1] / (T / coarse.N)).astype(int), coarse.N - 1)
    return Guess(name, x, coarse.u[k], T, f"refined from the screening optimum of {name}")


@dataclass(frozen=True)
class _Task:
    solve_local: SolveLocal
    problem: Problem
    guess: Guess


def _run(task: _Task) -> Result:
    return task.solve_local(task.problem, task.guess)


def _run_all(tasks: list[_Task], executor: Any, st: SearchSettings, what: str) -> list[Result]:
    bar = progress_bar(len(tasks), what, "start", enabled=st.progress)
    try:
        return run_tasks(_run, tasks, executor, st.jobs, on_done=bar.update)
    finally:
        bar.close()


def search(problem: Problem, solve_local: SolveLocal, explore_local: SolveLocal, starts: int | None = None,
           settings: SearchSettings | None = None, executor: Any = None) -> Result:
    """The best of up to ``starts`` starts (None: all), see the module docstring. ``solve_local``
    solves the default start and the refinements; ``explore_local`` every other start (with
    ``explore_iterations`` convex solves at most)."""
    st = settings or SearchSettings()
    t0 = time.perf_counter()
    screened: list[tuple[str, Result]] = []
    if starts != 1 and problem.N > st.screen_N:
        coarse = problem.replace(N=st.screen_N, substeps=max(problem.substeps, st.screen_substeps))
        coarse_guesses = starting_guesses(coarse, limit=starts)  # the same starts, made on the coarse grid
        n_starts = len(coarse_guesses)
        res = _run_all([_Task(explore_local, coarse, g) for g in coarse_guesses], executor, st,
                       f"screening on N = {coarse.N}")
        screened = [(g.name, r) for g, r in zip(coarse_guesses, res)]
        by_name = dict(screened)
        direct = starting_guesses(problem, limit=1)[0]
        todo = [direct] + [_interpolated(by_name[o.starts[0]], problem, o.starts[0])
                           for o in distinct_optima(screened, st)[: st.refine] if o.starts[0] != direct.name]
        tasks = [_Task(solve_local, problem, g) for g in todo]
    else:
        todo = starting_guesses(problem, limit=starts)
        n_starts = len(todo)
        tasks = [_Task(solve_local if k == 0 else explore_local, problem, g) for k, g in enumerate(todo)]
    fine = _run_all(tasks, executor, st, "starts")
    finals = [(g.name, r) for g, r in zip(todo, fine)]
    optima = distinct_optima(finals, st)
    records = tuple(start_record(n, r) for n, r in screened) + tuple(start_record(n, r) for n, r in finals)
    best = min((r for _, r in finals), key=lambda r: (r.status is not Status.OPTIMAL, r.objective))
    optimality = best.optimality
    if best.status is Status.OPTIMAL and not optimality.startswith("global"):
        optimality = f"local (best of {n_starts} starts)" if n_starts > 1 else "local (one start)"
    elapsed = time.perf_counter() - t0
    return replace(best, starts=records, local_optima=tuple(optima), optimality=optimality,
                   iterations=sum(r.iterations for r in records), solve_time_s=elapsed,
                   timings={**best.timings, "search": elapsed})
