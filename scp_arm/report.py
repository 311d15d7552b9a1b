"""``scp-arm report``: regenerate the report folder from nothing — every figure, table and number.

Everything is measured in this run; nothing is typed in. The folder is written to a
temporary sibling and moved into place at the end, so a failed run leaves the previous
report intact.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .analysis import ConvexityVerdict, analyse
from .model import AccelModel, Arm
from .problem import Constraints, ControlMode, PoseBC, preset
from .result import Result, Status
from .scp import SCPSettings
from .solve import solve

__all__ = ["ReportSummary", "build_report"]


@dataclass(frozen=True)
class ReportSummary:
    out: Path
    files: tuple[str, ...]
    seconds: float


def _fmt(v: Any, digits: int = 10) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _row(name: str, r: Result) -> str:
    v = r.verification
    cert = r.extra.get("certificate") or {}
    return (f"| {name} | {r.status.value} | {_fmt(r.objective)} | {_fmt(r.T)} | {r.N} | {r.iterations} | "
            f"{_ms(r.solve_time_s)} | {_fmt(v.max_dynamics_defect if v else None, 3)} | "
            f"{_fmt(v.max_constraint_violation if v else None, 3)} | {_fmt(v.max_flow_defect if v else None, 3)} | "
            f"{_fmt(v.max_refined_violation if v else None, 3)} | {_fmt(v.open_loop_drift if v else None, 3)} | "
            f"{_fmt(cert.get('lower_bound_s'))} | {_fmt(cert.get('gap_s'), 3)} |")


def _ms(seconds: float) -> str:
    ms = 1e3 * seconds
    return f"{ms:.2g}" if ms < 10 else f"{ms:.0f}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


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
    for n in v.notes:
        lines.append(f"\n_{n}_")
    return "\n".join(lines)


def _vec(val: Any) -> str:
    if isinstance(val, list):
        return "[" + ", ".join(f"{t:.4g}" for t in val) + "]"
    return f"{val:.4g}" if isinstance(val, float) else str(val)


def build_report(out: str | os.PathLike[str] = "report", *, N: int = 100, gif: bool = True,
                 log: Callable[[str], None] | None = None) -> ReportSummary:
    """Solve every problem, analyse convexity, draw every figure, write ``out/report.md``."""
    from .plotting import (
        plot_convergence,
        plot_feasible_region,
        plot_pose_analysis,
        plot_snapshots,
        plot_trajectory,
        save_animation,
        save_figure,
    )

    t_start = time.perf_counter()
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    os.chmod(tmp, 0o755)
    say = log or (lambda _m: None)
    try:
        arm = Arm()
        n_small = max(N // 2, 10)
        problems = {
            "accel": preset("accel", N=N),
            "torque": preset("torque", N=N),
            "time": preset("time", N=N),
            "time-torque": preset("time", N=n_small, control=ControlMode.TORQUE,
                                  constraints=Constraints(theta2_margin=0.01, ground=True, tau_max=(30.0, 30.0))),
            "ee-pose": preset("ee-pose", N=N),
            "ee-pose-relaxed": preset("ee-pose", N=N, goal=PoseBC(0.4, 0.4, None, label="posef")),
        }
        results: dict[str, Result] = {}
        for name, prob in problems.items():
            say(f"solving {name} (N = {prob.N}) ...")
            results[name] = solve(prob)
        say("solving time by SCP as well (no relaxation shortcut) ...")
        results["time-scp"] = solve(problems["time"], scp_settings=SCPSettings(relaxation_first=False))
        verdicts = {name: analyse(problems[name]) for name in ("accel", "torque", "time", "ee-pose",
                                                                 "ee-pose-relaxed")}
        files: list[str] = []

        def fig(name: str, figure: Any) -> str:
            save_figure(figure, tmp / name)
            files.append(name)
            return name

        say("drawing figures ...")
        f_accel = fig("fig_accel.png", plot_trajectory(results["accel"], problems["accel"]))
        f_torque = fig("fig_torque.png", plot_trajectory(results["torque"], problems["torque"]))
        f_time = fig("fig_time.png", plot_trajectory(results["time"], problems["time"]))
        f_time_tq = fig("fig_time_torque.png", plot_trajectory(results["time-torque"], problems["time-torque"]))
        f_ee = fig("fig_ee_relaxed.png", plot_trajectory(results["ee-pose-relaxed"], problems["ee-pose-relaxed"]))
        ground_part = next(p for p in verdicts["time"].parts if p.part.startswith("y_elbow"))
        f_region = fig("fig_feasible_region.png", plot_feasible_region(
            arm, problems["time"].constraints.theta2_bounds, ground_part.certificate, results["time"].x))
        f_pose = fig("fig_pose_analysis.png", plot_pose_analysis(arm, (0.8, 0.0, 0.0), (0.4, 0.4, 1.8)))
        conv = {k.removesuffix("-scp"): fig(f"fig_convergence_{k.removesuffix('-scp')}.png", plot_convergence(results[k]))
                for k in ("torque", "time-scp", "time-torque", "ee-pose-relaxed") if results[k].history}
        snaps, anims = {}, {}
        for k in ("accel", "torque", "time", "ee-pose-relaxed"):
            if results[k].status is Status.OPTIMAL:
                snaps[k] = fig(f"snapshots_{k}.png", plot_snapshots(results[k], arm))
                if gif:
                    save_animation(results[k], arm, tmp / f"anim_{k}.gif")
                    files.append(f"anim_{k}.gif")
                    anims[k] = f"anim_{k}.gif"
        say("writing report.md ...")
        text = _markdown(arm, problems, results, verdicts, f_accel, f_torque, f_time, f_time_tq, f_ee,
                         f_region, f_pose, conv, snaps, anims, time.perf_counter() - t_start)
        (tmp / "report.md").write_text(text, encoding="utf-8")
        files.append("report.md")
        numbers = {k: {kk: vv for kk, vv in r.to_dict().items() if kk not in ("t", "x", "u", "history")}
                   for k, r in results.items()}
        numbers["convexity"] = {k: v.to_dict() for k, v in verdicts.items()}
        (tmp / "results.json").write_text(json.dumps(_clean(numbers), indent=1, allow_nan=False), encoding="utf-8")
        files.append("results.json")
        # the benchmark is its own (slow) command: carry its files over from the previous report
        bench_md = out / "bench.md"
        if bench_md.exists():
            for name in ("bench.md", "bench_scaling.png"):
                if (out / name).exists():
                    shutil.copy2(out / name, tmp / name)
                    files.append(name)
            body = bench_md.read_text(encoding="utf-8").split("\n", 1)[1]
            with (tmp / "report.md").open("a", encoding="utf-8") as fh:
                fh.write("\n## Speed (from `scp-arm bench`, carried over from its last run)\n" + body)
        # swap into place: the previous report survives until the new one is complete
        backup = None
        if out.exists():
            backup = out.parent / f".{out.name}-old-{os.getpid()}"
            os.replace(out, backup)
        os.replace(tmp, out)
        if backup is not None:
            shutil.rmtree(backup, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReportSummary(out, tuple(sorted(files)), time.perf_counter() - t_start)


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (np.floating, np.integer)):
        return _clean(obj.item())
    return obj


def _markdown(arm: Arm, problems: dict, results: dict[str, Result], verdicts: dict, f_accel: str, f_torque: str,
              f_time: str, f_time_tq: str, f_ee: str, f_region: str, f_pose: str, conv: dict, snaps: dict,
              anims: dict, elapsed: float) -> str:
    ra, rt, rT, rTq, rq5, rr = (results[k] for k in ("accel", "torque", "time", "time-torque", "ee-pose",
                                                      "ee-pose-relaxed"))
    vt = rt.verification
    flow_t = vt.max_flow_defect if vt is not None else math.nan
    drift_t = vt.open_loop_drift if vt is not None else math.nan
    n = ra.N
    d = np.array([0.9, 1.4])
    j_closed = 12 * float(d @ d) / 16 * n * n / (n * n - 1)
    m = AccelModel(arm)
    t01, t12, t02 = arm.transforms(np.array([0.1, 0.5]))
    pose0 = arm.fk(np.array([0.1, 0.5]))
    q5 = rq5.extra.get("infeasibility", {})
    cert_T = rT.extra["certificate"]
    torque_dyn = next(p for p in verdicts["torque"].parts if p.part == "dynamics")
    ground = next(p for p in verdicts["time"].parts if p.part.startswith("y_elbow")).certificate
    pose_cert = next((p for p in verdicts["ee-pose-relaxed"].parts if p.part.startswith("goal pose")), None)
    typo = np.array([0.9, 0.4])
    j_typo = 12 * float(typo @ typo) / 16 * n * n / (n * n - 1)
    # the seed's written end-effector ground constraint vs the correct one, over the (θ1, θ2) square
    g1, g2 = np.meshgrid(np.linspace(-np.pi, np.pi, 201), np.linspace(-np.pi, np.pi, 201))
    seed_ok = -arm.l1 * np.sin(g1) + arm.l2 * np.sin(g1 + g2) < 0
    true_ok = -arm.l1 * np.sin(g1) - arm.l2 * np.sin(g1 + g2) <= 0
    disagree = float(np.mean(seed_ok != true_ok))
    th_probe = np.array([0.2, 1.2])
    seed_val = -arm.l1 * np.sin(th_probe[0]) + arm.l2 * np.sin(th_probe.sum())
    true_val = -arm.l1 * np.sin(th_probe[0]) - arm.l2 * np.sin(th_probe.sum())
    start_g = float(min(arm.elbow_position(np.zeros(2))[1], arm.ee_position(np.zeros(2))[1]))
    branches = rr.extra.get("branches", [])

    def mat(a: Any) -> str:
        return "[" + "; ".join(" ".join(f"{v:.4g}" for v in row) for row in np.atleast_2d(a)) + "]"

    br_rows = "\n".join(
        f"| {b['start_branch']} → {b['goal_branch']} | θf = {_vec(b['thetaf'])} | {b['status']} | "
        f"{_fmt(b.get('objective'))} | {b.get('guesses_tried', 0)}: "
        + ", ".join(f"{g['guess']} {_fmt(g['objective'], 12)}" for g in b.get("guesses", []))
        + f" | {b.get('path_class', b.get('reason', ''))} |" for b in branches)
    conv_md = "\n".join(f"![SCP convergence, {k}]({v})" for k, v in conv.items())
    snap_md = "\n".join(f"| {k} | ![{k}]({v}) | {('![' + k + '](' + anims[k] + ')') if k in anims else ''} |"
                        for k, v in snaps.items())
    return f"""# Optimal control of a 2R arm by convex optimisation — regenerated report

Generated by `scp-arm report` in {elapsed:.1f} s. Every number below was measured in that run
(`results.json` holds them all); nothing is typed in. Arm: m1 = {arm.m1:g} kg, m2 = {arm.m2:g} kg,
l1 = {arm.l1:g} m, l2 = {arm.l2:g} m, g = {arm.g:g} m/s²; point masses at the link ends; N = {n}
intervals unless stated, ZOH controls, exact ZOH (acceleration control) or one RK4 step per interval
(torque control), constraints at every node.

## Numbers per problem

| problem | status | objective | T [s] | N | convex solves | solve [ms] | discrete defect | node violation | flow defect | refined violation | open-loop drift | T lower bound [s] | gap [s] |
|---|---|---|---|---|---|---|---|---|---|---|---|---|---|
{_row("Q2 accel (QP)", ra)}
{_row("Q2 torque (SCP)", rt)}
{_row("Q3 time-optimal (relaxation, certified)", rT)}
{_row("Q3 time-optimal (SCP, no shortcut)", results["time-scp"])}
{_row("Q3' time-optimal, torque limits 30 N·m", rTq)}
{_row("Q5 ee-pose (IK)", rq5)}
{_row("Q5 relaxed, no final yaw (IK + SCP)", rr)}

Discrete defect and node violation are gated (≤ 1e-8 for `optimal`); the flow defect (exact
`solve_ivp` flow from each node under its ZOH control), the violation on 8 points per interval
and the open-loop drift (one simulation from x0) are reported: the arm is open-loop unstable.

## Q1 — state-space models

Acceleration control, u = θ̈: ẋ = Ax + Bu, y = Cx + Du with A = {mat(m.A)}, B = {mat(m.B)},
C = I4, D = 0 (linear). Torque control, u = τ: ẋ = [θ̇; M(θ)⁻¹(τ − c(θ, θ̇) − g(θ))] (nonlinear),
M, c, g of point masses (`scp_arm/model.py`); the tests check M ≻ 0, Ṁ − 2C skew, energy
conservation and every Jacobian against finite differences.

## Q2 — minimum-energy moves, θ0 = [0.1, 0.5] → θf = [1.0, 1.9] rad in T = 2 s

**Acceleration control** is one convex QP (Clarabel): J = {ra.objective:.12g}; the closed form
12‖Δθ‖²/T⁴ · N²/(N² − 1) = {j_closed:.12g} (gap {abs(ra.objective - j_closed) / j_closed:.1e}); the
continuous limit is 2.0775.

![accel]({f_accel})

**Torque control** by SCP: J = {rt.objective:.12g} after {rt.iterations} convex solves
({rt.message}). The flow defect {flow_t:.2e} and the open-loop drift
{drift_t:.3g} rad are the price of one RK4 step per interval on an
unstable arm.

![torque]({f_torque})

## Q3 — time-optimal move, |θ̈_i| ≤ 10 rad/s², ground and self-collision (margin 0.01)

T = {rT.T:.12g} s; the convex relaxation without the ground constraints gives the lower bound
T ≥ max_i 2√(|Δθ_i|/a_max) = {cert_T['lower_bound_s']:.12g} s; gap {cert_T['gap_s']:.2e} s —
{'globally optimal' if cert_T['globally_optimal'] else 'optimality not certified'}
(method: {rT.extra.get('method')}). Joint 2 is bang-bang; joint 1 has slack. The same problem by SCP on (h, x, u), started
from the usual guess and not told about the relaxation: T = {results["time-scp"].T:.12g} s after
{results["time-scp"].iterations} convex solves (difference {results["time-scp"].T - rT.T:.1e} s).

![time]({f_time})

![feasible region]({f_region})

Beyond the report: with torque limits |τ_i| ≤ 30 N·m instead (N = {rTq.N}), T = {rTq.T:.10g} s
({rTq.status.value}; no closed-form lower bound is claimed under torque limits).

![time, torque limits]({f_time_tq})

## Q4 — forward kinematics

0T1 = {mat(t01)}, 1T2 = {mat(t12)}, 0T2 = 0T1·1T2 = {mat(t02)} at θ = [0.1, 0.5]; pose
(x, y, yaw) = ({pose0[0]:.6f}, {pose0[1]:.6f}, {pose0[2]:.6f}) with yaw = atan2(T[1,0], T[0,0]).

## Q5 — end-effector pose (0.8, 0, 0) → (0.4, 0.4, 1.8)

Status **{rq5.status.value}**, proved by inverse kinematics: {q5.get('reason', '—')}. The start
(0.8, 0) lies on the outer workspace boundary and on the ground: one configuration, θ = [0, 0].

![pose analysis]({f_pose})

Without the final yaw, every IK combination is solved (three deterministic initial guesses
each) and the best is returned: J = {rr.objective:.10g}.

| branch | goal configuration | status | best J | guesses (J per guess) | path |
|---|---|---|---|---|---|
{br_rows}

![relaxed ee-pose]({f_ee})

## Convexity, decided by the program

{chr(10).join(_verdict_md(k, verdicts[k]) + chr(10) for k in verdicts)}

Each certificate is re-evaluated independently in the tests: the two points satisfy the
constraint, the midpoint does not.

## Mistakes in the seed report, and what the program found

1. *The torque-controlled problem is called convex.* Verdict: **{'convex' if verdicts['torque'].convex else 'not convex'}** —
   two trajectories satisfying the RK4 dynamics (defects {torque_dyn.certificate['defect_a']:.1e},
   {torque_dyn.certificate['defect_b']:.1e}) whose average has defect {torque_dyn.certificate['defect_average']:.3g}.
   The objective alone is convex.
2. *θ_terminal = [1.0, 0.9] in the convexity sections.* The problems use [1.0, 1.9]; all results
   here do. (With [1.0, 0.9] the acceleration optimum would be {j_typo:.6g} instead of {ra.objective:.6g}.)
3. *The duplicate `theta2_ddot <= 10`* is harmless. *The written end-effector ground constraint
   −l1 sin θ1 + l2 sin(θ1 + θ2) < 0 has a sign error*: the correct −l1 sin θ1 − l2 sin(θ1 + θ2) ≤ 0
   disagrees with it on {100 * disagree:.1f} % of the (θ1, θ2) square; at θ = [0.2, 1.2] the
   written form gives {seed_val:+.4f} (violated) where the correct one gives {true_val:+.4f} (feasible).
4. *Strict inequalities (y > 0, |θ2| < π)* cannot be enforced and make the ee-pose start infeasible:
   at θ = [0, 0] min(y_elbow, y_ee) = {start_g:g}. The program uses y ≥ margin with margin 0, under
   which the start is feasible.
5. *"0.75 s"* for the time-optimal move: the program finds T = {rT.T:.10f} s, equal to the exact
   2√(1.4/10) = {2 * math.sqrt(0.14):.10f} s to {abs(rT.T - 2 * math.sqrt(0.14)):.1e}.

Ground-constraint certificate of Figure 1.5: a = {_vec(ground['a'])} (g = {ground['g_a']:+.4f}),
b = {_vec(ground['b'])} (g = {ground['g_b']:+.4f}), midpoint g = {ground['g_midpoint']:+.4f}.
{'' if pose_cert is None or pose_cert.certificate is None else f"Pose-equality certificate: the IK branches {_vec(pose_cert.certificate['a'])} and {_vec(pose_cert.certificate['b'])} reach (0.4, 0.4); their midpoint misses by {pose_cert.certificate['error_midpoint']:.4f} m."}

## SCP convergence

{conv_md}

## The arm in motion

| problem | snapshots | animation |
|---|---|---|
{snap_md}
"""
