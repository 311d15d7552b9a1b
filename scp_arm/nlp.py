"""Transcribe a :class:`~scp_arm.problem.Problem` into the engine's :class:`~scp_arm.scp.NLP`.

This is the only place that knows both the arm and the engine: dynamics from the
transcription (exact ZOH or RK4 with exact Jacobians), bounds from the convex
constraints, and the nonconvex constraints (ground, mixed limits) with their Jacobians.
"""

from __future__ import annotations

import numpy as np

from .errors import UnsupportedProblemError
from .model import Array
from .problem import ControlMode, JointBC, Objective, Problem
from .scp import NLP

__all__ = ["build_nlp"]


def _control_scale(problem: Problem) -> Array:
    """Characteristic control size: 1 rad/s² under acceleration control; under torque
    control the gravity torques at the boundary conditions (at least 1 N·m)."""
    if problem.control is ControlMode.ACCEL:
        return np.ones(2)
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    arm = problem.arm
    hold = np.maximum(np.abs(arm.gravity(problem.start.theta)), np.abs(arm.gravity(problem.goal.theta)))
    return np.maximum(hold, 1.0)


def build_nlp(problem: Problem) -> NLP:
    """The multiple-shooting NLP of a joint-space problem with a fixed horizon."""
    if not problem.joint_space:
        raise UnsupportedProblemError("build_nlp needs joint-space boundary conditions (compile poses by IK first)")
    if problem.objective is not Objective.ENERGY:
        raise UnsupportedProblemError("the free-final-time transcription is not available in this version")
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    N, c, arm = problem.N, problem.constraints, problem.arm
    step = problem.step()
    empty_p = np.zeros((N, 4, 0))

    def dynamics(x: Array, u: Array, _p: Array) -> tuple[Array, Array, Array, Array]:
        F, A, B = step.jacobians(x, u)
        return F, A, B, empty_p

    x_lo = np.full((N + 1, 4), -np.inf)
    x_hi = np.full((N + 1, 4), np.inf)
    if c.theta2_bounds is not None:
        x_lo[:, 1], x_hi[:, 1] = c.theta2_bounds
    if c.vmax is not None:
        x_hi[:, 2:] = np.asarray(c.vmax)
        x_lo[:, 2:] = -np.asarray(c.vmax)
    u_lo = np.full((N, 2), -np.inf)
    u_hi = np.full((N, 2), np.inf)
    direct_limit = c.amax if problem.control is ControlMode.ACCEL else c.tau_max
    if direct_limit is not None:
        u_hi[:] = np.asarray(direct_limit)
        u_lo[:] = -np.asarray(direct_limit)
    mixed = c.tau_max if problem.control is ControlMode.ACCEL else c.amax
    if mixed is not None:
        raise UnsupportedProblemError("limits on the non-control quantity (τ under accel, θ̈ under torque) "
                                      "are not available in this version")
    nlp = NLP(
        N=N, nx=4, nu=2, n_p=0, dynamics=dynamics,
        x0=problem.start.state, xN=problem.goal.state, x_lo=x_lo, x_hi=x_hi, u_lo=u_lo, u_hi=u_hi,
        p_lo=np.zeros(0), p_hi=np.zeros(0),
        cost_hess_u=np.full((N, 2), 2.0 / N), cost_lin_p=np.zeros(0),
        x_scale=np.array([0.5, 0.5, 1.0, 1.0]), u_scale=_control_scale(problem),
    )
    if c.ground:
        margin = c.ground_margin

        def ground(x: Array) -> tuple[Array, Array]:
            th = x[:, :2]
            g = np.stack([margin - arm.elbow_position(th)[:, 1], margin - arm.ee_position(th)[:, 1]], axis=1)
            jac = np.zeros((x.shape[0], 2, 4))
            jac[:, 0, :2] = -arm.elbow_jacobian(th)[:, 1, :]
            jac[:, 1, :2] = -arm.ee_jacobian(th)[:, 1, :]
            return g, jac

        nlp.state_ineq, nlp.n_state_ineq = ground, 2
    return nlp
