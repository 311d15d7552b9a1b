"""Solve functions: one per problem family, all returning :class:`~scp_arm.result.Result`."""

from __future__ import annotations

from typing import Any

from .convex import AccelQP, QPSettings, check_convex_qp
from .errors import UnsupportedProblemError
from .model import Arm
from .problem import Problem, preset
from .result import Result

__all__ = ["solve", "solve_accel"]


def solve(problem: Problem, *, solver: str = "clarabel", verify_continuous: bool = True,
          qp_settings: QPSettings | None = None) -> Result:
    """Solve any supported problem; the method is chosen from its structure.

    A convex problem (acceleration control, energy objective, joint-space boundary
    conditions, affine constraints) is one QP. Nonconvex problems need the SCP engine.
    """
    try:
        check_convex_qp(problem)
    except UnsupportedProblemError as exc:
        raise UnsupportedProblemError(
            f"{exc}. Nonconvex problems are solved by the SCP engine, which this version does not have yet"
        ) from None
    return AccelQP(problem, qp_settings).solve(solver=solver, verify_continuous=verify_continuous)


def solve_accel(arm: Arm | None = None, *, solver: str = "clarabel", **changes: Any) -> Result:
    """The acceleration-controlled minimum-energy move (SPEC §3 row ``accel``).

    ``changes`` override :class:`~scp_arm.problem.Problem` fields (N, T, start, goal,
    constraints, ...).
    """
    return solve(preset("accel", arm, **changes), solver=solver)
