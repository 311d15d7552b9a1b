"""Free final time under acceleration limits: the lower bound of the convex relaxation, its
optimum on the grid, and the certificate attached to every time-optimal result.

Under acceleration control with |θ̈_i| ≤ a_i, rest to rest over Δθ_i, joint i alone needs
T ≥ 2√(|Δθ_i|/a_i) (bang-bang is time-optimal for a double integrator; the ZOH controls of the
transcription are a subset of the measurable ones), so T* ≥ max_i of that: the bound of the
relaxation without the nonconvex constraints (ground, torque limits) and without the θ2 limits.
"""

from __future__ import annotations

import time

import numpy as np

from ..problem.constraints import node_violations
from ..problem.definition import ControlMode, JointBC, Problem, bang_bang_time
from ..problem.transcription import double_integrator_rollout
from ..results.finalize import finalize
from ..results.result import VIOLATION_TOL, Certificate, Result, Status

__all__ = ["certificate", "certified_by_relaxation", "relaxation_optimum", "time_lower_bound"]


def time_lower_bound(problem: Problem) -> tuple[float | None, str]:
    """A lower bound [s] on the final time of a time-optimal problem, and its justification
    (None when no bound is claimed: pose boundary conditions, no acceleration limit, or nonzero
    boundary velocities)."""
    c = problem.constraints
    if not (isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)):
        return None, "pose boundary conditions: compile them to joint space first"
    if c.amax is None:
        return None, ("no acceleration limit: torque limits alone give no closed-form bound here "
                      "(the reachable accelerations depend on the velocities through c(θ, θ̇))")
    if any(problem.start.dtheta) or any(problem.goal.dtheta):
        return None, "nonzero boundary velocities: the rest-to-rest bang-bang bound does not apply"
    why = "per-joint bang-bang: T ≥ max_i 2√(|Δθ_i|/amax_i), the relaxation without the nonconvex constraints"
    return bang_bang_time(problem.start, problem.goal, c.amax), why + (
        " and without the torque limits" if c.tau_max is not None else "")


def certificate(problem: Problem, T: float, status: Status) -> Certificate:
    """The lower bound, the gap of T [s] to it, and whether that proves global optimality."""
    lb, why = time_lower_bound(problem)
    gap = None if lb is None else T - lb
    proved = bool(gap is not None and status is Status.OPTIMAL and gap <= 1e-9 * max(T, 1.0))
    return Certificate(lb, gap, why, proved)


def relaxation_optimum(problem: Problem) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The relaxation's optimum on the grid, when the grid attains it: (x ``(N+1, 4)``,
    u ``(N, 2)``, T_lb) with every joint bang-bang at its own acceleration 4Δθ_i/T_lb²,
    switching at node N/2 (the binding joint at its limit). None without a bound, under torque
    control, or for odd N. Whether it satisfies the other constraints is not checked here."""
    lb = time_lower_bound(problem)[0]
    if lb is None or problem.control is not ControlMode.ACCEL or problem.N % 2:
        return None
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    n, h = problem.N, lb / problem.N
    delta = np.subtract(problem.goal.theta, problem.start.theta)
    a = 4.0 * delta / (lb * lb)  # (2,), |a_i| ≤ amax_i with equality for the binding joint
    u = np.where(np.arange(n)[:, None] < n // 2, a, -a)
    x = double_integrator_rollout(problem.start.theta, np.zeros(2), u, h)
    x[-1] = problem.goal.state  # equal to it up to rounding; the verification measures the defect
    return x, u, lb


def certified_by_relaxation(problem: Problem, verify_continuous: bool = True) -> Result | None:
    """The relaxation's optimum as the answer when it satisfies every constraint at the nodes:
    a feasible point at a lower bound is a global optimum, found without any convex solve."""
    t0 = time.perf_counter()
    cand = relaxation_optimum(problem)
    if cand is None:
        return None
    x, u, lb = cand
    if max(node_violations(problem, x, u).values(), default=0.0) > VIOLATION_TOL:
        return None
    return finalize(
        problem, status=Status.OPTIMAL,
        message=("globally optimal: the relaxation's optimum (every joint bang-bang, switching at T/2) "
                 "satisfies the nonconvex constraints at every node, so the lower bound is attained"),
        x=x, u=u, T=lb, solver="relaxation", iterations=0, solve_time_s=time.perf_counter() - t0,
        method="convex relaxation (bang-bang at the lower bound), feasible for every constraint",
        optimality="global (certified: the relaxation's optimum is feasible)",
        timings={"total": time.perf_counter() - t0},
        certificate=certificate(problem, lb, Status.OPTIMAL), verify_continuous=verify_continuous)
