"""One local solve of a nonconvex joint-space problem by the SCP engine, wrapped into a Result.

Transcribe (:func:`~scp_arm.problem.nlp.build_nlp`), run :func:`~scp_arm.scp.solve_scp` from a guess,
verify and attach what the problem's structure lets us say (the time certificate).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial

import numpy as np

from ..model.arm import Array
from ..problem.definition import RANGES, Problem
from ..problem.nlp import build_dilated_nlp, build_nlp, dilate, dilation_applies, horizon_bounds, undilate
from ..problem.transcription import choose_substeps
from ..problem.units import control_unit, cost_unit, in_torque_unit, torque_unit
from ..results.finalize import finalize
from ..results.result import Result, Status
from ..results.verify import flow_gate, verify
from ..scp import SCPSettings, solve_scp
from ..scp.backend import BACKEND_NAMES, count_key
from ..status import IterationRecord
from .guesses import Guess, initial_guess
from .time_optimal import certificate

__all__ = ["FLOW_SAFETY", "RESOLVE_ROUNDS", "capped", "regrid", "solve_local"]


#: the error control aims at this fraction of ``flow_tol`` (the step-doubling estimate is good to a
#: few tens of per cent on fast intervals; the gate checks the exact flow against ``flow_tol`` itself)
FLOW_SAFETY = 0.1
#: re-solves on a finer grid at most, after the first solve of a resolved problem
RESOLVE_ROUNDS = 4


def solve_local(problem: Problem, guess: Guess | None = None, *, settings: SCPSettings | None = None,
                verify_continuous: bool = True, log: Callable[[str], None] | None = None,
                dilated: bool | None = None, rounds: int = RESOLVE_ROUNDS, retry: bool = True,
                safety: float = FLOW_SAFETY) -> Result:
    """SCP from ``guess`` (None: :func:`~scp_arm.methods.guesses.initial_guess`); ``solve_time_s``
    includes making the default guess. The status is the engine's, demoted by the verification.
    ``dilated``: free final time in dilated time (:func:`~scp_arm.problem.nlp.build_dilated_nlp`; None:
    wherever it applies), else on (h, x, u).

    On a resolved problem (:attr:`~scp_arm.problem.definition.Problem.resolved`) the substeps per interval
    are chosen from the guess by the error estimate (:func:`~scp_arm.problem.transcription.choose_substeps`,
    at ``safety × flow_tol``, by default :data:`FLOW_SAFETY`), and after each solve from its answer:
    where an interval needs more, the problem is solved again on the finer grid from the last answer (counts only grow,
    at most ``rounds`` times); with ``retry`` a solve that does not converge is tried once more on
    twice the counts. The result's problem carries the grid it was solved on."""
    if not problem.resolved:
        return _solve_once(problem, guess, settings, verify_continuous, log, dilated)
    t0 = time.perf_counter()
    guess = initial_guess(problem) if guess is None else guess
    grid = problem if isinstance(problem.substeps, tuple) else regrid(problem, guess.x, guess.u, guess.T, safety)
    iterations, history = 0, list[IterationRecord]()

    def attempt(grid: Problem, warm: Guess) -> tuple[Problem, Result]:
        # a solve that does not converge (SCP can cycle near a degenerate optimum, free final time
        # most) is tried once more on twice the counts
        nonlocal iterations
        for tried in (grid, _doubled(grid)) if retry else (grid,):
            out = _solve_once(tried, warm, settings, False, log, dilated)
            history.extend(replace(h, solves=h.solves + iterations) for h in out.history)  # counted on
            iterations += out.iterations
            if out.status is Status.OPTIMAL:
                break
        return tried, out

    grid, r = attempt(grid, guess)
    for _ in range(rounds):
        if r.status is not Status.OPTIMAL:  # (a capped or failed run is returned as it ended)
            break
        finer = regrid(grid, r.x, r.u, r.T, safety)
        if finer is grid:
            break
        tried, again = attempt(finer, Guess(f"{guess.name} (resolved)", r.x, r.u, r.T, guess.how))
        if again.status is not Status.OPTIMAL:  # given up: the last optimal answer stands, and the
            break  # gate judges its flow (the grids aim at a margin below flow_tol)
        grid, r = tried, again
    if verify_continuous:
        r = replace(r, verification=verify(grid, r.x, r.u, r.T, continuous=True, kkt=r.status is Status.OPTIMAL,
                                           known=r.verification))
        r = flow_gate(r)
    return replace(r, iterations=iterations, history=tuple(history), solve_time_s=time.perf_counter() - t0,
                   initial_guess=guess.how or guess.name)


def regrid(problem: Problem, x: Array, u: Array, T: float, safety: float = FLOW_SAFETY) -> Problem:
    """``problem`` on the substeps its error control asks for at the trajectory (x, u) over T [s]
    (at ``safety × flow_tol``; never fewer than it has); the same object when no interval needs more."""
    assert problem.flow_tol is not None
    have = np.asarray(problem.substep_counts)
    need = choose_substeps(problem.model, T / problem.N, x[:-1], u, safety * problem.flow_tol, minimum=have,
                           maximum=int(RANGES["substeps"][1]))
    if np.all(need <= have):
        return problem
    return problem.replace(substeps=tuple(int(c) for c in np.maximum(need, have)))


def _doubled(problem: Problem) -> Problem:
    """``problem`` on twice its substeps per interval (capped at the range's maximum)."""
    cap = int(RANGES["substeps"][1])
    return problem.replace(substeps=tuple(min(2 * c, cap) for c in problem.substep_counts))


def _solve_once(problem: Problem, guess: Guess | None, settings: SCPSettings | None, verify_continuous: bool,
                log: Callable[[str], None] | None, dilated: bool | None) -> Result:
    """One SCP run on the problem's grid as it is (see :func:`solve_local`)."""
    t0 = time.perf_counter()
    dilated = dilation_applies(problem) if dilated is None else dilated
    unit = torque_unit(problem)  # the engine solves in torques of `unit` N·m (1 for most arms)
    scaled = in_torque_unit(problem, unit)
    nlp = build_dilated_nlp(scaled) if dilated else build_nlp(scaled)
    t_nlp = time.perf_counter() - t0
    guess = initial_guess(problem) if guess is None else guess
    t_guess = time.perf_counter() - t0 - t_nlp
    cu = control_unit(problem, unit)
    if dilated:
        out = solve_scp(nlp, *dilate(guess.x, guess.u / cu, guess.T), settings=settings, log=log)
        x, u, T = undilate(out.x, out.u)
    else:
        p0 = np.array([guess.T / problem.N]) if problem.free_time else None
        out = solve_scp(nlp, guess.x, guess.u / cu, p0, settings=settings, log=log)
        x, u = out.x, out.u
        T = float(out.p[0]) * problem.N if problem.free_time else problem.T
    u = u * cu
    history = tuple(out.history)
    if unit != 1.0:  # the engine's costs in the problem's units
        history = tuple(replace(h, cost=h.cost * cost_unit(problem)) for h in history)
    status, message = out.status, out.message
    if problem.free_time and status is Status.OPTIMAL:
        t_lo, t_hi, certified = horizon_bounds(problem)
        if T >= t_hi * (1 - 1e-9) or (not certified and T <= t_lo * (1 + 1e-9)):
            # the solver's own box, not a constraint of the problem: no optimum of it
            status, message = Status.SOLVER_ERROR, (f"the final time stopped at the solver's internal bound "
                                                    f"{t_lo if T <= t_lo * (1 + 1e-9) else t_hi:g} s")
    cert = certificate(problem, T, status) if problem.free_time else None
    proved = cert is not None and cert.globally_optimal
    return finalize(problem, status=status, message=message, x=x, u=u, T=T,
                    solver=_solver_name(out.timings), iterations=out.iterations, solve_time_s=time.perf_counter() - t0,
                    history=history, method="scp in dilated time" if dilated else "scp",
                    optimality="global (certified: T attains the lower bound)" if proved else "local (one start)",
                    initial_guess=guess.how or guess.name,
                    timings={"nlp_build": t_nlp, "initial_guess": t_guess, **out.timings},
                    certificate=cert,
                    verify_continuous=verify_continuous, nlp=None if dilated or unit != 1.0 else nlp)


def _solver_name(timings: dict[str, float]) -> str:
    """"scp+" and the QP backends that answered the run's QPs (counts ``qps_<name>`` in the timings)."""
    used = [name for name in BACKEND_NAMES.values() if timings.get(count_key(name), 0.0) > 0]
    return "scp+" + "+".join(used or ["clarabel"])


def capped(settings: SCPSettings, solves: int, rounds: int = RESOLVE_ROUNDS, retry: bool = True,
           safety: float = FLOW_SAFETY) -> Callable[[Problem, Guess], Result]:
    """:func:`solve_local` with ``settings`` and at most ``solves`` convex solves, not verified in
    continuous time (``rounds``, ``retry``, ``safety``: as there): the search's exploring solves."""
    return partial(solve_local, verify_continuous=False, settings=replace(settings, max_iterations=solves),
                   rounds=rounds, retry=retry, safety=safety)
