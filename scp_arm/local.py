"""One local solve of a nonconvex joint-space problem by the SCP engine, wrapped into a Result.

Transcribe (:func:`~scp_arm.nlp.build_nlp`), run :func:`~scp_arm.scp.solve_scp` from a guess,
verify and attach what the problem's structure lets us say (the time certificate).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .guesses import Guess, initial_guess
from .nlp import build_dilated_nlp, build_nlp, dilate, dilation_applies, undilate
from .problem import Problem
from .result import Result
from .scp import SCPSettings, solve_scp
from .scp.backend import BACKEND_NAMES, count_key
from .time_optimal import certificate
from .verify import finalize

__all__ = ["solve_local"]


def solve_local(problem: Problem, guess: Guess | None = None, *, settings: SCPSettings | None = None,
                verify_continuous: bool = True, log: Callable[[str], None] | None = None,
                dilated: bool | None = None) -> Result:
    """SCP from ``guess`` (None: :func:`~scp_arm.guesses.initial_guess`); ``solve_time_s``
    includes making the default guess. The status is the engine's, demoted by the verification.
    ``dilated``: free final time in dilated time (:func:`~scp_arm.nlp.build_dilated_nlp`; None:
    wherever it applies), else on (h, x, u)."""
    t0 = time.perf_counter()
    dilated = dilation_applies(problem) if dilated is None else dilated
    nlp = build_dilated_nlp(problem) if dilated else build_nlp(problem)
    t_nlp = time.perf_counter() - t0
    guess = initial_guess(problem) if guess is None else guess
    t_guess = time.perf_counter() - t0 - t_nlp
    if dilated:
        out = solve_scp(nlp, *dilate(guess.x, guess.u, guess.T), settings=settings, log=log)
        x, u, T = undilate(out.x, out.u)
    else:
        p0 = np.array([guess.T / problem.N]) if problem.free_time else None
        out = solve_scp(nlp, guess.x, guess.u, p0, settings=settings, log=log)
        x, u = out.x, out.u
        T = float(out.p[0]) * problem.N if problem.free_time else problem.T
    cert = certificate(problem, T, out.status) if problem.free_time else None
    proved = cert is not None and cert.globally_optimal
    return finalize(problem, status=out.status, message=out.message, x=x, u=u, T=T,
                    solver=_solver_name(out.timings), iterations=out.iterations, solve_time_s=time.perf_counter() - t0,
                    history=tuple(out.history), method="scp in dilated time" if dilated else "scp",
                    optimality="global (certified: T attains the lower bound)" if proved else "local (one start)",
                    initial_guess=guess.how or guess.name,
                    timings={"nlp_build": t_nlp, "initial_guess": t_guess, **out.timings},
                    certificate=cert,
                    verify_continuous=verify_continuous)


def _solver_name(timings: dict[str, float]) -> str:
    """"scp+" and the QP backends that answered the run's QPs (counts ``qps_<name>`` in the timings)."""
    used = [name for name in BACKEND_NAMES.values() if timings.get(count_key(name), 0.0) > 0]
    return "scp+" + "+".join(used or ["clarabel"])
