"""End-effector pose boundary conditions, compiled through closed-form IK.

A pose (x, y[, yaw]) admits a finite set of joint configurations: 0, 1 (on the workspace
boundary) or 2 IK branches, filtered by the yaw when it is given. A pose problem is
therefore the finite family of joint-space problems over start-branch × goal-branch, and an
empty set is a proof of infeasibility — no optimiser is involved in that verdict.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..executors import run_tasks
from ..model.arm import IKSolution, wrap_angle
from ..model.base import Manipulator
from ..problem.definition import JointBC, PoseBC, Problem
from ..results.result import Branch, Infeasibility, Result, Status

__all__ = ["YAW_TOL", "PoseOptions", "compile_pose", "path_class", "solve_pose", "yaw_matches"]

#: a yaw equality holds when |wrap(yaw − requested)| ≤ YAW_TOL [rad]
YAW_TOL = 1e-9


@dataclass(frozen=True)
class PoseOptions:
    """The joint configurations a pose allows, or why there are none."""

    end: str  # "start" or "goal"
    pose: PoseBC
    solutions: tuple[IKSolution, ...]
    infeasibility: Infeasibility | None


def yaw_matches(solutions: tuple[IKSolution, ...], yaw: float | None) -> tuple[tuple[IKSolution, ...], float]:
    """The IK solutions whose yaw equals ``yaw`` within :data:`YAW_TOL` (all when ``yaw`` is None),
    and the smallest |wrap(yaw − requested)| [rad] (0 without a requested yaw)."""
    if yaw is None:
        return solutions, 0.0
    diffs = [abs(float(wrap_angle(s.yaw - yaw))) for s in solutions]
    return tuple(s for s, d in zip(solutions, diffs) if d <= YAW_TOL), min(diffs, default=math.inf)


def compile_pose(arm: Manipulator, bc: PoseBC, end: str) -> PoseOptions:
    """IK branches of a pose boundary condition that match its yaw (when given)."""
    ik = arm.ik(bc.x, bc.y)
    pose = (bc.x, bc.y, bc.yaw)
    if not ik.reachable:
        r = math.hypot(bc.x, bc.y)
        return PoseOptions(end, bc, (), Infeasibility(
            end, pose, (f"the {end} position ({bc.x:g}, {bc.y:g}) is {ik.distance:.6g} m outside the workspace "
                        f"annulus {abs(arm.l1 - arm.l2):g} m <= r <= {arm.l1 + arm.l2:g} m (r = {r:.6g} m)"),
            distance_m=ik.distance))
    keep, miss = yaw_matches(ik.solutions, bc.yaw)
    if keep:
        return PoseOptions(end, bc, keep, None)
    sols = ik.solutions
    return PoseOptions(end, bc, (), Infeasibility(
        end, pose,
        (f"at the {end} position ({bc.x:g}, {bc.y:g}) the reachable yaws are "
         + " and ".join(f"{s.yaw:.4f} rad (θ = [{s.theta[0]:.4f}, {s.theta[1]:.4f}])" for s in sols)
         + f"; the requested yaw {bc.yaw:g} rad misses the nearest by {miss:.4f} rad"),
        reachable_yaws=tuple(s.yaw for s in sols), branches=tuple(s.theta for s in sols), mismatch_rad=miss))


def path_class(r: Result) -> str:
    """A short description of the path of an optimal result: what it leans on."""
    if r.status is not Status.OPTIMAL:
        return "n/a"
    tags = []
    problem, c = r.problem, r.problem.constraints
    if c.theta2_bounds is not None and (np.any(r.x[:, 1] >= c.theta2_bounds[1] - 1e-7)
                                        or np.any(r.x[:, 1] <= c.theta2_bounds[0] + 1e-7)):
        tags.append("forearm folded against the θ2 limit")
    if c.theta1_bounds is not None and (np.any(r.x[:, 0] >= c.theta1_bounds[1] - 1e-7)
                                        or np.any(r.x[:, 0] <= c.theta1_bounds[0] + 1e-7)):
        tags.append("upper arm against its θ1 limit")
    if c.ground:
        inner = r.x[1:-1, :2]
        if np.any(problem.arm.elbow_position(inner)[:, 1] <= c.ground_margin + 1e-7):
            tags.append("elbow on the ground")
        if np.any(problem.arm.ee_position(inner)[:, 1] <= c.ground_margin + 1e-7):
            tags.append("end effector on the ground")
    return ", ".join(tags) if tags else "free of the limits"


def _end_options(problem: Problem) -> list[PoseOptions]:
    out = []
    for bc, end in ((problem.start, "start"), (problem.goal, "goal")):
        if isinstance(bc, PoseBC):
            out.append(compile_pose(problem.arm, bc, end))
        else:
            assert isinstance(bc, JointBC)
            sol = IKSolution(bc.theta, float(wrap_angle(sum(bc.theta))), "given")
            out.append(PoseOptions(end, PoseBC(*problem.arm.fk(bc.theta)), (sol,), None))
    return out


def _empty(problem: Problem, status: Status, message: str, solver: str, t0: float, **parts: object) -> Result:
    """A result without a trajectory (NaN states and controls)."""
    n = problem.N
    return Result(problem=problem, status=status, message=message, t=np.linspace(0.0, problem.T, n + 1),
                  x=np.full((n + 1, 4), np.nan), u=np.full((n, 2), np.nan), objective=math.nan, T=problem.T,
                  N=n, solver=solver, iterations=0, solve_time_s=time.perf_counter() - t0,
                  nonconvex_parts=tuple(problem.nonconvex_parts()), **parts)  # type: ignore[arg-type]


def _solve_branch(problem: Problem, s: IKSolution, g: IKSolution,
                  solve_joint: Callable[[Problem], Result]) -> tuple[Branch, Result | None]:
    """One IK combination: its joint problem solved (or the reason it cannot be posed)."""
    head = dict(start_branch=s.elbow, goal_branch=g.elbow, theta0=s.theta, thetaf=g.theta, goal_yaw=g.yaw)
    try:
        sub = problem.replace(start=JointBC(s.theta, problem.start.dtheta, label="theta0"),
                              goal=JointBC(g.theta, problem.goal.dtheta, label="thetaf"))
    except InvalidParameterError as exc:
        return Branch(**head, status=Status.INFEASIBLE,  # type: ignore[arg-type]
                      reason=f"this IK combination violates a constraint at its end: {exc}"), None
    r = solve_joint(sub)
    ok = r.status is Status.OPTIMAL
    return Branch(**head, status=r.status, objective=r.objective if ok else None,  # type: ignore[arg-type]
                  starts=r.starts, path_class=path_class(r), reason="" if ok else r.message,
                  optimality=r.optimality), (r if ok else None)


def _branch_task(task: tuple[Problem, IKSolution, IKSolution, Callable[[Problem], Result]]
                 ) -> tuple[Branch, Result | None]:
    return _solve_branch(*task)


def solve_pose(problem: Problem, solve_joint: Callable[[Problem], Result], executor: Any = None,
               jobs: int | None = 1) -> Result:
    """Solve a problem with pose boundary conditions as its family of joint-space problems.

    ``solve_joint(problem)`` solves one joint-space problem (with its own starts). The IK
    combinations run one after the other (``jobs`` 1, no ``executor``), or side by side on
    ``executor`` or ``jobs`` worker processes (None: all cores; ``solve_joint`` must then be
    picklable); the answer is the same. Returns the best branch's result with ``branches`` (one
    per IK combination) for the original problem or, with no IK combination, status INFEASIBLE
    and ``infeasibility`` (the proof).
    """
    t0 = time.perf_counter()
    ends = _end_options(problem)
    proofs = tuple(e.infeasibility for e in ends if e.infeasibility is not None)
    if proofs:
        why = "; ".join(p.reason for p in proofs)
        return _empty(problem, Status.INFEASIBLE, f"proved by inverse kinematics: {why}", "ik", t0, method="ik",
                      infeasibility=proofs)
    tasks = [(problem, s, g, solve_joint) for s in ends[0].solutions for g in ends[1].solutions]
    branches, best = [], None
    for branch, r in run_tasks(_branch_task, tasks, executor, jobs):  # in IK order
        branches.append(branch)
        if r is not None and (best is None or r.objective < best.objective):
            best = r
    iterations = sum(st.iterations for b in branches for st in b.starts if st.stage == "scp")
    if best is None:
        status = (Status.INFEASIBLE if {b.status for b in branches} == {Status.INFEASIBLE}
                  else Status.MAX_ITERATIONS)
        return replace(_empty(problem, status, "no IK combination gave an optimal, verified trajectory", "ik+scp",
                              t0, method="ik+scp", branches=tuple(branches)), iterations=iterations)
    all_global = all(b.status is Status.INFEASIBLE or b.optimality.startswith("global") for b in branches)
    optimality = (f"global (best of {len(branches)} IK combinations, each solved globally or proved infeasible)"
                  if all_global
                  else f"local (best over {len(branches)} IK combinations; per combination {best.optimality})")
    # the pose problem on the grid its best joint problem was solved on (per-interval substeps)
    return replace(best, problem=problem.replace(substeps=best.problem.substeps),
                   message=f"best of {len(branches)} IK combinations ({best.message})",
                   iterations=iterations, solve_time_s=time.perf_counter() - t0, method="ik+scp",
                   branches=tuple(branches), optimality=optimality, starts=())
