"""``solve(problem)``: the method follows from the problem's structure; nothing else happens here.

* pose boundary conditions → the family of joint problems their IK branches allow (:mod:`.poses`);
* a convex problem (acceleration control, energy, convex bounds) → one QP (:mod:`.convex`);
* free final time whose convex relaxation's optimum is feasible → that optimum, certified
  global (:mod:`.time_optimal`);
* anything else nonconvex → the SCP engine from one or more starts (:mod:`.search`, :mod:`.local`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from .convex import AccelQP, QPSettings
from .errors import InvalidParameterError
from .guesses import Guess
from .local import solve_local
from .model import Arm, Array
from .poses import solve_pose
from .presets import preset
from .problem import Problem
from .result import Result, Status
from .scp import SCPSettings
from .search import best_of_starts, start_record
from .time_optimal import certified_by_relaxation
from .verify import verify

__all__ = ["POSE_STARTS", "solve", "solve_accel", "solve_ee_pose", "solve_time", "solve_torque"]

#: starts per IK combination of a pose problem unless ``starts`` says otherwise
POSE_STARTS = 3


def solve(problem: Problem, *, starts: int | None = None, relaxation_first: bool = True,
          solver: str = "clarabel", verify_continuous: bool = True, qp_settings: QPSettings | None = None,
          scp_settings: SCPSettings | None = None, guess: tuple[Array, Array] | None = None,
          log: Callable[[str], None] | None = None) -> Result:
    """Solve any supported problem; returns a :class:`~scp_arm.result.Result` whose ``status`` is
    OPTIMAL (verified: defect and node violation ≤ 1e-8), INFEASIBLE (with a proof: the QP's
    infeasibility or the IK compilation), MAX_ITERATIONS or SOLVER_ERROR (reason in ``message``).

    ``starts``: initial guesses per nonconvex joint problem (default 1; 3 per IK combination of
    a pose problem); 1 is one local solve from the default guess. ``relaxation_first``: for free
    final time, return the relaxation's optimum when it is feasible. ``guess`` (x ``(N+1, 4)``,
    u ``(N, 2)``) replaces the default guess of a joint-space problem. ``log`` receives one line
    per SCP iteration when ``scp_settings.verbose`` is set. Raises
    :class:`~scp_arm.errors.InvalidParameterError` for bad arguments.
    """
    if starts is not None and (isinstance(starts, bool) or not isinstance(starts, int) or starts < 1):
        raise InvalidParameterError("starts", starts, "must be an integer >= 1")
    per_problem = starts or (1 if problem.joint_space else POSE_STARTS)

    def joint(sub: Problem, continuous: bool) -> Result:
        return _solve_joint(sub, starts=per_problem, relaxation_first=relaxation_first, solver=solver,
                            verify_continuous=continuous, qp_settings=qp_settings, scp_settings=scp_settings,
                            guess=guess, log=log)

    if problem.joint_space:
        return joint(problem, verify_continuous)
    if guess is not None:
        raise InvalidParameterError("guess", "given", "applies to joint-space problems only")
    # every branch × start verified on the nodes; the continuous figures only for the answer
    res = solve_pose(problem, lambda sub: joint(sub, False))
    if verify_continuous and res.status is Status.OPTIMAL:
        res = replace(res, verification=verify(problem, res.x, res.u, res.T, continuous=True))
    return res


def _solve_joint(problem: Problem, *, starts: int, relaxation_first: bool, solver: str, verify_continuous: bool,
                 qp_settings: QPSettings | None, scp_settings: SCPSettings | None,
                 guess: tuple[Array, Array] | None, log: Callable[[str], None] | None) -> Result:
    if not problem.nonconvex_parts():  # one QP: its optimum is global
        r = AccelQP(problem, qp_settings).solve(solver=solver, verify_continuous=verify_continuous)
        return replace(r, starts=(start_record("qp", r),))
    if problem.free_time and relaxation_first:  # a certificate does not depend on a guess
        certified = certified_by_relaxation(problem, verify_continuous)
        if certified is not None:
            return certified

    def local(sub: Problem, g: Guess | None) -> Result:
        return solve_local(sub, g, settings=scp_settings, verify_continuous=verify_continuous, log=log)

    if guess is not None:
        return local(problem, _given(problem, guess))
    return best_of_starts(problem, local, starts)


def _given(problem: Problem, guess: tuple[Array, Array]) -> Guess:
    x, u = (np.asarray(a, dtype=float) for a in guess)
    if x.shape != (problem.N + 1, 4) or u.shape != (problem.N, 2):
        raise InvalidParameterError("guess", f"shapes {x.shape}, {u.shape}",
                                    f"must be ({problem.N + 1}, 4) and ({problem.N}, 2)")
    return Guess("given", x, u, problem.T, "given by the caller")


def solve_accel(arm: Arm | None = None, *, solver: str = "clarabel", **changes: Any) -> Result:
    """The acceleration-controlled minimum-energy move (preset ``accel``): one convex QP.

    ``changes`` override :class:`~scp_arm.problem.Problem` fields (N, T, start, goal, constraints, ...).
    """
    return solve(preset("accel", arm, **changes), solver=solver)


def solve_time(arm: Arm | None = None, *, scp_settings: SCPSettings | None = None, **changes: Any) -> Result:
    """The time-optimal move (preset ``time``): the relaxation's certified optimum when feasible,
    else SCP on (h, x, u); the result carries ``certificate`` (lower bound and gap)."""
    return solve(preset("time", arm, **changes), scp_settings=scp_settings)


def solve_ee_pose(arm: Arm | None = None, *, scp_settings: SCPSettings | None = None, **changes: Any) -> Result:
    """The end-effector pose problem (preset ``ee-pose``): IK compiles the poses into joint
    boundary conditions; INFEASIBLE with the proof (``infeasibility``) when a pose admits none,
    else the best IK combination, every combination in ``branches``."""
    return solve(preset("ee-pose", arm, **changes), scp_settings=scp_settings)


def solve_torque(arm: Arm | None = None, *, scp_settings: SCPSettings | None = None, **changes: Any) -> Result:
    """The torque-controlled minimum-energy move (preset ``torque``): SCP on RK4 multiple shooting."""
    return solve(preset("torque", arm, **changes), scp_settings=scp_settings)
