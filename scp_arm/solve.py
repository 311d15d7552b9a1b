"""Solve functions: build, solve, wrap. Every one returns a :class:`~scp_arm.result.Result`.

The method follows from the problem's structure: a convex problem is one QP
(:class:`~scp_arm.convex.AccelQP`); anything with a nonconvex part goes through the one
SCP engine (:func:`~scp_arm.scp.solve_scp`), started from the acceleration QP's solution
for the same boundary conditions pushed through inverse dynamics.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .convex import AccelQP, QPSettings
from .errors import InvalidParameterError, UnsupportedProblemError
from .model import Arm, Array
from .nlp import build_nlp
from .problem import Constraints, ControlMode, Problem, preset
from .result import Result, Status
from .scp import SCPSettings, solve_scp
from .verify import finalize

__all__ = ["initial_guess", "solve", "solve_accel", "solve_torque"]

_STATUS = {"optimal": Status.OPTIMAL, "max_iterations": Status.MAX_ITERATIONS, "solver_error": Status.SOLVER_ERROR}


def initial_guess(problem: Problem) -> tuple[Array, Array, str]:
    """(x ``(N+1, 4)``, u ``(N, 2)``, description): the acceleration-controlled minimum-energy
    QP for the same grid, boundary conditions, θ2 and velocity bounds; torques by inverse dynamics."""
    c = problem.constraints
    relaxed = problem.replace(
        control=ControlMode.ACCEL,
        constraints=Constraints(theta2_margin=c.theta2_margin, vmax=c.vmax,
                                amax=c.amax if problem.control is ControlMode.ACCEL else None))
    res = AccelQP(relaxed).solve(verify_continuous=False)
    if res.status is not Status.OPTIMAL:
        relaxed = relaxed.replace(constraints=Constraints(theta2_margin=c.theta2_margin))
        res = AccelQP(relaxed).solve(verify_continuous=False)
    if res.status is not Status.OPTIMAL:
        raise UnsupportedProblemError(f"no initial guess: the acceleration QP failed ({res.message})")
    x, u = res.x, res.u
    if problem.control is ControlMode.TORQUE:
        u = problem.arm.inverse_dynamics(x[:-1, :2], x[:-1, 2:], u)
        return x, u, "acceleration QP pushed through inverse dynamics"
    return x, u, "acceleration QP without the nonconvex constraints"


def solve(problem: Problem, *, solver: str = "clarabel", verify_continuous: bool = True,
          qp_settings: QPSettings | None = None, scp_settings: SCPSettings | None = None,
          guess: tuple[Array, Array] | None = None, log: Callable[[str], None] | None = None) -> Result:
    """Solve any supported problem; the method is chosen from its structure.

    ``guess`` (x ``(N+1, 4)``, u ``(N, 2)``) replaces the default initial guess of SCP;
    ``log`` receives one line per SCP iteration when ``scp_settings.verbose`` is set.
    """
    if not problem.nonconvex_parts():
        return AccelQP(problem, qp_settings).solve(solver=solver, verify_continuous=verify_continuous)
    return _solve_scp(problem, verify_continuous=verify_continuous, settings=scp_settings, guess=guess, log=log)


def _solve_scp(problem: Problem, *, verify_continuous: bool, settings: SCPSettings | None,
               guess: tuple[Array, Array] | None, log: Callable[[str], None] | None) -> Result:
    t0 = time.perf_counter()
    nlp = build_nlp(problem)
    if guess is None:
        x0, u0, how = initial_guess(problem)
    else:
        x0, u0 = (np.asarray(a, dtype=float) for a in guess)
        if x0.shape != (problem.N + 1, 4) or u0.shape != (problem.N, 2):
            raise InvalidParameterError("guess", f"shapes {x0.shape}, {u0.shape}",
                                        f"must be ({problem.N + 1}, 4) and ({problem.N}, 2)")
        how = "given by the caller"
    t_guess = time.perf_counter() - t0
    out = solve_scp(nlp, x0, u0, settings=settings, log=log)
    elapsed = time.perf_counter() - t0
    extra: dict[str, Any] = {
        "method": "scp",
        "initial_guess": how,
        "timings_s": {"initial_guess": t_guess, **out.timings},
        "penalty": out.penalty,
        "nonconvex_parts": problem.nonconvex_parts(),
    }
    return finalize(problem, status=_STATUS[out.status], message=out.message, x=out.x, u=out.u, T=problem.T,
                    solver="scp+clarabel", iterations=out.iterations, solve_time_s=elapsed,
                    history=tuple(out.history), extra=extra, verify_continuous=verify_continuous)


def solve_accel(arm: Arm | None = None, *, solver: str = "clarabel", **changes: Any) -> Result:
    """The acceleration-controlled minimum-energy move (SPEC §3 row ``accel``): one convex QP.

    ``changes`` override :class:`~scp_arm.problem.Problem` fields (N, T, start, goal, constraints, ...).
    """
    return solve(preset("accel", arm, **changes), solver=solver)


def solve_torque(arm: Arm | None = None, *, scp_settings: SCPSettings | None = None, **changes: Any) -> Result:
    """The torque-controlled minimum-energy move (SPEC §3 row ``torque``): SCP on RK4 multiple shooting."""
    return solve(preset("torque", arm, **changes), scp_settings=scp_settings)
