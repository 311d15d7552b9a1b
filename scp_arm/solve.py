"""Solve functions: build, solve, wrap. Every one returns a :class:`~scp_arm.result.Result`.

The method follows from the problem's structure: a convex problem is one QP
(:class:`~scp_arm.convex.AccelQP`); anything with a nonconvex part goes through the one
SCP engine (:func:`~scp_arm.scp.solve_scp`), started from the acceleration QP's solution
for the same boundary conditions pushed through inverse dynamics.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from .constraints import node_violations
from .convex import AccelQP, QPSettings
from .errors import InvalidParameterError, UnsupportedProblemError
from .model import Arm, Array
from .nlp import build_nlp
from .problem import Constraints, ControlMode, JointBC, Objective, Problem, preset
from .result import VIOLATION_TOL, Result, Status
from .scp import SCPSettings, solve_scp
from .verify import finalize, verify

__all__ = ["initial_guess", "relaxation_optimum", "solve", "solve_accel", "solve_torque"]

_STATUS = {"optimal": Status.OPTIMAL, "max_iterations": Status.MAX_ITERATIONS, "solver_error": Status.SOLVER_ERROR}


def initial_guess(problem: Problem) -> tuple[Array, Array, str]:
    """(x ``(N+1, 4)``, u ``(N, 2)``, description): the acceleration-controlled minimum-energy
    QP for the same grid, boundary conditions, θ2 and velocity bounds; torques by inverse dynamics."""
    c = problem.constraints
    relaxed = problem.replace(
        control=ControlMode.ACCEL, objective=Objective.ENERGY, T=_guess_horizon(problem),
        constraints=Constraints(theta2_margin=c.theta2_margin, vmax=c.vmax,
                                amax=c.amax if problem.control is ControlMode.ACCEL else None))
    closed = _min_energy_unconstrained(relaxed)
    if closed is not None:
        x, u = closed
    else:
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


def _double_integrator(theta0: Array, v0: Array, u: Array, h: float) -> Array:
    """Exact ZOH rollout of θ̈ = u from (θ0, v0): x ``(N+1, 4)`` for u ``(N, 2)``."""
    v = np.concatenate([np.asarray(v0, dtype=float)[None], np.asarray(v0) + h * np.cumsum(u, axis=0)])
    th = np.concatenate([np.zeros((1, 2)), np.cumsum(h * v[:-1] + 0.5 * h * h * u, axis=0)])
    return np.concatenate([np.asarray(theta0, dtype=float) + th, v], axis=1)


def _min_energy_unconstrained(problem: Problem) -> tuple[Array, Array] | None:
    """The acceleration QP's solution in closed form when none of its inequalities binds.

    Without inequalities the QP is min Σ‖u_k‖² subject to the end state, per joint two linear
    equations G u = r (v_N − v_0 = h Σu_k, θ_N − θ_0 − N h v_0 = h² Σ (N − k − ½) u_k): the
    minimum-norm solution u = Gᵀ(GGᵀ)⁻¹r. If it satisfies the problem's (convex) inequalities
    at the nodes it is the QP's unique optimum; otherwise None (solve the QP).
    """
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    n, h = problem.N, problem.h
    k = np.arange(n)
    G = np.stack([np.full(n, h), h * h * (n - k - 0.5)])  # (2, N), the same for both joints
    th0, v0 = np.asarray(problem.start.theta), np.asarray(problem.start.dtheta)
    r = np.stack([np.asarray(problem.goal.dtheta) - v0, np.asarray(problem.goal.theta) - th0 - n * h * v0])
    u = G.T @ np.linalg.solve(G @ G.T, r)  # (N, 2)
    x = _double_integrator(th0, v0, u, h)
    if max(node_violations(problem, x, u).values(), default=0.0) > 1e-12:
        return None
    x[-1] = problem.goal.state
    return x, u


def time_lower_bound(problem: Problem) -> tuple[float | None, str]:
    """A lower bound on the final time of a time-optimal problem, and its justification.

    Under acceleration control with |θ̈_i| ≤ a_i, rest to rest over Δθ_i, joint i alone needs
    T ≥ 2√(|Δθ_i|/a_i) (bang-bang is time-optimal for a double integrator; the ZOH controls of
    the transcription are a subset of the measurable ones), so T* ≥ max_i of that. It ignores
    every other constraint (ground, θ2 limits): the bound of the convex relaxation. With
    nonzero end velocities or without acceleration limits no bound is claimed.
    """
    c = problem.constraints
    if not (isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)):
        return None, "pose boundary conditions: compile them to joint space first"
    if c.amax is None:
        return None, ("no acceleration limit: torque limits alone give no closed-form bound here "
                      "(the reachable accelerations depend on the velocities through c(θ, θ̇))")
    if any(problem.start.dtheta) or any(problem.goal.dtheta):
        return None, "nonzero boundary velocities: the rest-to-rest bang-bang bound does not apply"
    delta = np.abs(np.subtract(problem.goal.theta, problem.start.theta))
    lb = float(np.max(2.0 * np.sqrt(delta / np.asarray(c.amax))))
    return lb, ("per-joint bang-bang: T ≥ max_i 2√(|Δθ_i|/amax_i), the relaxation without the "
                "nonconvex constraints" + (" and without the torque limits" if c.tau_max is not None else ""))


def relaxation_optimum(problem: Problem) -> tuple[Array, Array, float] | None:
    """The optimum of the convex relaxation of a time-optimal problem, when the grid attains it.

    Under acceleration control, rest to rest, the relaxation without the nonconvex constraints
    has the optimal value T_lb of :func:`time_lower_bound`; on an even grid it is attained by
    every joint bang-bang with its own acceleration 4Δθ_i/T_lb², switching at node N/2 (the
    binding joint at its limit). Returns (x ``(N+1, 4)``, u ``(N, 2)``, T_lb), or None when there
    is no bound or N is odd. Whether it satisfies the problem's other constraints is not checked
    here: if it does, it is a global optimum of the problem (a feasible point at a lower bound).
    """
    lb = time_lower_bound(problem)[0]
    if lb is None or problem.control is not ControlMode.ACCEL or problem.N % 2:
        return None
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    n, h = problem.N, lb / problem.N
    delta = np.subtract(problem.goal.theta, problem.start.theta)
    a = 4.0 * delta / (lb * lb)  # (2,), |a_i| ≤ amax_i with equality for the binding joint
    u = np.where(np.arange(n)[:, None] < n // 2, a, -a)
    x = _double_integrator(np.asarray(problem.start.theta), np.zeros(2), u, h)
    x[-1] = problem.goal.state  # equal to it up to rounding; the verification measures the defect
    return x, u, lb


def solve(problem: Problem, *, solver: str = "clarabel", verify_continuous: bool = True,
          qp_settings: QPSettings | None = None, scp_settings: SCPSettings | None = None,
          guess: tuple[Array, Array] | None = None, log: Callable[[str], None] | None = None) -> Result:
    """Solve any supported problem; the method is chosen from its structure.

    ``guess`` (x ``(N+1, 4)``, u ``(N, 2)``) replaces the default initial guess of SCP;
    ``log`` receives one line per SCP iteration when ``scp_settings.verbose`` is set.
    """
    if not problem.joint_space:
        from .poses import solve_pose

        # every branch × guess verified on the nodes; the continuous figures only for the answer
        res = solve_pose(problem, lambda sub, g: solve(
            sub, solver=solver, verify_continuous=False, qp_settings=qp_settings,
            scp_settings=scp_settings, guess=g, log=log),
            multistart=scp_settings.multistart if scp_settings is not None else True)
        if verify_continuous and res.status is Status.OPTIMAL:
            res = replace(res, verification=verify(problem, res.x, res.u, res.T, continuous=True))
        return res
    if not problem.nonconvex_parts():
        return AccelQP(problem, qp_settings).solve(solver=solver, verify_continuous=verify_continuous)
    return _solve_scp(problem, verify_continuous=verify_continuous, settings=scp_settings, guess=guess, log=log)


def _guess_horizon(problem: Problem) -> float:
    """The horizon of the initial guess: T, raised for free final time to 1.05 × the lower bound
    (a horizon at which the acceleration QP with the same limits is feasible)."""
    if problem.objective is Objective.TIME:
        lb = time_lower_bound(problem)[0]
        if lb is not None:
            return max(problem.T, 1.05 * lb)
    return problem.T


def _solve_scp(problem: Problem, *, verify_continuous: bool, settings: SCPSettings | None,
               guess: tuple[Array, Array] | None, log: Callable[[str], None] | None) -> Result:
    t0 = time.perf_counter()
    if problem.objective is Objective.TIME and (settings is None or settings.relaxation_first):
        # a certificate does not depend on a guess: checked first even when the caller gives one
        shortcut = _certified_by_relaxation(problem, t0, verify_continuous)
        if shortcut is not None:
            return shortcut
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
    free_time = problem.objective is Objective.TIME
    p0 = None
    if free_time:  # a caller's guess comes with its own horizon: problem.T
        p0 = np.array([(problem.T if guess is not None else _guess_horizon(problem)) / problem.N])
    out = solve_scp(nlp, x0, u0, p0, settings=settings, log=log)
    elapsed = time.perf_counter() - t0
    T = float(out.p[0]) * problem.N if free_time else problem.T
    extra: dict[str, Any] = {
        "method": "scp",
        "initial_guess": how,
        "timings_s": {"initial_guess": t_guess, **out.timings},
        "penalty": out.penalty,
        "nonconvex_parts": problem.nonconvex_parts(),
    }
    if free_time:
        lb, why = time_lower_bound(problem)
        gap = None if lb is None else T - lb
        extra["certificate"] = {
            "lower_bound_s": lb, "gap_s": gap, "justification": why,
            "globally_optimal": bool(gap is not None and out.status == "optimal" and gap <= 1e-9 * max(T, 1.0)),
        }
    return finalize(problem, status=_STATUS[out.status], message=out.message, x=out.x, u=out.u, T=T,
                    solver="scp+clarabel", iterations=out.iterations, solve_time_s=elapsed,
                    history=tuple(out.history), extra=extra, verify_continuous=verify_continuous)


def _certified_by_relaxation(problem: Problem, t0: float, verify_continuous: bool) -> Result | None:
    """The relaxation's optimum as the answer, when it satisfies every constraint of the problem
    at the nodes (then no SCP is needed: it is feasible and attains a lower bound)."""
    cand = relaxation_optimum(problem)
    if cand is None:
        return None
    x, u, lb = cand
    if max(node_violations(problem, x, u).values(), default=0.0) > VIOLATION_TOL:
        return None
    why = time_lower_bound(problem)[1]
    extra: dict[str, Any] = {
        "method": "convex relaxation (bang-bang at the lower bound), feasible for every constraint",
        "timings_s": {"total": time.perf_counter() - t0},
        "nonconvex_parts": problem.nonconvex_parts(),
        "certificate": {"lower_bound_s": lb, "gap_s": 0.0, "justification": why, "globally_optimal": True},
    }
    return finalize(problem, status=Status.OPTIMAL,
                    message=("globally optimal: the relaxation's optimum (every joint bang-bang, switching at "
                             "T/2) satisfies the nonconvex constraints at every node, so the lower bound is attained"),
                    x=x, u=u, T=lb, solver="relaxation", iterations=0, solve_time_s=time.perf_counter() - t0,
                    extra=extra, verify_continuous=verify_continuous)


def solve_accel(arm: Arm | None = None, *, solver: str = "clarabel", **changes: Any) -> Result:
    """The acceleration-controlled minimum-energy move (SPEC §3 row ``accel``): one convex QP.

    ``changes`` override :class:`~scp_arm.problem.Problem` fields (N, T, start, goal, constraints, ...).
    """
    return solve(preset("accel", arm, **changes), solver=solver)


def solve_time(arm: Arm | None = None, *, scp_settings: SCPSettings | None = None, **changes: Any) -> Result:
    """The time-optimal move (SPEC §3 row ``time``): free final time by SCP on (h, x, u); the
    result carries ``extra["certificate"]`` with the lower bound and the gap."""
    return solve(preset("time", arm, **changes), scp_settings=scp_settings)


def solve_ee_pose(arm: Arm | None = None, *, scp_settings: SCPSettings | None = None, **changes: Any) -> Result:
    """The end-effector pose problem (SPEC §3 row ``ee-pose``): IK compiles the poses into joint
    boundary conditions; infeasible (with the reason) when a pose admits none, else the best
    IK combination, every combination reported in ``extra["branches"]``."""
    return solve(preset("ee-pose", arm, **changes), scp_settings=scp_settings)


def solve_torque(arm: Arm | None = None, *, scp_settings: SCPSettings | None = None, **changes: Any) -> Result:
    """The torque-controlled minimum-energy move (SPEC §3 row ``torque``): SCP on RK4 multiple shooting."""
    return solve(preset("torque", arm, **changes), scp_settings=scp_settings)
