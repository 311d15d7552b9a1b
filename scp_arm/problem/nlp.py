"""Transcribe a :class:`~scp_arm.problem.definition.Problem` into the engine's :class:`~scp_arm.scp.NLP`.

This is the only place that knows both the arm and the engine: dynamics from the
transcription (exact ZOH or RK4 with exact Jacobians and second derivatives), the interval length h as a
variable for free final time, bounds from the convex constraints, and the nonconvex
constraints (ground; torque limits under acceleration control; acceleration limits under
torque control) with their analytic Jacobians.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import UnsupportedProblemError
from ..model.arm import Array
from ..scp import NLP
from .definition import RANGES, ControlMode, JointBC, Problem, bang_bang_time
from .transcription import RK4, LinearStep

__all__ = ["H_BOUNDS", "build_nlp", "horizon_bounds"]

#: the free final time's box relative to the guess T of the problem, where nothing better is known
H_BOUNDS = (1e-3, 1e2)


def horizon_bounds(problem: Problem) -> tuple[float, float, bool]:
    """(T_lo, T_hi, certified) [s]: the box the free final time is kept in. Below, the rest-to-rest
    bang-bang bound where it applies (``certified``: every feasible motion meets it, so it may be
    active at an optimum; a box relative to the guess alone pinned a guess of 1000 s at 1 s and
    called it optimal), else ``H_BOUNDS[0]`` × the guess; above, ``H_BOUNDS[1]`` × the guess; both
    within the accepted range of T. A solve that ends on an uncertified end of the box is not
    optimal (:func:`~scp_arm.methods.local_solve.solve_local` says so)."""
    lo = max(float(RANGES["T"][0]), H_BOUNDS[0] * problem.T)
    hi = min(float(RANGES["T"][1]), H_BOUNDS[1] * problem.T)
    c, a, b = problem.constraints, problem.start, problem.goal
    if (c.amax is not None and isinstance(a, JointBC) and isinstance(b, JointBC) and not any(a.dtheta)
            and not any(b.dtheta)):
        return bang_bang_time(a, b, c.amax), max(hi, 2 * bang_bang_time(a, b, c.amax)), True
    return lo, hi, False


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
    """∇²_{(x, u)}(w_kᵀF) per interval, exact: the RK4 map's (:meth:`~scp_arm.problem.transcription.RK4.hessian`),
    zero under acceleration control (the ZOH map is linear in (x, u) for a given h)."""
    if problem.control is ControlMode.ACCEL:
        return lambda x, u, p, w: np.zeros((x.shape[0], 6, 6))
    if not problem.free_time:
        return lambda x, u, p, w: RK4(problem.model, problem.h, problem.substeps).hessian(x, u, w)
    return lambda x, u, p, w: RK4(problem.model, float(p[0]), problem.substeps).hessian(x, u, w)


def _bounds(problem: Problem) -> tuple[Array, Array, Array, Array, Array, Array]:
    """(x_lo, x_hi ``(N+1, 4)``, u_lo, u_hi ``(N, 2)``, p_lo, p_hi): θ2, |θ̇|, direct control limits
    (an undriven joint's torque pinned to 0), h."""
    N, c = problem.N, problem.constraints
    x_lo, x_hi = np.full((N + 1, 4), -np.inf), np.full((N + 1, 4), np.inf)
    for j, bounds in enumerate(c.angle_bounds):
        if bounds is not None:
            x_lo[:, j], x_hi[:, j] = bounds
    if c.vmax is not None:
        x_hi[:, 2:], x_lo[:, 2:] = np.asarray(c.vmax), -np.asarray(c.vmax)
    u_lo, u_hi = np.full((N, 2), -np.inf), np.full((N, 2), np.inf)
    direct_limit = c.amax if problem.control is ControlMode.ACCEL else c.tau_max
    if direct_limit is not None:
        u_hi[:], u_lo[:] = np.asarray(direct_limit), -np.asarray(direct_limit)
    if problem.control is ControlMode.TORQUE:  # an undriven joint's torque is 0 by construction
        undriven = ~np.asarray(problem.arm.actuated)
        u_lo[:, undriven] = u_hi[:, undriven] = 0.0
    if problem.free_time:
        t_lo, t_hi, _ = horizon_bounds(problem)
        p_lo, p_hi = np.array([t_lo / problem.N]), np.array([t_hi / problem.N])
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


#: Jacobian entries that can be nonzero: the ground rows depend on θ only; the ZOH map of the
#: double integrator θ̈ = u couples θ_i with θ̇_i and u_i only
_GROUND_MASK = np.array([[1, 1, 0, 0], [1, 1, 0, 0]], dtype=bool)
_DI_MASK_A = (np.eye(4) + np.eye(4, k=2)).astype(bool)
_DI_MASK_B = np.vstack([np.eye(2), np.eye(2)]).astype(bool)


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
    nlp.sparsity = {"G": _GROUND_MASK} if c.ground else {}
    if problem.control is ControlMode.ACCEL:  # the double integrator's ZOH map
        nlp.sparsity.update(A=_DI_MASK_A, B=_DI_MASK_B)
    return nlp


def dilation_applies(problem: Problem) -> bool:
    """Can free final time be solved in dilated time (:func:`build_dilated_nlp`)? Acceleration
    control, joint-space boundary conditions at rest (w = T·θ̇ would make them nonlinear in T)."""
    if not (problem.free_time and problem.control is ControlMode.ACCEL and problem.joint_space):
        return False
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    return not (any(problem.start.dtheta) or any(problem.goal.dtheta))


def _dilated_step(N: int) -> tuple[Array, Array]:
    """(A ``(5, 5)``, B ``(5, 2)``): the double integrator θ'' = v over one interval Δs = 1/N of
    dilated time, σ carried unchanged — the ZOH map of (θ, w, σ), linear and independent of T."""
    ds, eye = 1.0 / N, np.eye(2)
    A = np.eye(5)
    A[:2, 2:4] = ds * eye
    B = np.zeros((5, 2))
    B[:2], B[2:4] = 0.5 * ds * ds * eye, ds * eye
    return A, B


def _dilated_stage(problem: Problem) -> tuple[Callable[[Array, Array], tuple[Array, Array, Array]], int]:
    """Acceleration limits |v_i| ≤ amax_i σ (linear) and, when given, torque limits
    |M(θ)v + c(θ, w) + σ g(θ)|_i ≤ τmax_i σ (σ·τ written in dilated variables) per interval."""
    c, arm = problem.constraints, problem.arm
    amax = None if c.amax is None else np.asarray(c.amax, dtype=float)
    tmax = None if c.tau_max is None else np.asarray(c.tau_max, dtype=float)

    def stage(x: Array, v: Array) -> tuple[Array, Array, Array]:
        n = x.shape[0]
        s = x[:, 4:5]
        vals, jx, jv = [], [], []
        if amax is not None:
            ex = np.zeros((n, 2, 5))
            ex[:, :, 4] = -amax
            ev = np.broadcast_to(np.eye(2), (n, 2, 2))
            vals += [v - amax * s, -v - amax * s]
            jx += [ex, ex]
            jv += [ev, -ev]
        if tmax is not None:
            th, w = x[:, :2], x[:, 2:4]
            tau, jac = arm.inverse_dynamics_jacobian(th, w, v)  # M v + c(θ, w) + g(θ)
            grav, gjac = arm.inverse_dynamics_jacobian(th, np.zeros_like(w), np.zeros_like(v))
            q = tau + (s - 1.0) * grav  # gravity scaled by σ
            qx = np.zeros((n, 2, 5))
            qx[:, :, :4] = jac[:, :, :4]
            qx[:, :, :2] += (s[:, :, None] - 1.0) * gjac[:, :, :2]
            qx[:, :, 4] = grav
            ex = np.zeros((n, 2, 5))
            ex[:, :, 4] = tmax
            vals += [q - tmax * s, -q - tmax * s]
            jx += [qx - ex, -qx - ex]
            jv += [jac[:, :, 4:], -jac[:, :, 4:]]
        return np.concatenate(vals, axis=1), np.concatenate(jx, axis=1), np.concatenate(jv, axis=1)

    return stage, 4 * ((amax is not None) + (tmax is not None))


def _dilated_state(problem: Problem) -> tuple[Callable[[Array], tuple[Array, Array]], int]:
    """The ground (as :func:`_ground`, on θ) and velocity limits w_i² ≤ vmax_i² σ."""
    c = problem.constraints
    ground = _ground(problem) if c.ground else None
    vmax2 = None if c.vmax is None else np.asarray(c.vmax, dtype=float) ** 2

    def state(x: Array) -> tuple[Array, Array]:
        vals, jacs = [], []
        if ground is not None:
            g, jg = ground(x[:, :4])
            vals.append(g)
            jacs.append(np.concatenate([jg, np.zeros((x.shape[0], 2, 1))], axis=2))
        if vmax2 is not None:
            w, s = x[:, 2:4], x[:, 4:5]
            jv = np.zeros((x.shape[0], 2, 5))
            jv[:, 0, 2], jv[:, 1, 3] = 2.0 * w[:, 0], 2.0 * w[:, 1]
            jv[:, :, 4] = -vmax2
            vals.append(w * w - vmax2 * s)
            jacs.append(jv)
        return np.concatenate(vals, axis=1), np.concatenate(jacs, axis=1)

    return state, 2 * (c.ground + (c.vmax is not None))


def build_dilated_nlp(problem: Problem) -> NLP:
    """Free final time in dilated time s = t/T ∈ [0, 1] (acceleration control, rest to rest;
    :func:`dilation_applies`): state (θ, w = T·θ̇, σ = T²), control v = T²·θ̈, no parameter,
    J = σ (minimising σ minimises T). The dynamics are the double integrator θ'' = v on the fixed
    grid Δs = 1/N — the same ZOH transcription as (h, x, u), a bijection for T > 0, but linear:
    the only nonconvex constraints left are the ground (and torque limits), and the QP has no
    column coupling every interval. Bounds on σ: :func:`horizon_bounds` squared."""
    if not dilation_applies(problem):
        raise UnsupportedProblemError("dilated time needs free final time, acceleration control and rest-to-rest "
                                      "joint-space boundary conditions")
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    N, c = problem.N, problem.constraints
    A, B = _dilated_step(N)
    empty_p = np.zeros((N, 5, 0))

    def dynamics(x: Array, u: Array, p: Array) -> tuple[Array, Array, Array, Array]:
        n = x.shape[0]
        return x @ A.T + u @ B.T, np.broadcast_to(A, (n, 5, 5)), np.broadcast_to(B, (n, 5, 2)), empty_p

    x_lo, x_hi = np.full((N + 1, 5), -np.inf), np.full((N + 1, 5), np.inf)
    for j, bounds in enumerate(c.angle_bounds):
        if bounds is not None:
            x_lo[:, j], x_hi[:, j] = bounds
    t_lo, t_hi, _ = horizon_bounds(problem)
    x_lo[:, 4], x_hi[:, 4] = t_lo**2, t_hi**2
    nan = np.full(1, np.nan)
    cost_x = np.zeros((N + 1, 5))
    cost_x[0, 4] = 1.0
    nlp = NLP(
        N=N, nx=5, nu=2, n_p=0, dynamics=dynamics,
        dynamics_hessian=lambda x, u, p, w: np.zeros((x.shape[0], 7, 7)),
        x0=np.concatenate([problem.start.state, nan]), xN=np.concatenate([problem.goal.state, nan]),
        x_lo=x_lo, x_hi=x_hi, u_lo=np.full((N, 2), -np.inf), u_hi=np.full((N, 2), np.inf),
        p_lo=np.zeros(0), p_hi=np.zeros(0), cost_hess_u=np.zeros((N, 2)), cost_lin_p=np.zeros(0), cost_lin_x=cost_x,
        x_scale=np.array([0.5, 0.5, problem.T, problem.T, problem.T**2]),
        u_scale=problem.T**2 * (np.ones(2) if c.amax is None else np.asarray(c.amax, dtype=float)),
    )
    nlp.stage_ineq, nlp.n_stage_ineq = _dilated_stage(problem)
    if c.ground or c.vmax is not None:
        nlp.state_ineq, nlp.n_state_ineq = _dilated_state(problem)
    nlp.sparsity = _dilated_sparsity(problem, A, B)
    nlp.linear_dynamics = True
    return nlp


def _dilated_sparsity(problem: Problem, A: Array, B: Array) -> dict[str, Array]:
    """Which Jacobian entries of the dilated NLP can be nonzero (see :attr:`NLP.sparsity`)."""
    c = problem.constraints
    amax_x = np.zeros((4, 5), dtype=bool)
    amax_x[:, 4] = True  # ±v_i − amax_i σ
    amax_u = np.vstack([np.eye(2), np.eye(2)]).astype(bool)
    cx = ([amax_x] if c.amax is not None else []) + ([np.ones((4, 5), dtype=bool)] if c.tau_max is not None else [])
    cu = ([amax_u] if c.amax is not None else []) + ([np.ones((4, 2), dtype=bool)] if c.tau_max is not None else [])
    vmax_x = np.zeros((2, 5), dtype=bool)
    vmax_x[0, [2, 4]] = vmax_x[1, [3, 4]] = True  # w_i² − vmax_i² σ
    gx = ([np.hstack([_GROUND_MASK, np.zeros((2, 1), dtype=bool)])] if c.ground else []) + (
        [vmax_x] if c.vmax is not None else [])
    out = {"A": A != 0.0, "B": B != 0.0, "Cx": np.concatenate(cx), "Cu": np.concatenate(cu)}
    if gx:
        out["G"] = np.concatenate(gx)
    return out


def dilate(x: Array, u: Array, T: float) -> tuple[Array, Array]:
    """(x ``(N+1, 4)``, u ``(N, 2)``) over horizon T [s] in dilated variables ((θ, T·θ̇, T²), T²·θ̈)."""
    sigma = np.full((x.shape[0], 1), T * T)
    return np.concatenate([x[:, :2], T * x[:, 2:], sigma], axis=1), T * T * u


def undilate(x: Array, u: Array) -> tuple[Array, Array, float]:
    """The inverse of :func:`dilate`: (x ``(N+1, 4)``, u ``(N, 2)``, T [s]) with T = √σ of node 0."""
    T = float(np.sqrt(max(x[0, 4], 0.0)))
    return np.concatenate([x[:, :2], x[:, 2:4] / T], axis=1), u / (T * T), T
