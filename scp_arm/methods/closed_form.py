"""The acceleration QP's optimum in closed form when none of its inequalities binds: the
double integrator's minimum-energy move, O(N), exact to round-off at any N — one move or many
on the same grid (one end-state map, many right-hand sides)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model.arm import Array
from ..problem.constraints import path_violations
from ..problem.definition import JointBC, Problem
from ..problem.transcription import end_state_map

__all__ = ["min_energy_closed_form", "min_energy_closed_forms"]


def min_energy_closed_form(problem: Problem) -> tuple[Array, Array] | None:
    """The acceleration QP's solution in closed form when none of its inequalities binds.

    Without inequalities the QP is min Σ‖u_k‖² subject to the end state, per joint two linear
    equations G u = r (v_N − v_0 = h Σu_k, θ_N − θ_0 − N h v_0 = h² Σ (N − k − ½) u_k): the
    minimum-norm solution u = Gᵀ(GGᵀ)⁻¹r. If it satisfies the problem's (convex) inequalities
    at the nodes it is the QP's unique optimum; otherwise None (solve the QP).
    """
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    return min_energy_closed_forms(problem, [(problem.start, problem.goal)])[0]


def min_energy_closed_forms(problem: Problem,
                            moves: Sequence[tuple[JointBC, JointBC]]) -> list[tuple[Array, Array] | None]:
    """:func:`min_energy_closed_form` for many (start, goal) pairs on ``problem``'s grid and
    constraints at once: (x ``(N+1, 4)``, u ``(N, 2)``) per move, None where an inequality binds."""
    n, h = problem.N, problem.h
    G = end_state_map(n, h)  # (2, N), the same for both joints and every move
    th0 = np.array([a.theta for a, _ in moves], dtype=float).reshape(-1, 2)  # (M, 2)
    v0 = np.array([a.dtheta for a, _ in moves], dtype=float).reshape(-1, 2)
    thf = np.array([b.theta for _, b in moves], dtype=float).reshape(-1, 2)
    vf = np.array([b.dtheta for _, b in moves], dtype=float).reshape(-1, 2)
    m = th0.shape[0]
    r = np.stack([vf - v0, thf - th0 - n * h * v0], axis=1)  # (M, 2 rows, 2 joints)
    coef = np.linalg.solve(G @ G.T, r.transpose(1, 0, 2).reshape(2, 2 * m))  # one factorisation, 2M columns
    u = (G.T @ coef).reshape(n, m, 2).transpose(1, 0, 2)  # (M, N, 2)
    v = np.concatenate([v0[:, None], v0[:, None] + h * np.cumsum(u, axis=1)], axis=1)
    th = np.concatenate([np.zeros((m, 1, 2)), np.cumsum(h * v[:, :-1] + 0.5 * h * h * u, axis=1)], axis=1)
    x = np.concatenate([th0[:, None] + th, v], axis=2)  # (M, N+1, 4)
    us = np.concatenate([u, u[:, -1:]], axis=1)  # the node pairing of node_violations
    worst = np.zeros(m)
    for viol in path_violations(problem, x, us).values():
        worst = np.maximum(worst, np.max(viol, axis=1))
    ends = np.concatenate([th0, v0], axis=1), np.concatenate([thf, vf], axis=1)
    worst = np.maximum(worst, np.max(np.abs(x[:, 0] - ends[0]), axis=1))
    worst = np.maximum(worst, np.max(np.abs(x[:, -1] - ends[1]), axis=1))
    out: list[tuple[Array, Array] | None] = []
    for i in range(m):
        if worst[i] > 1e-12:
            out.append(None)
            continue
        xi = x[i].copy()
        xi[-1] = ends[1][i]
        out.append((xi, u[i]))
    return out
