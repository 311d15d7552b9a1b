"""Transcribe a :class:`~scp_arm.problem.Problem` into the engine's :class:`~scp_arm.scp.NLP`.

This is the only place that knows both the arm and the engine: dynamics from the
transcription (exact ZOH or RK4 with exact Jacobians and second derivatives), the interval length h as a
variable for free final time, bounds from the convex constraints, and the nonconvex
constraints (ground; torque limits under acceleration control; acceleration limits under
torque control) with their analytic Jacobians.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .errors import UnsupportedProblemError
from .model import Array
from .problem import ControlMode, JointBC, Problem
from .scp import NLP
from .transcription import RK4, LinearStep

__all__ = ["H_BOUNDS", "build_nlp"]

#: bounds of the interval length h relative to T/N of the problem (free final time)
H_BOUNDS = (1e-3, 1e2)


def _control_scale(problem: Problem) -> Array:
    """Characteristic control size: 1 rad/s² under acceleration control; under torque
    control the gravity torques at the boundary conditions (at least 1 N·m)."""
    if problem.control is ControlMode.ACCEL:
        return np.ones(2) if problem.constraints.amax is None else np.asarray(problem.constraints.amax)
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    arm = problem.arm
    hold = np.maximum(np.abs(arm.gravity(problem.start.theta)), np.abs(arm.gravity(problem.goal.theta)))
    return np.maximum(hold, 1.0)


def _dynamics(problem: Problem) -> Callable[[Array, Array, Array], tuple[Array, Array, Array, Array]]:
    """F(x, u, p) with ∂F/∂x, ∂F/∂u, ∂F/∂p; p = (h,) for free final time, else empty."""
    model, N = problem.model, problem.N
    fixed_step = problem.step()
    empty_p = np.zeros((N, 4, 0))

    def dynamics(x: Array, u: Array, p: Array) -> tuple[Array, Array, Array, Array]:
        if not problem.free_time:
            F, A, B = fixed_step.jacobians(x, u)
            return F, A, B, empty_p
        h = float(p[0])
        if problem.control is ControlMode.ACCEL:
            step = LinearStep.of(model, h)
            F, A, B = step.jacobians(x, u)
            return F, A, B, step.dh(model, x, u)[:, :, None]
        F, A, B, Fh = RK4(model, h, problem.substeps).jacobians_h(x, u)
        return F, A, B, Fh[:, :, None]

    return dynamics


def _dynamics_hessian(problem: Problem) -> Callable[[Array, Array, Array, Array], Array]:
    """∇²_{(x, u)}(w_kᵀF) per interval, exact: the RK4 map's (:meth:`~scp_arm.transcription.RK4.hessian`),
    zero under acceleration control (the ZOH map is linear in (x, u) for a given h)."""
    if problem.control is ControlMode.ACCEL:
        return lambda x, u, p, w: np.zeros((x.shape[0], 6, 6))
    if not problem.free_time:
        return lambda x, u, p, w: RK4(problem.model, problem.h, problem.substeps).hessian(x, u, w)
    return lambda x, u, p, w: RK4(problem.model, float(p[0]), problem.substeps).hessian(x, u, w)


def _bounds(problem: Problem) -> tuple[Array, Array, Array, Array, Array, Array]:
    """(x_lo, x_hi ``(N+1, 4)``, u_lo, u_hi ``(N, 2)``, p_lo, p_hi): θ2, |θ̇|, direct control limits, h."""
    N, c = problem.N, problem.constraints
    x_lo, x_hi = np.full((N + 1, 4), -np.inf), np.full((N + 1, 4), np.inf)
    if c.theta2_bounds is not None:
        x_lo[:, 1], x_hi[:, 1] = c.theta2_bounds
    if c.vmax is not None:
        x_hi[:, 2:], x_lo[:, 2:] = np.asarray(c.vmax), -np.asarray(c.vmax)
    u_lo, u_hi = np.full((N, 2), -np.inf), np.full((N, 2), np.inf)
    direct_limit = c.amax if problem.control is ControlMode.ACCEL else c.tau_max
    if direct_limit is not None:
        u_hi[:], u_lo[:] = np.asarray(direct_limit), -np.asarray(direct_limit)
    if problem.free_time:
        p_lo, p_hi = np.array([H_BOUNDS[0] * problem.h]), np.array([H_BOUNDS[1] * problem.h])
    else:
        p_lo = p_hi = np.zeros(0)
    return x_lo, x_hi, u_lo, u_hi, p_lo, p_hi


def _ground(problem: Problem) -> Callable[[Array], tuple[Array, Array]]:
    arm, margin = problem.arm, problem.constraints.ground_margin

    def ground(x: Array) -> tuple[Array, Array]:
        """g = margin − (y_elbow, y_ee) ≤ 0 at every node, with ∂g/∂x."""
        th = x[:, :2]
        g = np.stack([margin - arm.elbow_position(th)[:, 1], margin - arm.ee_position(th)[:, 1]], axis=1)
        jac = np.zeros((x.shape[0], 2, 4))
        jac[:, 0, :2] = -arm.elbow_jacobian(th)[:, 1, :]
        jac[:, 1, :2] = -arm.ee_jacobian(th)[:, 1, :]
        return g, jac

    return ground


def _mixed_limits(problem: Problem, mixed: tuple[float, float]) -> Callable[[Array, Array], tuple[Array, Array, Array]]:
    arm, limit = problem.arm, np.asarray(mixed)
    torque_model = problem.replace(control=ControlMode.TORQUE).model

    def mixed_limits(x: Array, u: Array) -> tuple[Array, Array, Array]:
        """c = (q − limit, −q − limit) ≤ 0 per interval for q = τ (accel control) or θ̈
        (torque control), with ∂c/∂x and ∂c/∂u. Inverse dynamics by the implicit function
        theorem: θ̈(x, τ(x, a)) = a ⇒ ∂τ/∂x = −M ∂θ̈/∂x, ∂τ/∂a = M."""
        if problem.control is ControlMode.ACCEL:
            tau = arm.inverse_dynamics(x[:, :2], x[:, 2:], u)
            fx, _ = torque_model.jacobians(x, tau)
            m = arm.mass_matrix(x[:, :2])
            q, qx, qu = tau, -m @ fx[:, 2:, :], m
        else:
            q = arm.joint_acceleration(x, u)
            fx, fu = torque_model.jacobians(x, u)
            qx, qu = fx[:, 2:, :], fu[:, 2:, :]
        vals = np.concatenate([q - limit, -q - limit], axis=1)
        return vals, np.concatenate([qx, -qx], axis=1), np.concatenate([qu, -qu], axis=1)

    return mixed_limits


def build_nlp(problem: Problem) -> NLP:
    """The multiple-shooting NLP of a joint-space problem (fixed or free final time)."""
    if not problem.joint_space:
        raise UnsupportedProblemError("build_nlp needs joint-space boundary conditions (compile poses by IK first)")
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    N, c, free_time = problem.N, problem.constraints, problem.free_time
    if free_time:
        cost_hess_u, cost_lin_p = np.zeros((N, 2)), np.array([float(N)])  # J = T = N h
    else:
        cost_hess_u, cost_lin_p = np.full((N, 2), 2.0 / N), np.zeros(0)
    x_lo, x_hi, u_lo, u_hi, p_lo, p_hi = _bounds(problem)
    nlp = NLP(
        N=N, nx=4, nu=2, n_p=1 if free_time else 0, dynamics=_dynamics(problem),
        dynamics_hessian=_dynamics_hessian(problem),
        x0=problem.start.state, xN=problem.goal.state, x_lo=x_lo, x_hi=x_hi, u_lo=u_lo, u_hi=u_hi,
        p_lo=p_lo, p_hi=p_hi, cost_hess_u=cost_hess_u, cost_lin_p=cost_lin_p,
        x_scale=np.array([0.5, 0.5, 1.0, 1.0]), u_scale=_control_scale(problem),
        p_scale=np.array([problem.h]) if free_time else None,
    )
    if c.ground:
        nlp.state_ineq, nlp.n_state_ineq = _ground(problem), 2
    mixed = c.tau_max if problem.control is ControlMode.ACCEL else c.amax
    if mixed is not None:
        nlp.stage_ineq, nlp.n_stage_ineq = _mixed_limits(problem, mixed), 4
    return nlp
