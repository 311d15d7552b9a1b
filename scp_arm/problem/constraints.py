"""Evaluate a problem's constraints on a trajectory, independently of any solver.

Violations are ≥ 0 (0 where a constraint holds). State constraints hold at every
node k = 0..N; constraints on (x, u) at (x_k, u_k) for k = 0..N−1 and at (x_N, u_{N−1}).
"""

from __future__ import annotations

import numpy as np

from ..model.arm import Array, wrap_angle
from .definition import JointBC, PoseBC, Problem

__all__ = ["boundary_violations", "node_violations", "path_violations"]


def path_violations(problem: Problem, x: Array, u: Array) -> dict[str, Array]:
    """Per-constraint violation of the path constraints at paired (x, u), each ``(...)``.

    x ``(..., 4)``, u ``(..., 2)``. Names: ``theta1``, ``theta2``, ``ground_elbow``, ``ground_ee``,
    ``amax``, ``tau_max``, ``vmax`` (only those the problem has).
    """
    c = problem.constraints
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    out: dict[str, Array] = {}
    for j, bounds in enumerate(c.angle_bounds):
        if bounds is not None:
            th = x[..., j]
            out[f"theta{j + 1}"] = np.maximum(np.maximum(bounds[0] - th, th - bounds[1]), 0.0)
    if c.ground:
        arm = problem.arm
        out["ground_elbow"] = np.maximum(c.ground_margin - arm.elbow_position(x[..., :2])[..., 1], 0.0)
        out["ground_ee"] = np.maximum(c.ground_margin - arm.ee_position(x[..., :2])[..., 1], 0.0)
    model = problem.model
    if c.amax is not None:
        acc = model.accelerations(x, u)
        out["amax"] = np.max(np.maximum(np.abs(acc) - np.asarray(c.amax), 0.0), axis=-1)
    if c.tau_max is not None:
        tau = model.torques(x, u)
        out["tau_max"] = np.max(np.maximum(np.abs(tau) - np.asarray(c.tau_max), 0.0), axis=-1)
    if c.vmax is not None:
        out["vmax"] = np.max(np.maximum(np.abs(x[..., 2:]) - np.asarray(c.vmax), 0.0), axis=-1)
    return out


def boundary_violations(problem: Problem, x: Array) -> dict[str, float]:
    """‖residual‖∞ of the start and goal conditions on x ``(N+1, 4)``."""
    arm = problem.arm
    out = {}
    for name, bc, xk in (("start", problem.start, x[0]), ("goal", problem.goal, x[-1])):
        if isinstance(bc, JointBC):
            res = np.abs(xk - bc.state)
        else:
            assert isinstance(bc, PoseBC)
            pose = arm.fk(xk[:2])
            res_list = [abs(pose[0] - bc.x), abs(pose[1] - bc.y)]
            if bc.yaw is not None:
                res_list.append(abs(float(wrap_angle(pose[2] - bc.yaw))))
            res = np.concatenate([res_list, np.abs(xk[2:] - np.asarray(bc.dtheta))])
        out[name] = float(np.max(res))
    return out


def node_violations(problem: Problem, x: Array, u: Array) -> dict[str, float]:
    """Max violation per constraint over the nodes, boundary conditions included."""
    xs = np.asarray(x, dtype=float)
    us = np.concatenate([u, u[-1:]], axis=0)
    out = {k: float(np.max(v, initial=0.0)) for k, v in path_violations(problem, xs, us).items()}
    out.update(boundary_violations(problem, xs))
    return out
