"""The report's text: :class:`ReportFacts` computes every number and every claim from the run's
results; :func:`markdown` puts them into sentences. Nothing about a result is typed in here —
only what the seed report wrote (its mistakes are quoted as it stated them)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model.arm import Array
from ..problem.definition import JointBC, PoseBC, Problem
from ..problem.state_space import AccelModel
from ..results.result import Result
from .convexity_verdicts import ConvexityVerdict, PartVerdict

__all__ = ["ReportFacts", "markdown"]

#: what the seed report wrote, quoted in the list of its mistakes
SEED_TYPO_GOAL = (1.0, 0.9)  # θ_terminal of its convexity sections
SEED_TIME_S = 0.75  # its time-optimal answer
SEED_TORQUE_J = 146.9  # its minimum-energy torque answer (≈)


def _fmt(v: Any, digits: int = 10) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _vec(val: Any) -> str:
    if isinstance(val, (list, tuple, np.ndarray)):
        return "[" + ", ".join(f"{t:.4g}" for t in val) + "]"
    return f"{val:.4g}" if isinstance(val, float) else str(val)


def _mat(a: Any) -> str:
    return "[" + "; ".join(" ".join(f"{v:.4g}" for v in row) for row in np.atleast_2d(a)) + "]"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _ms(seconds: float) -> str:
    ms = 1e3 * seconds
    return f"{ms:.2g}" if ms < 10 else f"{ms:.0f}"


def _closed_form(problem: Problem, goal: tuple[float, float] | None = None) -> float:
    """J*_N = 12‖Δθ‖²/T⁴ · N²/(N² − 1) of the rest-to-rest accel QP without active bounds."""
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    d = np.subtract(goal or problem.goal.theta, problem.start.theta)
    n = problem.N
    return 12 * float(d @ d) / problem.T ** 4 * n * n / (n * n - 1)


def _bang_bang(r: Result) -> tuple[list[int], list[float]]:
    """Joints (1-based) whose |θ̈| sits on its limit at every interval, and max |θ̈_i| / limit."""
    amax = r.problem.constraints.amax
    if amax is None:
        return [], []
    frac = [float(np.max(np.abs(r.u[:, i]))) / amax[i] for i in range(2)]
    on = [i + 1 for i in range(2) if np.all(np.abs(np.abs(r.u[:, i]) - amax[i]) <= 1e-9 * amax[i])]
    return on, frac


def _lowest(problem: Problem, x: Array) -> tuple[float, float]:
    """The lowest y of the elbow and of the end effector over the nodes [m]."""
    th = x[:, :2]
    return float(np.min(problem.arm.elbow_position(th)[:, 1])), float(np.min(problem.arm.ee_position(th)[:, 1]))


def _start_description(problem: Problem) -> str:
    """Where the start pose lies: on the workspace boundary, on the ground; its configurations."""
    bc, arm = problem.start, problem.arm
    if not isinstance(bc, PoseBC):
        return "the start is given in joint space"
    ik = arm.ik(bc.x, bc.y)
    r = math.hypot(bc.x, bc.y)
    where = []
    if abs(r - (arm.l1 + arm.l2)) <= 1e-9:
        where.append("on the outer workspace boundary")
    elif abs(r - abs(arm.l1 - arm.l2)) <= 1e-9:
        where.append("on the inner workspace boundary")
    if abs(bc.y) <= 1e-12:
        where.append("on the ground")
    confs = ", ".join(f"θ = {_vec(s.theta)}" for s in ik.solutions)
    n = len(ik.solutions)
    return (f"the start ({bc.x:g}, {bc.y:g}) lies {' and '.join(where) or 'inside the workspace'}: "
            f"{n} configuration{'s' if n != 1 else ''}, {confs}")


def _part(v: ConvexityVerdict, prefix: str) -> PartVerdict | None:
    return next((p for p in v.parts if p.part.startswith(prefix)), None)


@dataclass(frozen=True)
class ReportFacts:
    """Everything the report states, computed from the results of one run."""

    results: dict[str, Result]
    verdicts: dict[str, ConvexityVerdict]
    elapsed_s: float
    j_closed: float  # closed form of the accel QP
    j_seed_typo: float  # the same with the seed's typo goal
    bang_bang: list[int]  # joints of the time-optimal move on their acceleration limit throughout
    accel_fraction: list[float]  # max |θ̈_i| / amax_i of the time-optimal move
    lowest_time: tuple[float, float]  # lowest elbow / end-effector y of the time-optimal move [m]
    start_pose: str  # where the ee-pose start lies
    seed_ground_disagreement: float  # fraction of the (θ1, θ2) square where the seed's form is wrong
    seed_ground_probe: tuple[float, float]  # the seed's and the correct form at θ = [0.2, 1.2]
    start_ground: float  # min(y_elbow, y_ee) at the ee-pose start configuration [m]
    torque_path: str  # the path class of the best torque move found
    straight_flow: float  # flow defect of the straight-line torque answer
    straight_drift: float  # its open-loop drift [rad]

    @classmethod
    def measure(cls, results: dict[str, Result], verdicts: dict[str, ConvexityVerdict],
                elapsed_s: float) -> ReportFacts:
        accel, rT = results["accel"].problem, results["time"]
        arm = accel.arm
        on, frac = _bang_bang(rT)
        g1, g2 = np.meshgrid(np.linspace(-np.pi, np.pi, 201), np.linspace(-np.pi, np.pi, 201))
        seed_ok = -arm.l1 * np.sin(g1) + arm.l2 * np.sin(g1 + g2) < 0  # as the seed wrote it
        true_ok = -arm.l1 * np.sin(g1) - arm.l2 * np.sin(g1 + g2) <= 0
        th = np.array([0.2, 1.2])
        probe = (float(-arm.l1 * np.sin(th[0]) + arm.l2 * np.sin(th.sum())),
                 float(-arm.l1 * np.sin(th[0]) - arm.l2 * np.sin(th.sum())))
        pose_problem = results["ee-pose"].problem
        start = pose_problem.start
        ik0 = arm.ik(start.x, start.y) if isinstance(start, PoseBC) else None
        th0 = np.array(ik0.solutions[0].theta) if ik0 is not None and ik0.solutions else np.zeros(2)
        start_ground = float(min(arm.elbow_position(th0)[1], arm.ee_position(th0)[1]))
        rt, r1 = results.get("torque"), results.get("torque-1")
        path = rt.local_optima[0].path_class if rt is not None and rt.local_optima else "—"
        v1 = r1.verification if r1 is not None else None
        return cls(results, verdicts, elapsed_s, _closed_form(accel), _closed_form(accel, SEED_TYPO_GOAL), on, frac,
                   _lowest(rT.problem, rT.x), _start_description(pose_problem), float(np.mean(seed_ok != true_ok)),
                   probe, start_ground, path, v1.max_flow_defect if v1 else math.nan,
                   v1.open_loop_drift if v1 else math.nan)


def _row(name: str, r: Result) -> str:
    v, cert = r.verification, r.certificate
    cells = [name, r.status.value, _fmt(r.objective), _fmt(r.T), str(r.N), str(r.iterations), _ms(r.solve_time_s),
             _fmt(v.max_dynamics_defect if v else None, 3), _fmt(v.max_constraint_violation if v else None, 3),
             _fmt(v.kkt_residual if v is not None and not math.isnan(v.kkt_residual) else None, 2),
             _fmt(v.max_flow_defect if v else None, 3), _fmt(v.max_refined_violation if v else None, 3),
             _fmt(v.open_loop_drift if v else None, 3), _fmt(cert.lower_bound_s if cert else None),
             _fmt(cert.gap_s if cert else None, 3)]
    return "| " + " | ".join(cells) + " |"


def _numbers(f: ReportFacts) -> str:
    res = f.results
    rows = [("Q2 accel (QP)", "accel"), ("Q2 torque (SCP, global search)", "torque"),
            ("Q2 torque (SCP, one start: the straight line)", "torque-1"),
            ("Q3 time-optimal (relaxation, certified)", "time"), ("Q3 time-optimal (SCP, no shortcut)", "time-scp"),
            (f"Q3' time-optimal, torque limits {_vec(res['time-torque'].problem.constraints.tau_max)} N·m",
             "time-torque"), ("Q5 ee-pose (IK)", "ee-pose"), ("Q5 relaxed, no final yaw (IK + SCP)", "ee-pose-relaxed")]
    head = ("| problem | status | objective | T [s] | N | convex solves | solve [ms] | discrete defect | node violation "
            "| KKT residual | flow defect | refined violation | open-loop drift | T lower bound [s] | gap [s] |\n"
            + "|---" * 15 + "|")
    return (f"## Numbers per problem\n\nObjective: J = (1/T) Σ h‖u_k‖² — mean-square effort, in (rad/s²)² under "
            f"acceleration control and (N·m)² under torque control — or T [s] for the time-optimal rows.\n\n{head}\n"
            + "\n".join(_row(label, res[k]) for label, k in rows)
            + "\n\nDiscrete defect and node violation are gated (≤ 1e-8 for `optimal`), and so is the KKT residual "
            "(≤ 1e-5: the first-order optimality of the transcribed problem, its multipliers recomputed from the "
            "trajectory, not taken from the solver; — for the pose problems, whose IK branches carry their own); "
            "the flow defect (exact "
            "flow from each node under its ZOH control: closed form under acceleration control, RK4 with step doubling to 1e-10 under torque control), the violation on 8 points per interval and "
            "the open-loop drift (one simulation from x0) are reported: the arm is open-loop unstable.\n\n"
            "Columns: *status* — `optimal` only when the verification passed, `infeasible` only with a proof; "
            "*objective* — J as above, or T [s]; *T* — the horizon [s]; *N* — intervals of the grid; *convex "
            "solves* — QPs solved, all starts and IK combinations together; *solve* — wall time of building and "
            "solving [ms], verification excluded; *discrete defect* — max ‖F(x_k, u_k) − x_{k+1}‖∞ with F the "
            "transcription's step [rad, rad/s]; *node violation* — the largest violation of any constraint at the "
            "nodes; *KKT residual* — the scaled first-order residual; *flow defect* — the same as the discrete "
            "defect with the exact flow in place of F; *refined violation* — the largest path-constraint violation "
            "between the nodes; *open-loop drift* — max over the nodes of ‖x(t_k) − x_k‖∞ for one simulation of "
            "the ZOH controls from x0 [rad, rad/s]; *T lower bound* and *gap* — the time-optimal certificate [s] "
            "(— where none is claimed).\n")


def _models(f: ReportFacts) -> str:
    accel = f.results["accel"].problem
    m = AccelModel(accel.arm)
    assert isinstance(accel.start, JointBC)
    th = np.array(accel.start.theta)
    t01, t12, t02 = accel.arm.transforms(th)
    pose0 = accel.arm.fk(th)
    return f"""## Q1 — state-space models

Acceleration control, u = θ̈: ẋ = Ax + Bu, y = Cx + Du with A = {_mat(m.A)}, B = {_mat(m.B)},
C = I4, D = 0 (linear). Torque control, u = τ: ẋ = [θ̇; M(θ)⁻¹(τ − c(θ, θ̇) − g(θ))] (nonlinear),
M, c, g of point masses (`scp_arm/problem/arm.py`); the tests check M ≻ 0, Ṁ − 2C skew, energy
conservation and every Jacobian against finite differences.

## Q4 — forward kinematics

0T1 = {_mat(t01)}, 1T2 = {_mat(t12)}, 0T2 = 0T1·1T2 = {_mat(t02)} at θ = {_vec(th)}; pose
(x, y, yaw) = ({pose0[0]:.6f}, {pose0[1]:.6f}, {pose0[2]:.6f}) with yaw = atan2(T[1,0], T[0,0]).
"""


def _energy(f: ReportFacts, figs: dict[str, str]) -> str:
    ra, rt, r1 = f.results["accel"], f.results["torque"], f.results["torque-1"]
    p = ra.problem
    assert isinstance(p.start, JointBC) and isinstance(p.goal, JointBC)
    vt = rt.verification
    flow = vt.max_flow_defect if vt is not None else math.nan
    drift = vt.open_loop_drift if vt is not None else math.nan
    return f"""## Q2 — minimum-energy moves, θ0 = {_vec(p.start.theta)} → θf = {_vec(p.goal.theta)} rad in T = {p.T:g} s

**Acceleration control** is one convex QP (Clarabel): J = {ra.objective:.12g} ({ra.optimality}); the closed
form 12‖Δθ‖²/T⁴ · N²/(N² − 1) = {f.j_closed:.12g} (gap {abs(ra.objective - f.j_closed) / f.j_closed:.1e}).

![accel]({figs['traj:accel']})

**Torque control** by SCP is not convex and has many local optima. From the straight-line guess
alone (`--starts 1`, the seed report's method) SCP finds J = {r1.objective:.12g} ({r1.iterations} convex
solves). The global search over the arm's path classes screens {rt.start_count} starts at once on smooth
spline paths (Newton on the inverse dynamics, two spline grids, {rt.timings.get("screen", 0.0):.2f} s), refines the
best few and the straight line by SCP ({len(rt.local_solves)} local solves, {rt.iterations} convex solves in all,
{rt.solve_time_s:.1f} s in all){_probed_text(rt)}, and finds J = {rt.objective:.12g}
({rt.optimality or rt.status.value}): {f.torque_path} — {r1.objective / rt.objective:.0f}× less torque energy,
gravity doing the work. It is resolved: {_grid_text(rt)}, the exact flow from every node lands
within {flow:.2e} of the next (flow_tol {rt.problem.flow_tol:g}), and the torques run open loop on the
unstable arm drift by {drift:.3g} rad (the straight-line answer: {f.straight_flow:.2e} and
{f.straight_drift:.3g} rad).

The distinct local optima the search found (best first):

Columns: *J* — the objective of the optimum [(N·m)²], resolved to the problem's flow_tol, or "≈ … (not
resolved)" for an optimum the search explored on its looser grid (flow_tol 1e-3) and did not resolve,
being far above the best; *path class* — where the upper arm goes relative to hanging and what the
elbow does; *local solves* — how many of the search's SCP runs (the straight line, the refined
screened paths and, where they ran, the probes) ended there.

| J | path class | local solves that reached it |
|---|---|---|
{chr(10).join(f"| {_optimum_value(o)} | {_cell(o.path_class)} | {len(o.starts)} |" for o in rt.local_optima[:10])}

![torque, best found]({figs['traj:torque']})

![torque, straight-line start]({figs['traj:torque-1']})
"""


def _time(f: ReportFacts, figs: dict[str, str]) -> str:
    rT, rS, rTq = f.results["time"], f.results["time-scp"], f.results["time-torque"]
    cert = rT.certificate
    assert cert is not None and cert.lower_bound_s is not None and cert.gap_s is not None
    c = rT.problem.constraints
    joints = " and ".join(f"joint {j}" for j in f.bang_bang) or "no joint"
    slack = ", ".join(f"joint {i + 1} uses at most {100 * fr:.1f} % of its limit" for i, fr in enumerate(f.accel_fraction)
                      if i + 1 not in f.bang_bang)
    ground = ("inactive" if min(f.lowest_time) > c.ground_margin + 1e-9 else "active")
    return f"""## Q3 — time-optimal move, |θ̈_i| ≤ {_vec(c.amax)} rad/s², ground and self-collision (margin {c.theta2_margin:g})

T = {rT.T:.12g} s; the convex relaxation without the ground constraints gives the lower bound
T ≥ max_i 2√(|Δθ_i|/a_max) = {cert.lower_bound_s:.12g} s; gap {cert.gap_s:.2e} s —
{'globally optimal' if cert.globally_optimal else 'optimality not certified'} (method: {rT.method}).
On the returned move {joints} sits on its acceleration limit at every interval (bang-bang){'; ' + slack if slack else ''}.
The ground constraints are {ground} (lowest elbow y = {f.lowest_time[0]:.4g} m, lowest end-effector y =
{f.lowest_time[1]:.4g} m). The same problem by SCP ({rS.method}: the same transcription in the variables
(θ, Tθ̇, T²) and T²θ̈, with linear dynamics; `scp_arm/docs/problem.md`), started from the usual guesses and not told
about the relaxation: T = {rS.T:.12g} s after {rS.iterations} convex solves (difference {rS.T - rT.T:.1e} s).

![time]({figs['traj:time']})

![feasible region]({figs['region']})

Beyond the report: with torque limits |τ_i| ≤ {_vec(rTq.problem.constraints.tau_max)} N·m instead (N = {rTq.N}),
T = {rTq.T:.10g} s ({rTq.status.value}, {rTq.optimality}; no closed-form lower bound is claimed under torque
limits). {_other_optima(rTq, "T", "s")}

![time, torque limits]({figs['traj:time-torque']})
"""


def _branch_row(b: Any) -> str:
    solved = [s for s in b.starts if s.stage != "screen"]
    starts = ", ".join(f"{s.guess} {_fmt(s.objective, 12)}" for s in solved)
    head = f"{b.start_count} starts ({b.solved_count} solved by SCP)"  # as the CLI's branch lines count them
    return (f"| {b.start_branch} → {b.goal_branch} | θf = {_vec(b.thetaf)} | {b.status.value} | {_fmt(b.objective)} "
            f"| {head}: {starts} | {_cell(b.reason or b.path_class)} |")


def _optimum_value(o: Any) -> str:
    """A local optimum's objective as the report's table shows it (an unresolved one says so)."""
    return f"{o.objective:.10g}" if o.resolved else f"≈ {o.objective:.5g} (not resolved)"


def _probed_text(r: Result) -> str:
    """What the search's probes did, for the Q2 paragraph ("" when they did not run)."""
    probes = [x for x in r.starts if x.guess.endswith("(probe)")]
    if not probes:
        return ""
    return (f"; its best refined optimum came out below the cheapest screened cost (the splines do not follow "
            f"the fastest optima), so it did not trust the screen's ranking and probed every start as well "
            f"({len(probes)} probe runs, the cheapest solved in full)")


def _grid_text(r: Any) -> str:
    """The RK4 substeps a resolved result was solved on, in words."""
    sub = r.problem.substeps
    if isinstance(sub, tuple):
        return f"{min(sub)}–{max(sub)} RK4 substeps per interval ({sum(sub)} in all, from the error estimate)"
    return f"{sub} RK4 substep{'s' if sub != 1 else ''} per interval"


def _other_optima(r: Any, symbol: str, unit: str) -> str:
    """A sentence on the other local optima a search found (none: say so)."""
    others = list(r.local_optima[1:])
    if not others:
        return f"Every start of the search that converged reached this optimum ({len(r.local_solves)} local solves)."
    return (f"The search's {len(r.local_solves)} local solves found {len(r.local_optima)} distinct local optima: the others at "
            f"{symbol} = " + ", ".join(f"{o.objective:.6g}" if o.resolved else f"≈ {o.objective:.4g}" for o in others[:6])
            + (" …" if len(others) > 6 else "") + f" {unit}" + (" (≈: not resolved)" if any(not o.resolved for o in others)
                                                                else "") + ".")


def _branch_optima(r: Any) -> str:
    """Which IK combinations' starts ended at different local optima."""
    parts = []
    for b in r.branches:
        js = sorted({round(s.objective, 6) for s in b.starts if s.objective is not None and s.stage == "scp"})
        if len(js) > 1:
            parts.append(f"{b.start_branch} → {b.goal_branch}: J = " + ", ".join(f"{j:.6g}" for j in js))
    if not parts:
        return "Within each IK combination, every start that converged reached the same optimum."
    return "Other local optima, where the starts of one IK combination disagreed: " + "; ".join(parts) + "."


def _pose(f: ReportFacts, figs: dict[str, str]) -> str:
    rq, rr = f.results["ee-pose"], f.results["ee-pose-relaxed"]
    p = rq.problem
    assert isinstance(p.start, PoseBC) and isinstance(p.goal, PoseBC)
    proof = rq.infeasibility[0].reason if rq.infeasibility else "—"
    starts = {len({s.guess for s in b.starts}) for b in rr.branches}
    return f"""## Q5 — end-effector pose ({p.start.x:g}, {p.start.y:g}, {_fmt(p.start.yaw)}) → ({p.goal.x:g}, {p.goal.y:g}, {_fmt(p.goal.yaw)})

Status **{rq.status.value}**, proved by inverse kinematics: {proof}. {f.start_pose[0].upper() + f.start_pose[1:]}.

![pose analysis]({figs['pose']})

Without the final yaw, every IK combination is solved ({' or '.join(str(s) for s in sorted(starts))} deterministic
initial guesses each) and the best is returned: J = {rr.objective:.10g} ({rr.optimality or rr.status.value}).

Columns: *branch* — the elbow configuration at the start → at the goal; *goal configuration* — its joint
angles [rad]; *best J* — the best optimum of the combination [(N·m)²]; *guesses* — how many starts were
screened and how many SCP runs (the straight line and the refined screened paths) solved, with the J each run
reached (— where it did not converge); *path* — the class of the best path, or why none is optimal.

| branch | goal configuration | status | best J | guesses (J per SCP run) | path |
|---|---|---|---|---|---|
{chr(10).join(_branch_row(b) for b in rr.branches)}

{_branch_optima(rr)}

![relaxed ee-pose]({figs['traj:ee-pose-relaxed']})
"""


def _verdict_md(title: str, v: ConvexityVerdict) -> str:
    lines = [f"**{title}: {'convex' if v.convex else 'NOT convex'}**", "",
             "| part | kind | verdict | reason | certificate (checked numbers) |", "|---|---|---|---|---|"]
    for p in v.parts:
        cert = ""
        if p.certificate is not None:
            c = p.certificate
            nums = {k: val for k, val in c.items() if isinstance(val, (int, float)) or
                    (isinstance(val, list) and len(val) <= 2 and all(isinstance(t, (int, float)) for t in val))}
            cert = "; ".join(f"{k} = {_vec(val)}" for k, val in nums.items()) + f" — {c['statement']}"
        lines.append(f"| {_cell(p.part)} | {p.kind} | {p.verdict} | {_cell(p.reason)} | {_cell(cert)} |")
    lines += [f"\n_{n}_" for n in v.notes]
    return "\n".join(lines)


def _convexity(f: ReportFacts) -> str:
    body = "\n".join(_verdict_md(k, v) + "\n" for k, v in f.verdicts.items())
    return (f"## Convexity, decided by the program\n\n{body}\nEach certificate is re-evaluated independently in "
            "the tests: the two points satisfy the constraint, the midpoint does not.\n")


def _mistakes(f: ReportFacts) -> str:
    rT, ra, rt, r1 = f.results["time"], f.results["accel"], f.results["torque"], f.results["torque-1"]
    dyn = _part(f.verdicts["torque"], "dynamics")
    ground = _part(f.verdicts["time"], "y_elbow")
    pose = _part(f.verdicts["ee-pose-relaxed"], "goal pose")
    assert dyn is not None and dyn.certificate is not None and ground is not None and ground.certificate is not None
    dc, gc = dyn.certificate, ground.certificate
    bound = rT.certificate.lower_bound_s if rT.certificate is not None else None
    exact = math.nan if bound is None else bound
    pose_txt = ("" if pose is None or pose.certificate is None else
                f"Pose-equality certificate: the IK branches {_vec(pose.certificate['a'])} and "
                f"{_vec(pose.certificate['b'])} reach the goal position; their midpoint misses by "
                f"{pose.certificate['error_midpoint']:.4f} m.")
    return f"""## Mistakes in the seed report, and what the program found

1. *The torque-controlled problem is called convex.* Verdict: **{'convex' if f.verdicts['torque'].convex else 'not convex'}** —
   two trajectories satisfying the RK4 dynamics (defects {dc['defect_a']:.1e}, {dc['defect_b']:.1e}) whose
   average has defect {dc['defect_average']:.3g}. The objective alone is convex.
2. *θ_terminal = {list(SEED_TYPO_GOAL)} in the convexity sections.* The problems use the goal of the presets; all
   results here do. (With the typo the acceleration optimum would be {f.j_seed_typo:.6g} instead of {ra.objective:.6g}.)
3. *The duplicate `theta2_ddot <= 10`* is harmless. *The written end-effector ground constraint
   −l1 sin θ1 + l2 sin(θ1 + θ2) < 0 has a sign error*: the correct −l1 sin θ1 − l2 sin(θ1 + θ2) ≤ 0
   disagrees with it on {100 * f.seed_ground_disagreement:.1f} % of the (θ1, θ2) square; at θ = [0.2, 1.2] the
   written form gives {f.seed_ground_probe[0]:+.4f} (violated) where the correct one gives {f.seed_ground_probe[1]:+.4f} (feasible).
4. *Strict inequalities (y > 0, |θ2| < π)* cannot be enforced and make the ee-pose start infeasible:
   there min(y_elbow, y_ee) = {f.start_ground:g}. The program uses y ≥ margin with margin
   {f.results['ee-pose'].problem.constraints.ground_margin:g}, under which the start is feasible.
5. *"{SEED_TIME_S} s"* for the time-optimal move: the program finds T = {rT.T:.10f} s, equal to the exact
   bound {exact:.10f} s to {abs(rT.T - exact):.1e}.
6. *J ≈ {SEED_TORQUE_J} for the torque move is called the minimum.* It is the local optimum the straight-line
   guess leads to (this run: J = {r1.objective:.10g} from that start alone); the problem has many local optima
   ({len(rt.local_optima)} distinct ones found here), and the search finds J = {rt.objective:.10g}
   ({rt.optimality}), {r1.objective / rt.objective:.0f}× less: {f.torque_path}. A minimum from one initial
   guess is not a minimum.

Ground-constraint certificate (the feasible-region figure): a = {_vec(gc['a'])} (g = {gc['g_a']:+.4f}),
b = {_vec(gc['b'])} (g = {gc['g_b']:+.4f}), midpoint g = {gc['g_midpoint']:+.4f}.
{pose_txt}
"""


def _motion(figs: dict[str, str]) -> str:
    conv = "\n".join(f"![SCP convergence, {k.split(':', 1)[1]}]({v})" for k, v in figs.items() if k.startswith("conv:"))
    snaps = "\n".join(
        f"| {k.split(':', 1)[1]} | ![{k}]({v}) | "
        + (f"![{k}]({figs['anim:' + k.split(':', 1)[1]]})" if "anim:" + k.split(":", 1)[1] in figs else "") + " |"
        for k, v in figs.items() if k.startswith("snap:"))
    return f"## SCP convergence\n\n{conv}\n\n## The arm in motion\n\n| problem | snapshots | animation |\n|---|---|---|\n{snaps}\n"


def markdown(f: ReportFacts, figs: dict[str, str]) -> str:
    """The whole report.md for the facts of one run and its figure files."""
    arm = f.results["accel"].problem.arm
    head = f"""# Optimal control of a 2R arm by convex optimisation — regenerated report

Generated by `scp-arm report` in {f.elapsed_s:.1f} s. Every number below was measured in that run
(`results.json` holds them all), except the sections at the end marked "carried over": those are
the outputs of their own slow commands, with the date of their last run. The problems are stated
in `scp-arm docs problem`; "the seed report" is the Rockit/IPOPT study of the same five questions
that this toolkit re-does (not part of the package; quoted where it is corrected). Arm:
{arm.describe()}; point masses at
the link ends; N = {f.results['accel'].N} intervals unless stated, ZOH controls, exact ZOH under acceleration
control; under torque control the arm's exact flow between the nodes, resolved to 1e-6 by RK4
substeps per interval (rows on the raw grid of one RK4 step per interval say so); constraints at
every node.
"""
    return "\n".join([head, _numbers(f), _models(f), _energy(f, figs), _time(f, figs), _pose(f, figs),
                      _convexity(f), _mistakes(f), _motion(figs)])
