"""Initial guesses for the local solvers: the default guess and deterministic via-point guesses.

The default guess of a joint-space problem is the acceleration-controlled minimum-energy QP on
the same grid (same boundary conditions, θ2 and velocity bounds), in closed form when none of
its inequalities binds, with torques by inverse dynamics under torque control.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .constraints import node_violations
from .convex import AccelQP
from .errors import InvalidParameterError, UnsupportedProblemError
from .model import Array
from .problem import Constraints, ControlMode, JointBC, Objective, Problem
from .result import Status
from .time_optimal import time_lower_bound
from .transcription import double_integrator_rollout

__all__ = ["Guess", "guess_horizon", "initial_guess", "min_energy_closed_form", "starting_guesses"]


@dataclass(frozen=True)
class Guess:
    """An initial trajectory: x ``(N+1, 4)``, u ``(N, 2)``, and where it comes from."""

    name: str
    x: Array
    u: Array
    T: float  # the horizon the guess was built for [s] (free final time starts from it)
    how: str = ""


def guess_horizon(problem: Problem) -> float:
    """The horizon of the initial guess [s]: T, raised for free final time to 1.05 × the lower
    bound (a horizon at which the acceleration QP with the same limits is feasible)."""
    if problem.free_time:
        lb = time_lower_bound(problem)[0]
        if lb is not None:
            return max(problem.T, 1.05 * lb)
    return problem.T


def min_energy_closed_form(problem: Problem) -> tuple[Array, Array] | None:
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
    x = double_integrator_rollout(th0, v0, u, h)
    if max(node_violations(problem, x, u).values(), default=0.0) > 1e-12:
        return None
    x[-1] = problem.goal.state
    return x, u


def _accel_qp(relaxed: Problem) -> tuple[Array, Array]:
    res = AccelQP(relaxed).solve(verify_continuous=False)
    if res.status is not Status.OPTIMAL:  # without the acceleration and velocity limits
        relaxed = relaxed.replace(constraints=Constraints(theta2_margin=relaxed.constraints.theta2_margin))
        res = AccelQP(relaxed).solve(verify_continuous=False)
    if res.status is not Status.OPTIMAL:
        raise UnsupportedProblemError(f"no initial guess: the acceleration QP failed ({res.message})")
    return res.x, res.u


def initial_guess(problem: Problem) -> Guess:
    """The default guess ("direct") of a joint-space problem (see the module docstring)."""
    c = problem.constraints
    relaxed = problem.replace(
        control=ControlMode.ACCEL, objective=Objective.ENERGY, T=guess_horizon(problem),
        constraints=Constraints(theta2_margin=c.theta2_margin, vmax=c.vmax,
                                amax=c.amax if problem.control is ControlMode.ACCEL else None))
    closed = min_energy_closed_form(relaxed)
    x, u = closed if closed is not None else _accel_qp(relaxed)
    if problem.control is ControlMode.TORQUE:
        u = problem.arm.inverse_dynamics(x[:-1, :2], x[:-1, 2:], u)
        return Guess("direct", x, u, relaxed.T, "acceleration QP pushed through inverse dynamics")
    return Guess("direct", x, u, relaxed.T, "acceleration QP without the nonconvex constraints")


def _via(problem: Problem, name: str, via: tuple[float, float]) -> Guess | None:
    """Two default guesses of N/2 intervals joined at rest at ``via`` (None when a half is too
    short or the via point violates a bound)."""
    half = problem.N // 2
    if half < 2 or problem.N - half < 2:
        return None
    try:
        first = problem.replace(goal=JointBC(via, label="via"), N=half, T=problem.T * half / problem.N)
        second = problem.replace(start=JointBC(via, label="via"), N=problem.N - half,
                                 T=problem.T * (problem.N - half) / problem.N)
        g1, g2 = initial_guess(first), initial_guess(second)
    except (InvalidParameterError, UnsupportedProblemError):
        return None
    return Guess(name, np.vstack([g1.x, g2.x[1:]]), np.vstack([g1.u, g2.u]), problem.T,
                 f"two acceleration QPs joined at rest at θ = ({via[0]:.4g}, {via[1]:.4g}) at T/2")


def starting_guesses(problem: Problem, limit: int = 3) -> list[Guess]:
    """Up to ``limit`` deterministic initial guesses for one joint-space problem, the default first:

    1. "direct": :func:`initial_guess`;
    2. "folded": through a via point at T/2 with the forearm folded 0.3 rad short of the θ2
       limit on the side of the end states' mean θ2;
    3. "raised": through a via point at T/2 with the upper arm 0.6 rad above the mean θ1.
    """
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    mean = 0.5 * (np.array(problem.start.theta) + np.array(problem.goal.theta))
    margin = problem.constraints.theta2_margin if problem.constraints.theta2_margin is not None else 0.0
    fold = math.copysign(math.pi - margin - 0.3, mean[1] if mean[1] != 0 else 1.0)
    out = [initial_guess(problem)]
    for name, via in (("folded", (float(mean[0]), fold)), ("raised", (float(mean[0]) + 0.6, float(mean[1])))):
        if len(out) >= limit:
            break
        g = _via(problem, name, via)
        if g is not None:
            out.append(g)
    return out
