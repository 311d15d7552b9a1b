"""End-effector pose boundary conditions, compiled through closed-form IK (SPEC §3).

A pose (x, y[, yaw]) admits a finite set of joint configurations: 0, 1 (on the workspace
boundary) or 2 IK branches, filtered by the yaw when it is given. A pose problem is
therefore the finite family of joint-space problems over start-branch × goal-branch, and an
empty set is a proof of infeasibility — no optimiser is involved in that verdict.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InvalidParameterError, UnsupportedProblemError
from .model import Arm, Array, IKSolution, wrap_angle
from .problem import JointBC, PoseBC, Problem
from .result import Result, Status

__all__ = ["YAW_TOL", "PoseOptions", "compile_pose", "guesses", "solve_pose"]

#: a yaw equality holds when |wrap(yaw − requested)| ≤ YAW_TOL [rad]
YAW_TOL = 1e-9


@dataclass(frozen=True)
class PoseOptions:
    """The joint configurations a pose allows, or why there are none."""

    end: str  # "start" or "goal"
    pose: PoseBC
    solutions: tuple[IKSolution, ...]
    infeasibility: dict[str, Any] | None


def compile_pose(arm: Arm, bc: PoseBC, end: str) -> PoseOptions:
    """IK branches of a pose boundary condition that match its yaw (when given)."""
    ik = arm.ik(bc.x, bc.y)
    requested = [bc.x, bc.y, bc.yaw]
    if not ik.reachable:
        r = math.hypot(bc.x, bc.y)
        return PoseOptions(end, bc, (), {
            "end": end, "pose": requested,
            "reason": (f"the {end} position ({bc.x:g}, {bc.y:g}) is {ik.distance:.6g} m outside the workspace "
                       f"annulus {abs(arm.l1 - arm.l2):g} m <= r <= {arm.l1 + arm.l2:g} m (r = {r:.6g} m)"),
            "distance_m": ik.distance, "reachable_yaws": [],
        })
    sols = ik.solutions
    if bc.yaw is None:
        return PoseOptions(end, bc, sols, None)
    diffs = [abs(float(wrap_angle(s.yaw - bc.yaw))) for s in sols]
    keep = tuple(s for s, d in zip(sols, diffs) if d <= YAW_TOL)
    if keep:
        return PoseOptions(end, bc, keep, None)
    yaws = [s.yaw for s in sols]
    return PoseOptions(end, bc, (), {
        "end": end, "pose": requested,
        "reason": (f"at the {end} position ({bc.x:g}, {bc.y:g}) the reachable yaws are "
                   + " and ".join(f"{y:.4f} rad (θ = [{s.theta[0]:.4f}, {s.theta[1]:.4f}])"
                                  for y, s in zip(yaws, sols))
                   + f"; the requested yaw {bc.yaw:g} rad misses the nearest by {min(diffs):.4f} rad"),
        "reachable_yaws": yaws, "branches": [list(s.theta) for s in sols], "mismatch_rad": min(diffs),
    })


def guesses(problem: Problem) -> list[tuple[str, Array, Array]]:
    """Deterministic initial guesses for one joint-space problem: (name, x, u).

    1. "direct": the acceleration QP between the end states (the default guess);
    2. "folded": through a via point at T/2 with the forearm folded 0.3 rad short of the
       θ2 limit on the side of the end states' mean θ2;
    3. "raised": through a via point at T/2 with the upper arm raised 0.6 rad above the
       mean θ1 (away from the ground).
    Via-point guesses join two rest-to-rest acceleration QPs of N/2 intervals each, with
    torques by inverse dynamics under torque control.
    """
    from .solve import initial_guess

    out: list[tuple[str, Array, Array]] = []
    x, u, _ = initial_guess(problem)
    out.append(("direct", x, u))
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    th0, thf = np.array(problem.start.theta), np.array(problem.goal.theta)
    mean = 0.5 * (th0 + thf)
    margin = problem.constraints.theta2_margin if problem.constraints.theta2_margin is not None else 0.0
    fold = math.copysign(math.pi - margin - 0.3, mean[1] if mean[1] != 0 else 1.0)
    for name, via in (("folded", (mean[0], fold)), ("raised", (mean[0] + 0.6, mean[1]))):
        half = problem.N // 2
        if half < 2 or problem.N - half < 2:
            continue
        try:
            first = problem.replace(goal=JointBC(via, label="via"), N=half, T=problem.T * half / problem.N)
            second = problem.replace(start=JointBC(via, label="via"), N=problem.N - half,
                                     T=problem.T * (problem.N - half) / problem.N)
            x1, u1, _ = initial_guess(first)
            x2, u2, _ = initial_guess(second)
        except (InvalidParameterError, UnsupportedProblemError):  # via point outside the bounds: no such guess
            continue
        out.append((name, np.vstack([x1, x2[1:]]), np.vstack([u1, u2])))
    return out


def _path_class(problem: Problem, r: Result) -> str:
    """A short description of the path: goal elbow, and what it leans on."""
    if r.status is not Status.OPTIMAL:
        return "n/a"
    tags = []
    c = problem.constraints
    if c.theta2_bounds is not None and np.any(np.abs(r.x[:, 1]) >= c.theta2_bounds[1] - 1e-7):
        tags.append("forearm folded against the θ2 limit")
    if c.ground:
        arm = problem.arm
        inner = r.x[1:-1, :2]
        if np.any(arm.elbow_position(inner)[:, 1] <= c.ground_margin + 1e-7):
            tags.append("elbow on the ground")
        if np.any(arm.ee_position(inner)[:, 1] <= c.ground_margin + 1e-7):
            tags.append("end effector on the ground")
    return ", ".join(tags) if tags else "free of the limits"


def solve_pose(problem: Problem, solve_joint: Any, multistart: bool = True) -> Result:
    """Solve a problem with pose boundary conditions as its family of joint-space problems.

    ``solve_joint(problem, guess)`` solves one joint-space problem; with ``multistart`` every
    nonconvex branch is started from each of :func:`guesses`, else from the direct guess only. Returns the best branch's
    result with ``extra["branches"]`` (one entry per IK combination, each with its status,
    objective, path class and the guesses tried) or, with no IK combination, status
    ``infeasible`` and ``extra["infeasibility"]``.
    """
    t0 = time.perf_counter()
    arm = problem.arm
    ends = []
    for bc, end in ((problem.start, "start"), (problem.goal, "goal")):
        if isinstance(bc, PoseBC):
            ends.append(compile_pose(arm, bc, end))
        else:
            assert isinstance(bc, JointBC)
            sol = IKSolution(bc.theta, float(wrap_angle(sum(bc.theta))), "given")
            ends.append(PoseOptions(end, PoseBC(*arm.fk(bc.theta)), (sol,), None))
    reasons = [e.infeasibility for e in ends if e.infeasibility is not None]
    if reasons:
        n = problem.N
        msg = "; ".join(r["reason"] for r in reasons)
        return Result(problem=problem.name, status=Status.INFEASIBLE, message=f"proved by inverse kinematics: {msg}",
                      t=np.linspace(0.0, problem.T, n + 1), x=np.full((n + 1, 4), np.nan),
                      u=np.full((n, 2), np.nan), objective=math.nan, T=problem.T, N=n,
                      control=problem.control.value, solver="ik", iterations=0,
                      solve_time_s=time.perf_counter() - t0,
                      extra={"method": "ik", "infeasibility": reasons[0] if len(reasons) == 1 else reasons,
                             "branches": []})
    start_opts, goal_opts = ends
    branches: list[dict[str, Any]] = []
    best: Result | None = None
    for s in start_opts.solutions:
        for g in goal_opts.solutions:
            entry: dict[str, Any] = {"start_branch": s.elbow, "goal_branch": g.elbow,
                                     "theta0": list(s.theta), "thetaf": list(g.theta),
                                     "goal_yaw": g.yaw}
            try:
                sub = problem.replace(start=JointBC(s.theta, problem.start.dtheta, label="theta0"),
                                      goal=JointBC(g.theta, problem.goal.dtheta, label="thetaf"))
            except InvalidParameterError as exc:
                entry.update(status=Status.INFEASIBLE.value, objective=None, guesses_tried=0,
                             reason=f"this IK combination violates a constraint at its end: {exc}")
                branches.append(entry)
                continue
            tried = []
            chosen: Result | None = None
            # a convex branch (acceleration control, no ground) is one QP: its optimum is global
            starts = guesses(sub) if sub.nonconvex_parts() else [("qp", None, None)]
            if not multistart:
                starts = starts[:1]
            for name, gx, gu in starts:
                res = solve_joint(sub, None if gx is None else (gx, gu))
                tried.append({"guess": name, "status": res.status.value,
                              "objective": res.objective if res.status is Status.OPTIMAL else None,
                              "iterations": res.iterations})
                if res.status is Status.OPTIMAL and (chosen is None or res.objective < chosen.objective):
                    chosen = res
            entry.update(guesses_tried=len(tried), guesses=tried,
                         status=(chosen.status.value if chosen is not None else tried[-1]["status"]),
                         objective=(chosen.objective if chosen is not None else None),
                         path_class=_path_class(sub, chosen) if chosen is not None else "n/a")
            branches.append(entry)
            if chosen is not None and (best is None or chosen.objective < best.objective):
                best = chosen
    elapsed = time.perf_counter() - t0
    if best is None:
        n = problem.N
        statuses = {b["status"] for b in branches}
        status = Status.INFEASIBLE if statuses == {Status.INFEASIBLE.value} else Status.MAX_ITERATIONS
        return Result(problem=problem.name, status=status,
                      message="no IK combination gave an optimal, verified trajectory",
                      t=np.linspace(0.0, problem.T, n + 1), x=np.full((n + 1, 4), np.nan),
                      u=np.full((n, 2), np.nan), objective=math.nan, T=problem.T, N=n,
                      control=problem.control.value, solver="ik+scp", iterations=0, solve_time_s=elapsed,
                      extra={"method": "ik+scp", "branches": branches})
    extra = dict(best.extra)
    extra.update(method="ik+scp", branches=branches)
    total_solves = sum(g["iterations"] for b in branches for g in b.get("guesses", []))
    return Result(problem=problem.name, status=best.status,
                  message=f"best of {len(branches)} IK combinations ({best.message})",
                  t=best.t, x=best.x, u=best.u, objective=best.objective, T=best.T, N=best.N,
                  control=best.control, solver=best.solver, iterations=total_solves, solve_time_s=elapsed,
                  verification=best.verification, history=best.history, extra=extra)
