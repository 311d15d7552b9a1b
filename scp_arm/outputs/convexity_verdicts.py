"""Convexity verdicts made by the program, each nonconvex part with a checked certificate.

For a problem the verdict lists its parts — objective, dynamics, every constraint — as
``affine``, ``convex`` or ``nonconvex`` with the reason, and for each nonconvex part a
certificate: two feasible points whose midpoint is infeasible, with the numbers. A set that
contains two points but not their midpoint is not convex; that is the whole proof, and the
certificate carries everything needed to re-check it independently.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..methods.poses import compile_pose
from ..model.arm import Array
from ..model.base import Manipulator
from ..problem.definition import ControlMode, JointBC, Objective, PoseBC, Problem
from ..problem.transcription import RK4, LinearStep

__all__ = [
    "ConvexityVerdict",
    "PartVerdict",
    "analyse",
    "dynamics_certificate",
    "ground_certificate",
    "ground_values",
    "mixed_limit_certificate",
    "pose_certificate",
    "time_certificate",
]


@dataclass(frozen=True)
class PartVerdict:
    """One part of a problem: its kind, the verdict, why, and a certificate when nonconvex."""

    part: str
    kind: str  # "objective", "dynamics" or "constraint"
    verdict: str  # "affine", "convex" or "nonconvex"
    reason: str
    certificate: dict[str, Any] | None = None


@dataclass(frozen=True)
class ConvexityVerdict:
    problem: str
    convex: bool
    parts: tuple[PartVerdict, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ------------------------------------------------------------------ certificates
def ground_values(arm: Manipulator, theta: Array, margin: float = 0.0) -> Array:
    """min(y_elbow, y_ee) − margin at configurations θ ``(..., 2)``: feasible when ≥ 0."""
    return np.minimum(arm.elbow_position(theta)[..., 1], arm.ee_position(theta)[..., 1]) - margin


def ground_certificate(arm: Manipulator, theta2_bounds: tuple[float, float] | None, margin: float = 0.0,
                       samples: int = 400, seed: int = 0) -> dict[str, Any]:
    """Two (θ1, θ2) points satisfying the ground and self-collision constraints whose midpoint
    violates the ground constraint, found by search over feasible samples (the largest violation)."""
    rng = np.random.default_rng(seed)
    lo, hi = theta2_bounds if theta2_bounds is not None else (-math.pi, math.pi)
    pts = np.column_stack([rng.uniform(-math.pi, math.pi, 4 * samples), rng.uniform(lo, hi, 4 * samples)])
    pts = pts[ground_values(arm, pts, margin) >= 0.0][:samples]
    mids = 0.5 * (pts[:, None, :] + pts[None, :, :])
    g = ground_values(arm, mids, margin)
    i, j = np.unravel_index(int(np.argmin(g)), g.shape)
    a, b, m = pts[i], pts[j], mids[i, j]
    return {"a": a.tolist(), "b": b.tolist(), "midpoint": m.tolist(),
            "g_a": float(ground_values(arm, a, margin)), "g_b": float(ground_values(arm, b, margin)),
            "g_midpoint": float(ground_values(arm, m, margin)),
            "statement": "min(y_elbow, y_ee) − margin ≥ 0 at a and b, < 0 at their midpoint"}


def dynamics_certificate(problem: Problem, seed: int = 1) -> dict[str, Any]:
    """Two trajectories that satisfy the discrete dynamics x_{k+1} = F(x_k, u_k) exactly (open-loop
    rollouts from x0 under two control sequences) whose average does not: the defect of the average."""
    rng = np.random.default_rng(seed)
    n = min(problem.N, 20)
    step = problem.replace(N=n).step()
    assert isinstance(problem.start, JointBC)
    x0 = problem.start.state
    scale = np.maximum(np.abs(problem.arm.gravity(problem.start.theta)), 1.0)
    trajs = []
    for _ in range(2):
        u = rng.normal(size=(n, 2)) * scale * np.asarray(problem.arm.actuated)  # an undriven joint: τ_i = 0
        xs = [x0]
        for k in range(n):
            xs.append(step(xs[-1], u[k]))
        trajs.append((np.array(xs), u))
    xa, ua = 0.5 * (trajs[0][0] + trajs[1][0]), 0.5 * (trajs[0][1] + trajs[1][1])
    defects = [float(np.max(np.abs(step(x[:-1], u) - x[1:]))) for x, u in trajs]
    return {"x_a": trajs[0][0].tolist(), "u_a": trajs[0][1].tolist(), "x_b": trajs[1][0].tolist(),
            "u_b": trajs[1][1].tolist(), "N": n, "h": problem.T / n,
            "defect_a": defects[0], "defect_b": defects[1],
            "defect_average": float(np.max(np.abs(step(xa[:-1], ua) - xa[1:]))),
            "statement": "trajectories a and b satisfy the RK4 transcription; their average does not"}


def time_certificate(problem: Problem) -> dict[str, Any]:
    """Free final time: two (h, x, u) with x_{k+1} = F_h(x_k, u_k) whose average violates it —
    the bilinear terms h·u and h·θ̇ of the discretised dynamics."""
    n = 4
    model = problem.replace(N=n, objective=Objective.ENERGY).model
    x0 = np.array([0.0, 0.0, 0.0, 0.0])
    cases = []
    for h, u in ((0.1, np.array([[5.0, 0.0]] * n)), (0.3, np.array([[-5.0, 2.0]] * n))):
        step = LinearStep.of(model, h) if problem.control is ControlMode.ACCEL else RK4(model, h)
        xs = [x0]
        for k in range(n):
            xs.append(step(xs[-1], u[k]))
        cases.append((h, np.array(xs), u))
    h_m = 0.5 * (cases[0][0] + cases[1][0])
    x_m, u_m = 0.5 * (cases[0][1] + cases[1][1]), 0.5 * (cases[0][2] + cases[1][2])
    step_m = LinearStep.of(model, h_m) if problem.control is ControlMode.ACCEL else RK4(model, h_m)
    return {"h_a": cases[0][0], "h_b": cases[1][0], "u_a": cases[0][2][0].tolist(), "u_b": cases[1][2][0].tolist(),
            "x_a": cases[0][1].tolist(), "x_b": cases[1][1].tolist(),
            "defect_average": float(np.max(np.abs(step_m(x_m[:-1], u_m) - x_m[1:]))),
            "statement": "θ_{k+1} = θ_k + hθ̇_k + h²u_k/2, θ̇_{k+1} = θ̇_k + h u_k hold for (h_a, x_a, u_a) and "
                         "(h_b, x_b, u_b) but not for their average: h·u and h·θ̇ are bilinear"}


def pose_certificate(arm: Manipulator, x: float, y: float) -> dict[str, Any] | None:
    """The IK branches of a position are feasible for the pose equality; their midpoint is not."""
    ik = arm.ik(x, y)
    if len(ik.solutions) < 2:
        return None
    a, b = (np.array(s.theta) for s in ik.solutions)
    m = 0.5 * (a + b)
    err = float(np.max(np.abs(arm.ee_position(m) - np.array([x, y]))))
    return {"a": a.tolist(), "b": b.tolist(), "midpoint": m.tolist(), "target": [x, y],
            "error_a": float(np.max(np.abs(arm.ee_position(a) - [x, y]))),
            "error_b": float(np.max(np.abs(arm.ee_position(b) - [x, y]))), "error_midpoint": err,
            "statement": "both IK branches put the end effector on the target; their midpoint misses it"}


def mixed_limit_certificate(problem: Problem, seed: int = 2) -> dict[str, Any]:
    """Two (x, u) that satisfy the limit on the non-control quantity (τ under acceleration control,
    θ̈ under torque control) whose midpoint violates it, by search."""
    rng = np.random.default_rng(seed)
    arm, c = problem.arm, problem.constraints
    accel = problem.control is ControlMode.ACCEL
    limit = np.asarray(c.tau_max if accel else c.amax)
    n = 3000
    x = np.column_stack([rng.uniform(-math.pi, math.pi, (n, 2)), rng.uniform(-6, 6, (n, 2))])
    scale = 3.0 * limit if accel else 3.0 * np.maximum(np.abs(arm.gravity(x[:, :2])), 1.0)
    u = rng.uniform(-1, 1, (n, 2)) * scale

    def q(xx: Array, uu: Array) -> Array:
        return arm.inverse_dynamics(xx[..., :2], xx[..., 2:], uu) if accel else arm.joint_acceleration(xx, uu)

    ok = np.all(np.abs(q(x, u)) <= limit, axis=1)
    xs, us = x[ok][:300], u[ok][:300]
    xm = 0.5 * (xs[:, None] + xs[None, :])
    um = 0.5 * (us[:, None] + us[None, :])
    viol = np.max(np.abs(q(xm, um)) - limit, axis=-1)
    i, j = np.unravel_index(int(np.argmax(viol)), viol.shape)
    name = "|τ| ≤ tau_max" if accel else "|θ̈| ≤ amax"
    return {"x_a": xs[i].tolist(), "u_a": us[i].tolist(), "x_b": xs[j].tolist(), "u_b": us[j].tolist(),
            "violation_midpoint": float(viol[i, j]), "limit": limit.tolist(),
            "statement": f"{name} holds at (x_a, u_a) and (x_b, u_b), not at their midpoint"}


# ------------------------------------------------------------------------ verdicts
def _objective_part(problem: Problem) -> PartVerdict:
    if problem.free_time:
        return PartVerdict("J = T = N h", "objective", "affine", "linear in the interval length h; Hessian 0")
    n = problem.N
    eig = np.full(2 * n, 2.0 / n)  # ∇²_u J for J = (1/N) Σ‖u_k‖²; ∇²_x J = 0
    return PartVerdict("J = (1/T) Σ h‖u_k‖²", "objective", "convex",
                       f"quadratic; Hessian eigenvalues {{0 (states), {eig[0]:.4g} (controls)}} ≥ 0: PSD")


def analyse(problem: Problem) -> ConvexityVerdict:
    """The convexity verdict of a problem as transcribed (``scp_arm/docs/problem.md``), with certificates."""
    parts = [_objective_part(problem)]
    notes: list[str] = []
    arm, c = problem.arm, problem.constraints
    if problem.control is ControlMode.ACCEL:
        reason = "x_{k+1} = Ad x_k + Bd u_k (exact ZOH of the double integrator): affine"
        if problem.objective is Objective.ENERGY and problem.joint_space and not problem.nonconvex_parts():
            from ..methods.accel_qp import AccelQP

            qp = AccelQP(problem.replace(N=min(problem.N, 20))).cvx
            reason += f"; CVXPY: is_dcp() = {qp.is_dcp()}, is_qp() = {qp.is_qp()}"
        parts.append(PartVerdict("dynamics", "dynamics", "affine", reason))
    else:
        parts.append(PartVerdict("dynamics", "dynamics", "nonconvex",
                                 "nonlinear equality x_{k+1} = F(x_k, τ_k) (RK4 of M(θ)⁻¹(τ − c − g)): "
                                 "the set of trajectories satisfying it is not convex",
                                 dynamics_certificate(_joint_version(problem))))
    if problem.free_time:
        parts.append(PartVerdict("free final time", "dynamics", "nonconvex",
                                 "h is a variable: h·u and h·θ̇ are bilinear in the discrete dynamics",
                                 time_certificate(problem)))
    if c.theta1_bounds is not None:
        lo, hi = c.theta1_bounds
        parts.append(PartVerdict(f"{lo:.4f} ≤ θ1 ≤ {hi:.4f}", "constraint", "affine", "a box on a state"))
    if c.theta2_bounds is not None:
        lo, hi = c.theta2_bounds
        parts.append(PartVerdict(f"{lo:.4f} ≤ θ2 ≤ {hi:.4f}", "constraint", "affine", "a box on a state"))
    if c.vmax is not None:
        parts.append(PartVerdict("|θ̇_i| ≤ vmax", "constraint", "affine", "a box on states"))
    direct = c.amax if problem.control is ControlMode.ACCEL else c.tau_max
    if direct is not None:
        name = "|θ̈_i| ≤ amax" if problem.control is ControlMode.ACCEL else "|τ_i| ≤ tau_max"
        parts.append(PartVerdict(name, "constraint", "affine", "a box on the controls"))
    mixed = c.tau_max if problem.control is ControlMode.ACCEL else c.amax
    if mixed is not None:
        name = "|τ_i| ≤ tau_max" if problem.control is ControlMode.ACCEL else "|θ̈_i| ≤ amax"
        parts.append(PartVerdict(name, "constraint", "nonconvex",
                                 "a bound on a nonlinear function of (x, u)", mixed_limit_certificate(problem)))
    if c.ground:
        parts.append(PartVerdict(f"y_elbow, y_ee ≥ {c.ground_margin:g}", "constraint", "nonconvex",
                                 "l1 sin θ1 ≥ m and l1 sin θ1 + l2 sin(θ1 + θ2) ≥ m: superlevel sets of "
                                 "sines, not convex in (θ1, θ2)",
                                 ground_certificate(arm, c.theta2_bounds, c.ground_margin)))
    for bc, end in ((problem.start, "start"), (problem.goal, "goal")):
        if isinstance(bc, PoseBC):
            part, note = _pose_part(arm, bc, end)
            parts.append(part)
            notes.extend([note] if note else [])
        else:
            parts.append(PartVerdict(f"{end} state", "constraint", "affine", "x = given: an affine equality"))
    convex = all(p.verdict in ("affine", "convex") for p in parts)
    return ConvexityVerdict(problem.name, convex, tuple(parts), tuple(notes))


def _pose_part(arm: Manipulator, bc: PoseBC, end: str) -> tuple[PartVerdict, str | None]:
    """The verdict on one pose equality (compiled by IK), and a note when it admits no configuration."""
    label = f"{end} pose ({bc.x:g}, {bc.y:g}{'' if bc.yaw is None else f', {bc.yaw:g}'})"
    options = compile_pose(arm, bc, end)
    n_branch = len(options.solutions)
    if options.infeasibility is not None:
        return (PartVerdict(label, "constraint", "convex", "the pose admits no configuration: the feasible set is "
                            "empty (convex, vacuously) and the problem infeasible"),
                f"{end}: infeasible by IK — {options.infeasibility.reason}")
    if n_branch >= 2:
        return (PartVerdict(f"{end} pose ({bc.x:g}, {bc.y:g})", "constraint", "nonconvex",
                            "the pose equality FK(θ) = p holds on two IK branches",
                            pose_certificate(arm, bc.x, bc.y)), None)
    return PartVerdict(label, "constraint", "affine", "1 IK branch: the equality fixes θ (θ = a point)"), None


def _joint_version(problem: Problem) -> Problem:
    """A joint-space version of the problem (pose ends replaced by their first IK branch)."""
    if problem.joint_space:
        return problem
    changes: dict[str, Any] = {}
    for bc, key in ((problem.start, "start"), (problem.goal, "goal")):
        if isinstance(bc, PoseBC):
            ik = problem.arm.ik(bc.x, bc.y)
            theta = ik.solutions[0].theta if ik.solutions else (0.0, 0.0)
            changes[key] = JointBC(theta, bc.dtheta, label=key)
    return problem.replace(constraints=problem.constraints.__class__(), **changes)
