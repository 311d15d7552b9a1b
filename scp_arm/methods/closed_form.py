"""The acceleration QP's optimum in closed form when none of its inequalities binds: the
double integrator's minimum-energy move, O(N), exact to round-off at any N."""

from __future__ import annotations

import numpy as np

from ..problem.arm import Array
from ..problem.constraints import node_violations
from ..problem.definition import JointBC, Problem
from ..problem.transcription import double_integrator_rollout, end_state_map

__all__ = ["min_energy_closed_form"]


def min_energy_closed_form(problem: Problem) -> tuple[Array, Array] | None:
    """The acceleration QP's solution in closed form when none of its inequalities binds.

    Without inequalities the QP is min Σ‖u_k‖² subject to the end state, per joint two linear
    equations G u = r (v_N − v_0 = h Σu_k, θ_N − θ_0 − N h v_0 = h² Σ (N − k − ½) u_k): the
    minimum-norm solution u = Gᵀ(GGᵀ)⁻¹r. If it satisfies the problem's (convex) inequalities
    at the nodes it is the QP's unique optimum; otherwise None (solve the QP).
    """
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    n, h = problem.N, problem.h
    G = end_state_map(n, h)  # (2, N), the same for both joints
    th0, v0 = np.asarray(problem.start.theta), np.asarray(problem.start.dtheta)
    r = np.stack([np.asarray(problem.goal.dtheta) - v0, np.asarray(problem.goal.theta) - th0 - n * h * v0])
    u = G.T @ np.linalg.solve(G @ G.T, r)  # (N, 2)
    x = double_integrator_rollout(th0, v0, u, h)
    if max(node_violations(problem, x, u).values(), default=0.0) > 1e-12:
        return None
    x[-1] = problem.goal.state
    return x, u
