"""The global search above the local solver: many deterministic starts, screened at once on
smooth coarse paths, the best few refined by the SCP engine, distinct local optima merged and kept,
the best returned as "local (best of K starts)". What each stage does and the measurements behind
its settings: ``scp_arm/docs/search.md``; the settings: :class:`~scp_arm.search.settings.SearchSettings`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np

from ..executors import RollingTasks, run_tasks, workers
from ..methods.guesses import Guess, starting_guesses
from ..methods.local_solve import capped, solve_local
from ..model.arm import Array
from ..problem.definition import Objective, Problem
from ..problem.units import cost_unit, in_torque_unit, torque_unit
from ..progress import progress_bar
from ..results.result import Result, StartRecord, Status, start_record
from ..scp import SCPSettings
from .optima import clusters, distinct_optima
from .screen import Screened, ScreenSettings, fine_guess, screen
from .settings import SearchSettings
from .tasks import SolveLocal, Task, explore, run_task
from .unscreened import flow_gap, screen_distrusted, screen_trust, unscreened_guesses, unscreened_stage

__all__ = [
    "SolveLocal",
    "best_screened",
    "flow_gap",
    "resolve_candidates",
    "resumable",
    "run_search",
    "run_tasks",
    "screen_record",
    "screen_trust",
    "screenable",
    "search",
    "start_record",
    "unscreened_guesses",
]


def screen_record(s: Screened) -> StartRecord:
    """A screened start: its surrogate cost, Newton iterations and spline grid (not a convex solve)."""
    return StartRecord(s.name, Status.OPTIMAL if s.converged else Status.MAX_ITERATIONS, s.cost,
                       s.iterations, s.intervals, stage="screen")


@dataclass(frozen=True)
class _ScreenTask:
    problem: Problem  # in the solvers' torque unit (scp_arm.problem.units)
    paths: list[tuple[str, Array]]
    settings: ScreenSettings
    cost_unit: float = 1.0  # the screened costs times this are the problem's


def _run_screen(task: _ScreenTask) -> list[Screened]:
    out = screen(task.problem, task.paths, task.settings)
    return out if task.cost_unit == 1.0 else [replace(s, cost=s.cost * task.cost_unit) for s in out]


def screenable(problem: Problem) -> bool:
    """Does the screen apply (joint-space boundary conditions, the energy objective)?"""
    return problem.joint_space and problem.objective is Objective.ENERGY


def best_screened(screened: Sequence[Screened], count: int, st: SearchSettings, unit: float = 1.0) -> list[Screened]:
    """The ``count`` cheapest distinct screened paths: a start that stopped near a cheaper one
    (merged into its basin) is left out, and surrogate costs within ``same_objective`` ×100 with
    control points within ``same_path`` are one (``unit``: the problem's cost unit,
    :func:`~scp_arm.problem.units.cost_unit`)."""
    out: list[Screened] = []
    for s in sorted(screened, key=lambda s: s.cost):
        if len(out) >= count:
            break
        if s.merged:
            continue
        if not any(abs(s.cost - o.cost) <= 100 * st.same_objective * (unit + o.cost)
                   and float(np.max(np.abs(s.control_points - o.control_points))) <= st.same_path for o in out):
            out.append(s)
    return out


def _screen_tasks(problem: Problem, starts: int | None, st: SearchSettings) -> tuple[list[list[_ScreenTask]], int]:
    """The screening tasks of every grid of ``st.screen_intervals`` (``st.screen_chunks`` each; the
    seeded random starts on the first grid only, unless ``st.random_on_every_grid``); (tasks per
    grid, starts of the largest grid)."""
    out, n_starts = [], 0
    in_unit = in_torque_unit(problem, torque_unit(problem))  # the screen's penalties are tuned in it
    for k, M in enumerate(st.screen_intervals):
        guesses = starting_guesses(problem.replace(N=M), limit=starts, random=k == 0 or st.random_on_every_grid)
        paths = [(g.name, g.x[:, :2]) for g in guesses]
        n_starts = max(n_starts, len(paths))
        size = max(1, math.ceil(len(paths) / st.screen_chunks))
        out.append([_ScreenTask(in_unit, paths[i:i + size], replace(st.screen, intervals=M), cost_unit(problem))
                    for i in range(0, len(paths), size)])
    return out, n_starts


def _new_picks(problem: Problem, grid: list[Screened], picked_paths: list[Array],
               st: SearchSettings) -> list[tuple[int, Guess]]:
    """(rank, fine guess) of a grid's best screened paths, leaving out a path within
    ``st.same_pick`` of an earlier grid's pick (``picked_paths``, extended here)."""
    out = []
    for rank, picked in enumerate(best_screened(grid, st.refine, st, cost_unit(problem))):
        g = fine_guess(problem, picked)
        if not any(float(np.max(np.abs(g.x[:, :2] - e))) <= st.same_pick for e in picked_paths):
            picked_paths.append(g.x[:, :2])
            out.append((rank, g))
    return out


def _screen_and_refine(problem: Problem, solve_local: SolveLocal, explore_local: SolveLocal,
                       exact_local: SolveLocal | None, starts: int | None, executor: Any,
                       st: SearchSettings) -> tuple[list[tuple[str, Result]], list[Screened], int, float]:
    """Every start screened on every grid, the default guess solved, and each grid's best
    ``st.refine`` paths refined as soon as that grid's chunks are in (by ``explore_local``, and by
    ``exact_local`` too unless None) — one set of tasks, so no worker waits for a stage to end;
    (finals: the default guess's first, then the refinements in grid, rank and variant order;
    screened; starts; seconds until the screen was done)."""
    t0 = time.perf_counter()
    grids, n_starts = _screen_tasks(problem, starts, st)
    pool = RollingTasks(executor)
    chunk_of = {pool.submit(_run_screen, t): (k, i) for k, tasks in enumerate(grids) for i, t in enumerate(tasks)}
    default = starting_guesses(problem, limit=1)[0]
    default_key = pool.submit(run_task, Task(solve_local, problem, default))
    chunks: list[list[list[Screened] | None]] = [[None] * len(tasks) for tasks in grids]
    refined: dict[int, tuple[int, int, int, Guess]] = {}  # key: (grid, rank, variant, guess)
    variants = [(explore_local, "")] + ([(exact_local, " (exact Hessian)")] if exact_local is not None else [])
    results: dict[int, Result] = {}
    t_screen = 0.0
    next_grid = 0  # the grids' picks are made in grid order, so that they do not depend on the workers
    picked_paths: list[Array] = []
    picks = st.refine_exact_picks if problem.resolved else None
    twins = st.refine if picks is None else min(st.refine, picks)
    per_grid = st.refine + twins * (len(variants) - 1)
    bar = progress_bar(len(chunk_of) + 1 + len(grids) * per_grid, "searching",
                       "task", enabled=st.progress)
    try:
        while pool.busy:
            for key, out in pool.finished():
                bar.update(1)
                if key not in chunk_of:
                    results[key] = out
                    continue
                k, i = chunk_of[key]
                chunks[k][i] = out
                if all(c is not None for grid_chunks in chunks for c in grid_chunks):
                    t_screen = time.perf_counter() - t0  # (serially, the default guess's solve included)
                while next_grid < len(grids) and all(c is not None for c in chunks[next_grid]):
                    grid = [s for c in chunks[next_grid] if c is not None for s in c]
                    for rank, g in _new_picks(problem, grid, picked_paths, st):
                        for v, (local, suffix) in enumerate(variants):
                            if v and picks is not None and rank >= picks:
                                continue
                            gv = replace(g, name=g.name + suffix) if suffix else g
                            refined[pool.submit(run_task, Task(local, problem, gv))] = (next_grid, rank, v, gv)
                    next_grid += 1
                    # the refinements now known, the grids left at their most
                    bar.set_total(len(chunk_of) + 1 + len(refined) + (len(grids) - next_grid) * per_grid)
    finally:
        bar.close()
    finals = [(default.name, results[default_key])]
    finals += [(g.name, results[key]) for key, (_, _, _, g) in sorted(refined.items(), key=lambda kv: kv[1][:3])]
    screened = [s for grid_chunks in chunks for c in grid_chunks if c is not None for s in c]
    return finals, screened, n_starts, t_screen


def resumable(finals: Sequence[tuple[str, Result]], st: SearchSettings) -> list[Guess]:
    """The last iterates of the runs that ran out of convex solves while cheaper than the best
    optimum found (by more than ``same_objective``) and nearly feasible (dynamics defect at most
    ``resume_defect``), the cheapest ``resume`` of them, as guesses to resume from: such a run was
    converging into a cheaper basin when its budget ended."""
    incumbent = min((r.objective for _, r in finals if r.status is Status.OPTIMAL), default=math.inf)
    unit = cost_unit(finals[0][1].problem) if finals else 1.0
    cut = incumbent - st.same_objective * (unit + abs(incumbent)) if math.isfinite(incumbent) else math.inf
    todo = [(r.objective, name, r) for name, r in finals
            if r.status is Status.MAX_ITERATIONS and r.history and r.history[-1].defect <= st.resume_defect
            and r.objective < cut and np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.u))]
    todo.sort(key=lambda t: t[0])
    return [Guess(f"{name} (resumed)", r.x, r.u, r.T, how="the last iterate of a run out of convex solves")
            for _, name, r in todo[:st.resume]]


def _best(finals: Sequence[tuple[str, Result]]) -> Result:
    """The best result: optimal before anything else, then the lowest objective."""
    return min((r for _, r in finals), key=lambda r: (r.status is not Status.OPTIMAL, r.objective))


def resolve_candidates(finals: Sequence[tuple[str, Result]], st: SearchSettings) -> list[tuple[str, Result]]:
    """The explored optima worth resolving: one run per distinct optimum (the cheapest of its
    cluster), the ``st.resolve`` cheapest of those within ``st.resolve_within`` (relative) of the
    cheapest, best first."""
    groups = clusters(finals, st)
    unit = cost_unit(groups[0][0].problem) if groups else 1.0
    bound = groups[0][0].objective * (1.0 + st.resolve_within) + 1e-12 * unit if groups else 0.0
    return [(names[0], rep) for rep, names, _ in groups[:st.resolve] if rep.objective <= bound]


def search(problem: Problem, solve_local: SolveLocal, explore_local: SolveLocal, starts: int | None = None,
           settings: SearchSettings | None = None, executor: Any = None,
           exact_local: SolveLocal | None = None, probe_local: Callable[[int], SolveLocal] | None = None,
           resolve: tuple[Problem, SolveLocal] | None = None, log: Callable[[str], None] | None = None) -> Result:
    """The best of up to ``starts`` starts (None: all), see the module docstring. ``solve_local``
    solves the default start; ``explore_local`` the refined and other starts (with
    ``explore_iterations`` convex solves at most); ``exact_local`` the same on the exact Hessian
    from the first iterate, for the unscreened stage and each pick's second refinement (None:
    neither); ``probe_local`` maps a number of convex solves to the same solve capped there, for
    the unscreened stage's probes (None: no probes). ``resolve`` (the problem at its own accuracy,
    its local solve): ``problem`` is then the exploring one (a looser ``flow_tol``), and the
    candidates of :func:`resolve_candidates` are solved again on the resolved problem from their
    explored answers; the best resolved one is returned and the local optima are the resolved ones.
    ``log`` receives one line per stage and per start as each stage ends (None: silent)."""
    st = settings or SearchSettings()
    say = _Log(log)
    t0 = time.perf_counter()
    screened: list[Screened] = []
    with workers(executor, st.jobs) as ex:  # one set of worker processes for every task
        if screenable(problem) and st.screen_intervals and starts != 1:
            twice = exact_local if st.refine_exact else None
            finals, screened, n_starts, t_screen = _screen_and_refine(problem, solve_local, explore_local, twice,
                                                                      starts, ex, st)
            say(f"screened {len(screened)} starts on spline grids M = {', '.join(map(str, st.screen_intervals))} "
                f"({t_screen:.2f} s); the default start and {len(finals) - 1} picks refined by SCP:")
            say.starts(finals)
        else:
            finals = _unscreened_starts(problem, solve_local, explore_local, starts, ex, st)
            n_starts, t_screen = len(finals), 0.0
            say(f"{len(finals)} starts solved by SCP:")
            say.starts(finals)
        probed: list[tuple[str, Result]] = []  # probes that did not converge: records only
        if (screened and st.unscreened > 0 and (best := _best(finals)).status is Status.OPTIMAL
                and (why := screen_distrusted(problem, best, screened, st))):
            raw_local = exact_local if exact_local is not None and st.unscreened_exact else explore_local
            probe = probe_local if why.probe else None
            # a caller's cap on the starts holds for the probes too: no random guesses of their own
            probe_settings = st if starts is None else replace(st, probe_random=0)
            if why.light:  # the screen distrusted on a resolved problem: no batches, the lighter probes of every guess
                probe_settings = replace(probe_settings, unscreened=0, probe_stages=st.distrust_probe_stages)
            more, probed, n_extra = unscreened_stage(problem, screened, raw_local, probe, best.objective, ex,
                                                      probe_settings)
            say(f"{why.reason}: {n_extra} unscreened starts ({len(probed)} probes stopped early), solved in full:")
            say.starts(more)
            finals += more
            n_starts += n_extra
        if len(finals) > 1 and st.resume > 0 and (again := resumable(finals, st)):
            resumed = [(g.name, r) for g, r in zip(again, explore(problem, explore_local, again, ex, st))]
            say(f"{len(resumed)} runs out of convex solves resumed:")
            say.starts(resumed)
            finals += resumed
        explored = finals
        if resolve is not None:  # the candidates that can win, resolved to the problem's own accuracy
            finals = _resolve_stage(finals, resolve, ex, st, say)
    optima = distinct_optima(finals, st)
    records = tuple(screen_record(s) for s in screened) + tuple(start_record(n, r) for n, r in explored + probed)
    if resolve is not None:
        records += tuple(start_record(n, r, stage="resolve") for n, r in finals)
        # the explored optima not resolved, said so: their costs are of the looser accuracy
        optima += [replace(o, resolved=False) for o in distinct_optima(explored, st)
                   if not any(n.startswith(f"{s} (resolved)") or n == s for n, _ in finals for s in o.starts)]
    best = _best(finals)
    optimality = best.optimality
    if best.status is Status.OPTIMAL and not optimality.startswith("global"):
        optimality = f"local (best of {n_starts} starts)" if n_starts > 1 else "local (one start)"
    elapsed = time.perf_counter() - t0
    say(f"best: {best.status.value}, {say.value(best)} from {_winner(finals, best)} "
        f"({best.iterations} convex solves of its own), {len(optima)} distinct optima, {elapsed:.2f} s")
    return replace(best, starts=records, local_optima=tuple(optima), optimality=optimality,
                   iterations=sum(r.iterations for _, r in (finals + probed if resolve is None
                                                             else finals + explored + probed)),
                   solve_time_s=elapsed,
                   timings={**best.timings, "screen": t_screen, "search": elapsed})


def _unscreened_starts(problem: Problem, solve_local: SolveLocal, explore_local: SolveLocal, starts: int | None,
                       executor: Any, st: SearchSettings) -> list[tuple[str, Result]]:
    """Without a screen: every starting guess solved by SCP (the default one by ``solve_local``)."""
    todo = starting_guesses(problem, limit=starts)
    tasks = [Task(solve_local if k == 0 else explore_local, problem, g) for k, g in enumerate(todo)]
    bar = progress_bar(len(tasks), "starts", "start", enabled=st.progress)
    try:
        fine = run_tasks(run_task, tasks, executor, st.jobs, on_done=bar.update)
    finally:
        bar.close()
    return [(g.name, r) for g, r in zip(todo, fine)]


def _resolve_stage(explored: list[tuple[str, Result]], resolve: tuple[Problem, SolveLocal], executor: Any,
                   st: SearchSettings, say: _Log) -> list[tuple[str, Result]]:
    """The candidates of :func:`resolve_candidates` solved again on the resolved problem from their
    explored answers; when none of them is optimal, the explored runs stand (said so)."""
    guesses = [Guess(f"{name} (resolved)", r.x, r.u, r.T, how=f"the explored optimum from {name}")
               for name, r in resolve_candidates(explored, st)]
    final_problem, resolve_local = resolve
    finals = [(g.name, r) for g, r in zip(guesses, explore(final_problem, resolve_local, guesses, executor, st))]
    say(f"{len(finals)} candidates resolved to flow_tol {final_problem.flow_tol:g}:")
    say.starts(finals)
    if not any(r.status is Status.OPTIMAL for _, r in finals):  # nothing resolved: keep the rest
        return finals or explored
    return finals


def run_search(problem: Problem, scp_settings: SCPSettings, settings: SearchSettings, starts: int | None = None,
               executor: Any = None, log: Callable[[str], None] | None = None) -> Result:
    """:func:`search` with its local solves made from the engine's ``scp_settings``: the default
    start and the resolving solves as given (on Clarabel unless a backend is named), the exploring
    ones capped at ``explore_iterations`` convex solves on ``explore_flow_tol``, their exact-Hessian
    twins and the probes' capped runs (see ``scp_arm/docs/search.md``). Not verified in continuous time:
    the caller verifies the answer. ``log``: the search's lines (:func:`search`) when
    ``scp_settings.verbose`` is set."""
    st = settings
    # the search's local solves on Clarabel unless the caller names a backend: on 240 seeded moves
    # PIQP's refinements reached a worse optimum on 5 (hard moves whose refinements end at the
    # iteration limit, where round-off picks the basin) and a better one on none, for 7 % less time
    chosen = scp_settings if scp_settings.qp_backend != "auto" else replace(scp_settings, qp_backend="clarabel")
    local = partial(solve_local, settings=chosen, verify_continuous=False)
    exploring = replace(chosen, max_iterations=st.explore_iterations)
    # free final time has 3 starts and flat singular arcs: its exploring solves keep the retry
    retry = st.explore_retry or problem.free_time
    explore = capped(exploring, st.explore_iterations, rounds=st.explore_rounds, retry=retry,
                     safety=st.explore_safety)
    # on the exact Hessian from the start: the unscreened stage's raw guesses and each pick's second
    # refinement
    exact = replace(exploring, exact_below=math.inf)
    explored, resolve = problem, None
    if problem.resolved and problem.flow_tol is not None and st.explore_flow_tol > problem.flow_tol:
        # explore on a looser accuracy, resolve the candidates that can win
        explored = problem.replace(flow_tol=st.explore_flow_tol)
        resolve = (problem, local)
    cap = partial(capped, rounds=st.explore_rounds, retry=retry, safety=st.explore_safety)
    return search(explored, local, explore, starts, st, executor,
                  exact_local=cap(exact, exploring.max_iterations), probe_local=partial(cap, exact), resolve=resolve,
                  log=log if scp_settings.verbose else None)


class _Log:
    """The search's lines for ``--verbose``: one per stage, one per start (``search: `` first)."""

    def __init__(self, log: Callable[[str], None] | None) -> None:
        self.log = log

    def __call__(self, line: str) -> None:
        if self.log is not None:
            self.log(f"search: {line}")

    @staticmethod
    def value(r: Result) -> str:
        if r.status is not Status.OPTIMAL:
            return f"J at its last iterate {r.objective:.8g}" if math.isfinite(r.objective) else "no objective"
        return f"T = {r.T:.10g} s" if r.problem.free_time else f"J = {r.objective:.10g}"

    def starts(self, runs: Sequence[tuple[str, Result]]) -> None:
        if self.log is None:
            return
        for name, r in runs:
            self.log(f"search:   {name}: {r.status.value}, {self.value(r)}, {r.iterations} convex solves")


def _winner(finals: Sequence[tuple[str, Result]], best: Result) -> str:
    """The name of the start whose run is ``best``."""
    return next((name for name, r in finals if r is best), "?")
