"""The search above the local solver: several deterministic starts, the best local optimum kept.

The engine is a local solver; which optimum it reaches depends on its start. This module runs a
problem from several initial guesses (:func:`~scp_arm.guesses.starting_guesses`) and returns the
best verified result with a record of every start, and says what the answer is: a convex
problem's optimum is global; a nonconvex one is "local (best of K starts)".
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

from .guesses import Guess, starting_guesses
from .problem import Problem
from .result import Result, StartRecord, Status

__all__ = ["SolveLocal", "best_of_starts", "start_record"]

#: one local solve of a joint-space problem from a guess (None: the default guess)
SolveLocal = Callable[[Problem, Guess | None], Result]


def start_record(name: str, r: Result) -> StartRecord:
    return StartRecord(name, r.status, r.objective if r.status is Status.OPTIMAL else None, r.iterations)


def best_of_starts(problem: Problem, solve_local: SolveLocal, starts: int) -> Result:
    """The best optimal result of ``solve_local`` from the first ``starts`` guesses, with
    ``starts``, ``optimality``, the total ``iterations`` and the total ``solve_time_s`` (making
    the guesses included, verification excluded) filled in. Without an optimal start, the last
    start's result is returned (its status says why)."""
    t0 = time.perf_counter()
    guesses = starting_guesses(problem, limit=max(starts, 1))
    elapsed = t_guess = time.perf_counter() - t0
    records, best, last = [], None, None
    for g in guesses:
        last = solve_local(problem, g)
        elapsed += last.solve_time_s
        records.append(start_record(g.name, last))
        if last.status is Status.OPTIMAL and (best is None or last.objective < best.objective):
            best = last
    chosen = best if best is not None else last
    assert chosen is not None
    optimality = chosen.optimality
    if chosen.status is Status.OPTIMAL and not optimality.startswith("global"):
        optimality = f"local (best of {len(records)} starts)" if len(records) > 1 else "local (one start)"
    return replace(chosen, starts=tuple(records), optimality=optimality, solve_time_s=elapsed,
                   timings={**chosen.timings, "initial_guess": t_guess},
                   iterations=sum(r.iterations for r in records))
