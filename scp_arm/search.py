"""The global layer above the local solver: many deterministic starts, screened all at once on
smooth coarse paths, the best few refined by the SCP engine on the problem's grid, distinct local
optima merged and kept.

The engine is a local solver: which optimum it reaches depends on its start. Rest-to-rest arm
moves have many local optima, and the cheapest usually swing the upper arm past hanging and let
gravity do the work — a straight-line start almost never finds them. For the energy objective
the search:

1. makes the deterministic starts of :func:`~scp_arm.guesses.starting_guesses` (the default
   guess, then guesses over the arm's path classes) on each screening grid;
2. screens them (:mod:`scp_arm.screen`: Newton on cubic-spline paths with the inverse dynamics
   as the control, every start at once) on ``screen_intervals`` spline grids — two grids, since
   each ranks some basins that the other misses;
3. refines the best ``refine`` distinct screened paths of each grid on the problem's grid with
   the SCP engine, together with the default guess (so the answer is never worse than the single
   local solve from it) — distinct: a start the screen stopped near a cheaper one (it had joined
   that basin) is not a pick, nor a path within ``same_pick`` of an earlier grid's pick; a grid's
   refinements start as soon as its screen is done, while the other grid is still screened. Each
   pick is refined twice (``refine_exact``): as the engine runs by default (the cost Hessian until
   the dynamics defect is below 0.1) and on the exact Lagrangian Hessian from the first iterate —
   on a rugged landscape the two walk into different basins (measured on 240 moves: five better
   optima, 8–53 % lower, none worse, four of them below IPOPT×40's best, e.g. seed 5 move 20
   22.04 → 12.91, 12.92 against 22.04 in continuous time too; +35 % wall time);
4. when the best optimum found is not resolved by the transcription — its interval flow (RK4
   with 8× the substeps) is more than ``unresolved_flow`` from its next node — the cheapest optima
   may exploit the integrator (an elbow whipped through ±2 rad in a few intervals), which the
   screen's smooth continuous-time paths rank poorly: the raw guesses of the ``unscreened``
   best-screened starts are then solved by SCP as they are (measured on the study's 150 moves:
   18 triggered, 2 better optima — seed 5 move 28 at IPOPT×40's best, seed 2 move 22 14 % lower —, none worse,
   +22 % convex solves in all, 0.5 s of wall time on each triggered move), and the next
   ``unscreened`` of them while a batch lowered the best optimum by ``unscreened_gain`` (1 %), at
   most ``unscreened_batches`` batches (measured on 240 moves: seed 8 move 26 1.0264 → 1.0191,
   IPOPT×40's best, found by the second batch; nothing else changed; +1.1 % convex solves).
   These runs take the exact (convexified) Lagrangian Hessian from their first iterate, not only
   once the defect is small (``exact_local``; measured on the 34 of 240 moves that trigger
   the stage: 18 % fewer convex solves, 9 % less wall time, seed 5 move 26 6.216 → 5.664 and seed 8
   move 20 4.793 → 4.683, both below IPOPT×40's best, nothing worse): the raw guesses are far from
   feasible, and there the cost Hessian alone lets the runs wander. Then (``probe_flow``, by
   default the same trigger) the other raw guesses are probed: on such a transcription which
   basin is cheapest is much of a lottery, which the screen ranks poorly (the best raw guesses of
   three study moves ranked 48th, 63rd and 87th of about 120). Every raw guess not yet run and
   ``probe_random`` (30) more seeded random via-point guesses of each of three kinds
   (:func:`~scp_arm.guesses.probe_guesses`) are probed in ``probe_stages``: all by 10 convex
   solves of their run, the 60 cheapest still running (cost at the last iterate) by 40, and the
   6 cheapest of those solved in full — after some 40 solves the cost ranks the basins well (the
   run that reached the best optimum was at rank 0–2 of the runs still going on five study
   moves), after 10 only roughly (ranks 0–51). Measured on the 240 study moves: seed 0 move 20
   12.61 → 2.34 (IPOPT×40's best 4.67), seed 2 move 26 4.99 → 4.87, seed 7 move 26 16.55 →
   14.53, seed 5 move 20 12.91 → 12.17 (flow gap 0.12: a threshold of 1, tried first, missed
   it), nothing worse; 10–20 s more wall time on a probed move;
5. resumes, from its last iterate, each of the ``resume`` cheapest runs that ran out of convex
   solves while cheaper than the best optimum found and nearly feasible (defect at most
   ``resume_defect``): it was converging into a cheaper basin when its budget ended (measured on
   the study's 210 moves: 2 triggered, one better optimum — seed 2 move 26 24.37 → 5.714, where a
   refinement stopped at J 5.704 with defect 0.03 and its resumption converged in 4 solves);
6. merges the optima found into distinct ones (objective and trajectory distance) and returns
   the best, with every start and every distinct optimum recorded, saying what it is:
   "local (best of K starts)".

Free final time has no screen: its starts (three by default) run the SCP engine directly.
Screening chunks and starts run on an executor (worker processes by default, any
``concurrent.futures.Executor``, or a ``dask.distributed.Client``); the chunks are fixed, so the
answer does not depend on the number of workers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .executors import Dynamic, run_tasks, workers
from .guesses import Guess, probe_guesses, starting_guesses
from .model import Array
from .problem import ControlMode, Objective, Problem
from .progress import progress_bar
from .result import LocalOptimum, Result, StartRecord, Status, start_record
from .screen import Screened, ScreenSettings, fine_guess, screen

__all__ = ["SearchSettings", "SolveLocal", "best_screened", "distinct_optima", "flow_gap", "path_description",
           "resolve_candidates", "resumable", "run_tasks", "screen_record", "screenable", "search", "start_record",
           "unscreened_guesses"]

#: one local solve of a joint-space problem from a guess (picklable for worker processes)
SolveLocal = Callable[[Problem, Guess], Result]


@dataclass(frozen=True)
class SearchSettings:
    """Options of the global search."""

    screen_intervals: tuple[int, ...] = (24, 32)  # spline grids of the screen (energy objective); () : none
    refine: int = 3  # distinct screened paths of each grid refined by SCP on the problem's grid
    same_pick: float = 0.1  # [rad] a pick this close to an earlier grid's (every angle at every node) is not
    # refined again (measured on 63 moves: 15 % fewer convex solves, the same optima)
    screen: ScreenSettings = field(default_factory=ScreenSettings)
    random_on_every_grid: bool = False  # the seeded random starts on the finer grids too (measured: no optimum
    # gained on the study's 33 moves, 16 % more Newton iterations)
    screen_chunks: int = 1  # screening tasks per grid (fixed, so the answer does not depend on the workers;
    # 2 cost 18 % more CPU: each chunk pays its fixed cost per iteration until its slowest start ends)
    explore_iterations: int = 100  # convex solves allowed per refined or exploring start
    same_objective: float = 1e-6  # two optima are one when their objectives agree to this (relative) ...
    same_path: float = 0.05  # ... and their angles to this [rad] at every node
    unresolved_flow: float = 0.02  # [rad, rad/s] a best optimum whose interval flow (RK4 with 8× the
    # substeps) is this far from its next node is not resolved by the transcription: its cheapest optima
    # may exploit the integrator, which the screen's smooth paths do not see — the unscreened stage runs
    unscreened: int = 6  # unscreened starts then (the raw guesses of the best-screened starts, every grid's
    # ranks interleaved), each solved by SCP on the problem's grid from the guess itself
    unscreened_batches: int = 3  # at most this many batches of ``unscreened`` starts, the next one only
    unscreened_gain: float = 0.01  # ... while the last lowered the best optimum by this much (relative)
    unscreened_exact: bool = True  # those runs on the exact Hessian from their first iterate (``search``'s
    # exact_local; False: as the other explored starts, exact once the defect is below 0.1)
    refine_exact: bool = True  # each pick refined a second time, on the exact Hessian from its first iterate
    refine_exact_picks: int | None = 2  # ... on a resolved problem only the best this many picks of each
    # grid (None: all; on the 36 moves of analysis/resolved_study.py: 2 the same optima as all 3 in 8 %
    # less time, 1 or 0 one optimum 0.14 % worse, in 23 % / 35 % less time; the raw grid, where the
    # twins found five better optima on 240 moves, keeps all)
    probe_flow: float = 0.02  # [rad, rad/s] when the best optimum's flow gap is above this too (by default the
    # unscreened stage's own trigger), every other raw guess and ``probe_random`` more random ones of each
    # of three kinds are then probed ...
    probe_random: int = 30
    probe_stages: tuple[tuple[int, int], ...] = ((10, 60), (40, 6))  # ... by their exact-Hessian runs: each
    # (convex solves, keep) runs the guesses left for that many solves and keeps the ``keep`` cheapest still
    # running (cost at the last iterate) for the next; those left after the last are solved in full (): none)
    resume: int = 2  # runs out of convex solves that are cheaper than the best optimum and nearly feasible
    # (dynamics defect <= resume_defect) are resumed from their last iterate, the cheapest this many
    resume_defect: float = 0.1  # [state units]
    explore_flow_tol: float = 1e-3  # [state units] on a resolved problem the starts are explored on this looser
    # accuracy (the substeps from the error estimate at it: a few per interval), where the integrator's
    # artifacts of the raw grid (flow defects up to rad) cannot arise, then ...
    resolve: int = 4  # ... the cheapest this many distinct optima are resolved to the problem's flow_tol from
    # their explored answers, and the search ranks them by their resolved cost
    resolve_within: float = 1.0  # ... those at most this much (relative) above the cheapest explored one
    explore_rounds: int = 4  # an exploring solve re-grids from its answer at most this many times
    explore_safety: float = 0.1  # ... aiming its grid at this × explore_flow_tol
    explore_retry: bool = False  # an exploring solve that does not converge is tried again on twice the counts
    # (off: on 5 study moves the same optima, up to 20 % fewer convex solves; the resolve stage retries)
    jobs: int | None = None  # worker processes; None: all cores; 1: in this process
    progress: bool | None = False  # a progress bar over the starts on stderr (None: when stderr is a terminal)


def screen_record(s: Screened) -> StartRecord:
    """A screened start: its surrogate cost, Newton iterations and spline grid (not a convex solve)."""
    return StartRecord(s.name, Status.OPTIMAL if s.converged else Status.MAX_ITERATIONS, s.cost,
                       s.iterations, s.intervals, stage="screen")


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
    return [LocalOptimum(rep.objective, path_description(rep.x), tuple(names), its, rep.status)
            for rep, names, its in _clusters(results, st)]


def _clusters(results: Sequence[tuple[str, Result]], st: SearchSettings) -> list[tuple[Result, list[str], int]]:
    """The optimal results clustered by objective (``same_objective``) and path (``same_path``),
    best first: (the cheapest run, the names of its cluster, their convex solves)."""
    groups: list[tuple[Result, list[str], int]] = []
    for name, r in sorted((nr for nr in results if nr[1].status is Status.OPTIMAL), key=lambda nr: nr[1].objective):
        for i, (rep, names, its) in enumerate(groups):
            same_j = abs(r.objective - rep.objective) <= st.same_objective * (1.0 + abs(rep.objective))
            if same_j and r.N == rep.N and float(np.max(np.abs(r.x[:, :2] - rep.x[:, :2]))) <= st.same_path:
                groups[i] = (rep, [*names, name], its + r.iterations)
                break
        else:
            groups.append((r, [name], r.iterations))
    return groups


@dataclass(frozen=True)
class _Task:
    solve_local: SolveLocal
    problem: Problem
    guess: Guess


def _run(task: _Task) -> Result:
    return task.solve_local(task.problem, task.guess)


@dataclass(frozen=True)
class _ScreenTask:
    problem: Problem
    paths: list[tuple[str, Array]]
    settings: ScreenSettings


def _run_screen(task: _ScreenTask) -> list[Screened]:
    return screen(task.problem, task.paths, task.settings)


def screenable(problem: Problem) -> bool:
    """Does the screen apply (joint-space boundary conditions, the energy objective)?"""
    return problem.joint_space and problem.objective is Objective.ENERGY


def best_screened(screened: Sequence[Screened], count: int, st: SearchSettings) -> list[Screened]:
    """The ``count`` cheapest distinct screened paths: a start that stopped near a cheaper one
    (merged into its basin) is left out, and surrogate costs within ``same_objective`` ×100 with
    control points within ``same_path`` are one."""
    out: list[Screened] = []
    for s in sorted(screened, key=lambda s: s.cost):
        if len(out) >= count:
            break
        if s.merged:
            continue
        if not any(abs(s.cost - o.cost) <= 100 * st.same_objective * (1 + o.cost)
                   and float(np.max(np.abs(s.control_points - o.control_points))) <= st.same_path for o in out):
            out.append(s)
    return out


def _screen_tasks(problem: Problem, starts: int | None, st: SearchSettings) -> tuple[list[list[_ScreenTask]], int]:
    """The screening tasks of every grid of ``st.screen_intervals`` (``st.screen_chunks`` each; the
    seeded random starts on the first grid only, unless ``st.random_on_every_grid``); (tasks per
    grid, starts of the largest grid)."""
    out, n_starts = [], 0
    for k, M in enumerate(st.screen_intervals):
        guesses = starting_guesses(problem.replace(N=M), limit=starts, random=k == 0 or st.random_on_every_grid)
        paths = [(g.name, g.x[:, :2]) for g in guesses]
        n_starts = max(n_starts, len(paths))
        size = max(1, math.ceil(len(paths) / st.screen_chunks))
        out.append([_ScreenTask(problem, paths[i:i + size], replace(st.screen, intervals=M))
                    for i in range(0, len(paths), size)])
    return out, n_starts


def _new_picks(problem: Problem, grid: list[Screened], picked_paths: list[Array],
               st: SearchSettings) -> list[tuple[int, Guess]]:
    """(rank, fine guess) of a grid's best screened paths, leaving out a path within
    ``st.same_pick`` of an earlier grid's pick (``picked_paths``, extended here)."""
    out = []
    for rank, picked in enumerate(best_screened(grid, st.refine, st)):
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
    run = Dynamic(executor)
    chunk_of = {run.submit(_run_screen, t): (k, i) for k, tasks in enumerate(grids) for i, t in enumerate(tasks)}
    default = starting_guesses(problem, limit=1)[0]
    default_key = run.submit(_run, _Task(solve_local, problem, default))
    chunks: list[list[list[Screened] | None]] = [[None] * len(tasks) for tasks in grids]
    refined: dict[int, tuple[int, int, int, Guess]] = {}  # key: (grid, rank, variant, guess)
    variants = [(explore_local, "")] + ([(exact_local, " (exact Hessian)")] if exact_local is not None else [])
    results: dict[int, Result] = {}
    t_screen = 0.0
    next_grid = 0  # the grids' picks are made in grid order, so that they do not depend on the workers
    picked_paths: list[Array] = []
    picks = st.refine_exact_picks if problem.resolved else None
    twins = st.refine if picks is None else min(st.refine, picks)
    bar = progress_bar(len(chunk_of) + 1 + len(grids) * (st.refine + twins * (len(variants) - 1)), "searching",
                       "task", enabled=st.progress)
    try:
        while run.busy:
            for key, out in run.finished():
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
                            refined[run.submit(_run, _Task(local, problem, gv))] = (next_grid, rank, v, gv)
                    next_grid += 1
    finally:
        bar.close()
    finals = [(default.name, results[default_key])]
    finals += [(g.name, results[key]) for key, (_, _, _, g) in sorted(refined.items(), key=lambda kv: kv[1][:3])]
    screened = [s for grid_chunks in chunks for c in grid_chunks if c is not None for s in c]
    return finals, screened, n_starts, t_screen


def flow_gap(problem: Problem, r: Result, factor: int = 8) -> float:
    """Largest gap [state units] between each node x_{k+1} of ``r`` and the flow from x_k under
    u_k integrated by RK4 with ``factor`` times the problem's substeps: how far the transcription is
    from resolving the motion (0 for acceleration control, whose steps are exact)."""
    if problem.control is not ControlMode.TORQUE or r.x is None or r.u is None:
        return 0.0
    from .transcription import RK4

    grid = r.problem.substeps if r.problem.N == problem.N else problem.substeps  # (the grid r was solved on)
    fine = RK4(problem.model, r.T / problem.N, tuple(factor * np.broadcast_to(grid, (problem.N,))))(r.x[:-1], r.u)
    gap = float(np.max(np.abs(fine - r.x[1:])))
    return gap if math.isfinite(gap) else math.inf


def unscreened_guesses(problem: Problem, screened: Sequence[Screened], count: int) -> list[Guess]:
    """The raw guesses (on the problem's grid, not screened) of the ``count`` best-screened starts
    other than the default guess: every grid's ranks interleaved (first of each grid, then second …),
    each name once."""
    by_name = {g.name: g for g in starting_guesses(problem)[1:]}
    grids: dict[int, list[Screened]] = {}
    for s in screened:
        grids.setdefault(s.intervals, []).append(s)
    ranked = [sorted(g, key=lambda s: s.cost) for _, g in sorted(grids.items())]
    out: list[Guess] = []
    for rank in range(max((len(g) for g in ranked), default=0)):
        for g in ranked:
            if rank < len(g) and g[rank].name in by_name and len(out) < count:
                out.append(by_name.pop(g[rank].name))
    return out


def _unscreened_stage(problem: Problem, screened: Sequence[Screened], raw_local: SolveLocal,
                      probe_local: Callable[[int], SolveLocal] | None, incumbent: float, executor: Any,
                      st: SearchSettings) -> tuple[list[tuple[str, Result]], list[tuple[str, Result]], int]:
    """SCP from the raw guesses of the best-screened starts, ``unscreened`` at a time; a further
    batch (up to ``unscreened_batches``) while the last one lowered the best optimum by at least
    ``unscreened_gain`` (relative): the raw guesses hold basins the screen cannot rank. Then, unless
    ``probe_local`` (convex solves → the capped local solve) is None, the other raw guesses and
    :func:`~scp_arm.guesses.probe_guesses` are probed in ``probe_stages`` and the last stage's
    survivors solved by ``raw_local``. (finals: the runs solved in full and the probes that
    converged; the last probe of every other guess probed, for the records; the number of
    further random guesses.)"""
    out: list[tuple[str, Result]] = []
    ranked = unscreened_guesses(problem, screened, 10**6)
    done = 0
    for b in range(st.unscreened_batches):
        raw = ranked[b * st.unscreened:(b + 1) * st.unscreened]
        if not raw:
            break
        done += len(raw)
        fine = _explore(problem, raw_local, raw, executor, st)
        out += [(f"{g.name} (unscreened)", r) for g, r in zip(raw, fine)]
        found = min((r.objective for r in fine if r.status is Status.OPTIMAL), default=math.inf)
        if not found < incumbent * (1.0 - st.unscreened_gain):
            break
        incumbent = found
    if probe_local is None or not st.probe_stages:
        return out, [], 0
    extra = probe_guesses(problem, st.probe_random)
    pool = ranked[done:] + extra
    alive = list(range(len(pool)))
    last: dict[int, Result] = {}  # each guess's last probe
    for cap, keep in st.probe_stages:
        probes = _explore(problem, probe_local(cap), [pool[k] for k in alive], executor, st)
        last.update(zip(alive, probes))
        out += [(f"{pool[k].name} (probe)", r) for k, r in zip(alive, probes) if r.status is Status.OPTIMAL]
        running = sorted((_probe_cost(r), k) for k, r in zip(alive, probes) if r.status is Status.MAX_ITERATIONS)
        alive = [k for _, k in running[:keep]]
    full = _explore(problem, raw_local, [pool[k] for k in alive], executor, st)
    out += [(f"{pool[k].name} (unscreened)", r) for k, r in zip(alive, full)]
    return (out, [(f"{pool[k].name} (probe)", r) for k, r in sorted(last.items()) if r.status is not Status.OPTIMAL],
            len(extra))


def _probe_cost(r: Result) -> float:
    """A probe's cost at its last iterate (inf when not finite): after some tens of convex solves
    the cheaper probes are the likelier to end in cheap basins."""
    c = r.history[-1].cost if r.history else math.inf
    return c if math.isfinite(c) else math.inf


def _explore(problem: Problem, explore_local: SolveLocal, guesses: Sequence[Guess], executor: Any,
             st: SearchSettings) -> list[Result]:
    """``explore_local`` from each guess, in order, on the executor."""
    return run_tasks(_run, [_Task(explore_local, problem, g) for g in guesses], executor, st.jobs)


def resumable(finals: Sequence[tuple[str, Result]], st: SearchSettings) -> list[Guess]:
    """The last iterates of the runs that ran out of convex solves while cheaper than the best
    optimum found (by more than ``same_objective``) and nearly feasible (dynamics defect at most
    ``resume_defect``), the cheapest ``resume`` of them, as guesses to resume from: such a run was
    converging into a cheaper basin when its budget ended."""
    incumbent = min((r.objective for _, r in finals if r.status is Status.OPTIMAL), default=math.inf)
    cut = incumbent - st.same_objective * (1.0 + abs(incumbent)) if math.isfinite(incumbent) else math.inf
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
    groups = _clusters(finals, st)
    bound = groups[0][0].objective * (1.0 + st.resolve_within) + 1e-12 if groups else 0.0
    return [(names[0], rep) for rep, names, _ in groups[:st.resolve] if rep.objective <= bound]


def search(problem: Problem, solve_local: SolveLocal, explore_local: SolveLocal, starts: int | None = None,
           settings: SearchSettings | None = None, executor: Any = None,
           exact_local: SolveLocal | None = None, probe_local: Callable[[int], SolveLocal] | None = None,
           resolve: tuple[Problem, SolveLocal] | None = None) -> Result:
    """The best of up to ``starts`` starts (None: all), see the module docstring. ``solve_local``
    solves the default start; ``explore_local`` the refined and other starts (with
    ``explore_iterations`` convex solves at most); ``exact_local`` the same on the exact Hessian
    from the first iterate, for the unscreened stage and each pick's second refinement (None:
    neither); ``probe_local`` maps a number of convex solves to the same solve capped there, for
    the unscreened stage's probes (None: no probes). ``resolve`` (the problem at its own accuracy,
    its local solve): ``problem`` is then the exploring one (a looser ``flow_tol``), and the
    candidates of :func:`resolve_candidates` are solved again on the resolved problem from their
    explored answers; the best resolved one is returned and the local optima are the resolved ones."""
    st = settings or SearchSettings()
    t0 = time.perf_counter()
    screened: list[Screened] = []
    with workers(executor, st.jobs) as ex:  # one set of worker processes for every task
        if screenable(problem) and st.screen_intervals and starts != 1:
            twice = exact_local if st.refine_exact else None
            finals, screened, n_starts, t_screen = _screen_and_refine(problem, solve_local, explore_local, twice,
                                                                      starts, ex, st)
        else:
            todo = starting_guesses(problem, limit=starts)
            tasks = [_Task(solve_local if k == 0 else explore_local, problem, g) for k, g in enumerate(todo)]
            bar = progress_bar(len(tasks), "starts", "start", enabled=st.progress)
            try:
                fine = run_tasks(_run, tasks, ex, st.jobs, on_done=bar.update)
            finally:
                bar.close()
            finals = [(g.name, r) for g, r in zip(todo, fine)]
            n_starts, t_screen = len(todo), 0.0
        probed: list[tuple[str, Result]] = []  # probes that did not converge: records only
        if (screened and st.unscreened > 0 and (best := _best(finals)).status is Status.OPTIMAL
                and (gap := flow_gap(problem, best)) > st.unresolved_flow):
            raw_local = exact_local if exact_local is not None and st.unscreened_exact else explore_local
            probe = probe_local if gap > st.probe_flow else None
            # a caller's cap on the starts holds for the probes too: no random guesses of their own
            pst = st if starts is None else replace(st, probe_random=0)
            more, probed, n_extra = _unscreened_stage(problem, screened, raw_local, probe, best.objective, ex, pst)
            finals += more
            n_starts += n_extra
        if len(finals) > 1 and st.resume > 0 and (again := resumable(finals, st)):
            finals += [(g.name, r) for g, r in zip(again, _explore(problem, explore_local, again, ex, st))]
        explored = finals
        if resolve is not None:  # the candidates that can win, resolved to the problem's own accuracy
            candidates = resolve_candidates(finals, st)
            guesses = [Guess(f"{name} (resolved)", r.x, r.u, r.T, how=f"the explored optimum from {name}")
                       for name, r in candidates]
            final_problem, resolve_local = resolve
            finals = [(g.name, r) for g, r in zip(guesses, _explore(final_problem, resolve_local, guesses, ex, st))]
            if not any(r.status is Status.OPTIMAL for _, r in finals):  # nothing resolved: say so, keep the rest
                finals = finals or explored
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
    return replace(best, starts=records, local_optima=tuple(optima), optimality=optimality,
                   iterations=sum(r.iterations for _, r in (finals + probed if resolve is None
                                                             else finals + explored + probed)),
                   solve_time_s=elapsed,
                   timings={**best.timings, "screen": t_screen, "search": elapsed})
