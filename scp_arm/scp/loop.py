"""The SCP loop (SCvx style) as named steps over one :class:`~scp_arm.scp.state.Run` record.

Per iteration: choose the QP Hessian, solve the smallest QP variant that gives the SCvx step,
read the prediction and the multipliers, stop if z̄ is stationary and feasible, else try the
step (with a second-order correction when it is rejected), accept or reject it, polish near the
solution, update the radius, record.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..status import IterationRecord, Status
from .acceptance import Prediction, Verdict, correction_shift, judge, update_filter, update_radius
from .active_set import ActiveSetBackend
from .backend import QPSolution, answered_by, count_key
from .convexify import HessianChoice, active_inequalities, choose_hessian
from .polish import newton_polish
from .program import NLP, Evaluation, SCPOutcome, evaluate
from .settings import SCPSettings
from .state import Run, Variant
from .step import Step, Weights
from .subqp import SubQP
from .types import Array

__all__ = ["solve_scp"]

_SOLVED = ("Solved", "AlmostSolved")
#: the status of an iteration whose QP variants handed over until the convex solves ran out
_OUT_OF_SOLVES = "out of convex solves"


def solve_scp(nlp: NLP, x: Array, u: Array, p: Array | None = None, settings: SCPSettings | None = None,
              log: Callable[[str], None] | None = None) -> SCPOutcome:
    """Run SCvx from the initial guess (x ``(N+1, nx)``, u ``(N, nu)``, p ``(np,)``).

    Returns an outcome with status OPTIMAL (stationary, dynamics defect and inequality violation
    below tolerance), MAX_ITERATIONS (out of solves, or the trust region collapsed) or
    SOLVER_ERROR (a QP failed), and the last accepted iterate.
    """
    t_start = time.perf_counter()
    run = _start(nlp, x, u, p, settings, log)
    status, message = Status.MAX_ITERATIONS, f"no convergence within {run.settings.max_iterations} convex solves"
    while run.solves < run.settings.max_iterations:
        run.it += 1
        t_it = time.perf_counter()
        hess = choose_hessian(run)
        eta_used = run.eta
        cur, sol, qstatus = _solve_subproblem(run, hess)
        if sol is None:
            status, message = ((Status.MAX_ITERATIONS, f"no convergence within {run.settings.max_iterations} convex "
                                f"solves (the last QP variant handed over)") if qstatus == _OUT_OF_SOLVES else
                               (Status.SOLVER_ERROR, f"convex subproblem {run.it}: QP status {qstatus}"))
            break
        step = cur.split(sol.y)
        pred = _predict(run, step, hess)
        _record_multipliers(run, cur, sol, pred)
        stop = _stationary_stop(run, step, pred, t_it)
        if stop == "proximal":
            continue
        if stop is not None:
            status, message = Status.OPTIMAL, stop
            break
        verdict, cand, trial, used_soc = _try_step(run, cur, step, pred)
        polished = _accept(run, pred, verdict, cand, trial, step.size(run.scale))
        _next_variant(run, step, pred, eta_used)
        _record(run, pred, verdict, hess, cur, t_it, used_soc, polished)
        if polished:
            status, message = Status.OPTIMAL, (
                f"converged: Newton polish ({run.newton_steps} steps) on the active set after {run.solves} "
                f"convex solves; defect {run.evaluation.infeasibility[0]:.2e}")
            break
        if run.eta <= run.settings.trust_min and not verdict.ok:
            status, message = Status.MAX_ITERATIONS, _stall_message(run)
            break
    return _outcome(run, status, message, t_start)


def _start(nlp: NLP, x: Array, u: Array, p: Array | None, settings: SCPSettings | None,
           log: Callable[[str], None] | None) -> Run:
    """The initial record: the guess made to satisfy the (convex) boundary conditions and bounds,
    the scaling (the guess's magnitude per component, floored by the NLP's characteristic sizes),
    the SCvx QP, the penalty and the proximal weight."""
    st = (settings or SCPSettings()).for_problem(nlp.flat_cost, nlp.linear_dynamics)
    N = nlp.N
    x = np.array(x, dtype=float)
    u = np.array(u, dtype=float)
    p = np.zeros(0) if p is None else np.array(p, dtype=float)
    x[0] = np.where(np.isfinite(nlp.x0), nlp.x0, x[0])
    x[N] = np.where(np.isfinite(nlp.xN), nlp.xN, x[N])
    x, u, p = np.clip(x, nlp.x_lo, nlp.x_hi), np.clip(u, nlp.u_lo, nlp.u_hi), np.clip(p, nlp.p_lo, nlp.p_hi)
    t0 = time.perf_counter()
    qp = SubQP(nlp, st)
    t_build = time.perf_counter() - t0

    sx, su, spp = nlp.magnitudes(x, u, p, st.scale_floor)
    scale = np.concatenate([np.tile(sx, N + 1), np.tile(su, N), spp])
    # a proximal term ½w‖d/scale‖² regularises QPs whose cost is flat in some directions of
    # nonlinear dynamics (free final time on (h, x, u): singular arcs); it vanishes at a fixed
    # point (d = 0). With affine dynamics the flat QPs are LPs over the trust region, whose
    # interior-point solution (the centre of an optimal face) is well defined: no term
    j0 = abs(nlp.cost(x, u, p))
    prox_w = st.proximal if st.proximal is not None else (
        1e-6 * (1.0 + j0) if nlp.flat_cost and not nlp.linear_dynamics else 0.0)
    penalty = st.penalty if st.penalty is not None else 1e3 * (1.0 + j0)
    w = Weights(scale, np.tile(1.0 / sx, N), penalty)
    if prox_w > 0.0:
        qp.prox = prox_w / (scale * scale)
    assert st.trust_radius is not None
    t0 = time.perf_counter()
    ev = evaluate(nlp, x, u, p)
    run = Run(nlp, st, w, x, u, p, ev, eta=st.trust_radius, prox_w=prox_w, prox_min=1e-4 * prox_w,
              qps={"full": qp}, component_scale=np.concatenate([sx, su, spp]), log=log)
    run.timings.update(qp_build=t_build, jacobians=time.perf_counter() - t0)
    run.theta_max = max(st.theta_max_factor * run.theta(run.evaluation), 1.0)
    run.polish_below = st.polish_defect
    run.lean_next = "no_virtual" if st.lean_qp else None  # the guess is usually near-feasible
    return run


def _fill(run: Run, qp: SubQP, hess: HessianChoice) -> None:
    t0 = time.perf_counter()
    qp.set_jacobians(run.evaluation)
    hess.apply(qp)
    qp.fill_rhs(run.evaluation, run.x, run.u, run.p, run.eta, run.weights)
    run.tick("qp_build", t0)


def _qp_solve(run: Run, qp: SubQP) -> QPSolution:
    t0 = time.perf_counter()
    sol = qp.solve()
    run.tick("qp_solve", t0)
    run.solves += 1
    return sol


def _solve_subproblem(run: Run, hess: HessianChoice) -> tuple[SubQP, QPSolution | None, str]:
    """The smallest QP that can give the SCvx step: without ν once the linearisation was
    feasible, without trust-region rows too when the last step stayed inside the region; a
    smaller QP that fails, or whose step leaves the region, hands over to the next one.
    Returns (the variant used, its solution or None, the last status)."""
    kinds: list[Variant] = ["full"]
    if run.settings.lean_qp and run.lean_next is not None:
        kinds = (["no_virtual", "full"] if run.lean_next == "no_virtual" or run.lean_failed
                 else ["lean", "no_virtual", "full"])
    cur, sol, qstatus = run.qp, None, "not solved"
    for kind in kinds:
        cur = run.variant(kind)
        _fill(run, cur, hess)
        if isinstance(cur.backend, ActiveSetBackend) and run.bound_hint is not None:
            cur.backend.warm_start(*run.bound_hint, _ineq_hint(run))  # the last QP's active set
        sol = _qp_solve(run, cur)
        qstatus = sol.status
        if sol.solved:
            if cur.trust or cur.split(sol.y).size(run.scale) <= run.eta:
                break
            qstatus = "LeftTrustRegion"
        elif kind == "lean":
            run.lean_failed = True  # numerically hard without the trust-region rows: not tried again
        run.say(f"     {kind} QP: {qstatus}, next")
        if run.solves >= run.settings.max_iterations and kind != kinds[-1]:
            qstatus = _OUT_OF_SOLVES  # not a failure: the budget ended before the next variant
            break
    run.lean_used[cur is not run.qp] += 1
    return cur, (sol if qstatus in _SOLVED else None), qstatus


def _ineq_hint(run: Run) -> Array | None:
    """The inequality rows (state rows, then stage rows) the last QP without ν held."""
    parts = [lam > 1e-9 * (1.0 + float(np.max(np.abs(lam)))) for lam in run.ineq_duals if lam is not None]
    if len(parts) != sum(1 for n in (run.nlp.n_state_ineq, run.nlp.n_stage_ineq) if n):
        return None
    return np.concatenate([a.ravel() for a in parts]) if parts else None


def _predict(run: Run, step: Step, hess: HessianChoice) -> Prediction:
    """The predicted decrease of J's quadratic model and θ of the linearised model."""
    nlp, ev = run.nlp, run.evaluation
    th_model = float(run.weights.nu_weight @ np.abs(step.nu).ravel()) + step.slack
    dz = np.concatenate([step.dx[:-1], step.du, np.broadcast_to(step.dp, (nlp.N, nlp.n_p))], axis=1)
    dq = -(float(nlp.cost_gradient(run.u) @ step.flat)
           + 0.5 * float(np.einsum("ka,kab,kb->", dz, hess.model, dz)))
    th0 = run.theta(ev)
    return Prediction(th0, ev.cost, dq, th_model, dq > 0 and dq >= run.settings.f_type_kappa * th0 * th0)


def _record_multipliers(run: Run, cur: SubQP, sol: QPSolution, pred: Prediction) -> None:
    """The bounds the QP held, whether they settled, and — when the step needed no virtual
    controls — the dynamics and inequality multipliers for the exact Hessian and the polish."""
    prev, run.bound_hint = run.bound_hint, cur.bound_duals(sol.z, run.zbar, run.eta * run.scale)
    run.settled = (prev is not None and np.array_equal(prev[0], run.bound_hint[0])
                   and np.array_equal(prev[1], run.bound_hint[1]))
    if pred.theta_model <= 1e-9 * (1.0 + pred.theta0):
        nlp, z = run.nlp, sol.z
        N, nx, mg, mc = nlp.N, nlp.nx, nlp.n_state_ineq, nlp.n_stage_ineq
        run.duals = z[: N * nx].reshape(N, nx)
        run.ineq_duals = (z[cur.row_g:cur.row_g + (N + 1) * mg].reshape(N + 1, mg) if mg else None,
                          z[cur.row_c:cur.row_c + N * mc].reshape(N, mc) if mc else None)


def _stationary_stop(run: Run, step: Step, pred: Prediction, t_it: float) -> str | None:
    """At a stationary, feasible z̄: the convergence message, or "proximal" when the proximal
    term rather than stationarity held a real step back (its weight is lowered: fixed points
    are unchanged). None otherwise. The answer is z̄ (the verified iterate), not z̄ + d."""
    st = run.settings
    size = step.size(run.scale)
    defect, viol = run.evaluation.infeasibility
    stationary = abs(pred.decrease) <= st.predicted_tol * (1.0 + abs(pred.cost0)) or size <= st.step_tol
    if not (stationary and defect <= st.defect_tol and viol <= st.constraint_tol):
        return None
    if run.prox_w > run.prox_min and size > 1e3 * st.step_tol:
        run.set_prox(run.prox_w / 100.0)
        run.lean_next = None
        run.say(f"     proximal weight lowered to {run.prox_w:.1e}")
        return "proximal"
    run.history.append(IterationRecord(run.it, pred.cost0, pred.theta0, defect, run.eta, math.nan, True,
                                       time.perf_counter() - t_it, run.solves))
    run.say(f"{run.it:3d}  J {pred.cost0:.10g}  defect {defect:.2e}  radius {run.eta:.2e}  converged")
    return f"converged: predicted decrease {pred.decrease:.2e}, step {size:.2e}, defect {defect:.2e}"


def _try_step(run: Run, cur: SubQP, step: Step, pred: Prediction
              ) -> tuple[Verdict, tuple[Array, Array, Array], Evaluation, bool]:
    """Judge z̄ + d; when rejected, the second-order correction (same QP, right-hand side shifted
    by the error just measured). Returns (verdict, candidate, its evaluation, correction used)."""
    cand = (run.x + step.dx, run.u + step.du, run.p + step.dp)
    with np.errstate(over="ignore", invalid="ignore"):  # a step into a diverging flow is rejected, not warned about
        trial = run.evaluate(*cand)
    verdict = judge(run, pred, trial)
    if verdict.ok or not run.settings.second_order_correction or run.solves >= run.settings.max_iterations:
        return verdict, cand, trial, False
    cur.fill_rhs(run.evaluation, run.x, run.u, run.p, run.eta, run.weights,
                 correction_shift(run.evaluation, step, trial))
    sol = _qp_solve(run, cur)
    if not sol.solved:
        return verdict, cand, trial, False
    s2 = cur.split(sol.y)
    if not cur.trust and s2.size(run.scale) > run.eta:
        return verdict, cand, trial, False
    cand2 = (run.x + s2.dx, run.u + s2.du, run.p + s2.dp)
    with np.errstate(over="ignore", invalid="ignore"):
        trial2 = run.evaluate(*cand2)
    verdict2 = judge(run, pred, trial2)
    if verdict2.ok:
        return verdict2, cand2, trial2, True
    return verdict, cand, trial, False


def _accept(run: Run, pred: Prediction, verdict: Verdict, cand: tuple[Array, Array, Array],
            trial: Evaluation, step_size: float) -> bool:
    """Move to an accepted candidate (and try the polish there), update the radius; returns
    whether the polish succeeded."""
    polished = False
    if verdict.ok:
        update_filter(run, pred)
        run.x, run.u, run.p = cand
        run.evaluation = trial
        polished = _polish(run, pred)
    update_radius(run, verdict, step_size)
    return polished


def _polish(run: Run, pred: Prediction) -> bool:
    """Newton steps on the active set once the QPs agree on it twice and the defect is small."""
    st = run.settings
    if not (st.polish and run.duals is not None and pred.theta_model <= 1e-9 * (1.0 + pred.theta0)
            and run.settled and run.evaluation.infeasibility[0] <= run.polish_below):
        return False
    t0 = time.perf_counter()
    banded = run.variant("lean") if st.lean_qp and run.nlp.n_p == 0 and st.hessian == "exact" else None
    out = newton_polish(run.nlp, run.qp, run.x, run.u, run.p, run.duals, run.scale, st,
                        run.say if st.verbose else None, run.bound_hint, active_inequalities(run, run.evaluation),
                        banded)
    run.tick("polish", t0)
    run.newton_steps += out.steps
    if out.ok:  # the polish's last check evaluated the NLP at its point (the same arrays' values)
        run.x, run.u, run.p = out.x, out.u, out.p
        run.evaluation = out.ev if out.ev is not None else run.evaluate(run.x, run.u, run.p)
        return True
    run.polish_below = run.evaluation.infeasibility[0] / 100.0
    run.say(f"     polish declined: {out.reason}")
    return False


def _next_variant(run: Run, step: Step, pred: Prediction, eta_used: float) -> None:
    """Without ν next time if this step needed none; without trust rows too if it stayed inside
    (never for a flat cost: without the region only the proximal term bounds its QP)."""
    nu_zero = float(run.weights.nu_weight @ np.abs(step.nu).ravel()) <= 1e-9 * (1.0 + pred.theta0)
    inside = step.size(run.scale) < 0.999 * min(run.eta, eta_used) and not run.nlp.flat_cost
    run.lean_next = None if not nu_zero else ("lean" if inside else "no_virtual")


def _record(run: Run, pred: Prediction, verdict: Verdict, hess: HessianChoice, cur: SubQP, t_it: float,
            used_soc: bool, polished: bool) -> None:
    ev = run.evaluation
    defect = ev.infeasibility[0]
    run.history.append(IterationRecord(run.it, ev.cost, run.theta(ev), defect, run.eta, verdict.rho, verdict.ok,
                                       time.perf_counter() - t_it, run.solves))
    kind = next(k for k, v in run.qps.items() if v is cur)
    run.say(f"{run.it:3d}  J {ev.cost:.10g}  defect {defect:.2e}  radius {run.eta:.2e}  rho {verdict.rho:+.3f}"
            f"  {'f' if pred.f_type else 'h'}{'  soc' if used_soc else ''}{'' if verdict.ok else '  rejected'}"
            f"{'  polished' if polished else ''}{'  exact' if hess.exact else ''}"
            f"{'' if kind == 'full' else '  ' + kind}")


def _stall_message(run: Run) -> str:
    d_now = run.evaluation.infeasibility[0]
    why = (" — the virtual controls do not vanish: no dynamically feasible trajectory was found near this "
           "iterate (the constraints may admit none; this is not a proof)" if d_now > run.settings.defect_tol else "")
    return f"stalled: trust region collapsed to {run.eta:.1e} at defect {d_now:.2e}{why}"


def _outcome(run: Run, status: Status, message: str, t_start: float) -> SCPOutcome:
    run.timings["total"] = time.perf_counter() - t_start
    run.timings["newton_steps"] = float(run.newton_steps)
    run.timings["steps_from_smaller_qp"] = float(run.lean_used[1])
    for name, count in answered_by(qp.backend for qp in run.qps.values()).items():
        run.timings[count_key(name)] = float(count)  # QPs answered by each backend (a count)
    return SCPOutcome(status=status, message=message, x=run.x, u=run.u, p=run.p, cost=run.evaluation.cost,
                      iterations=run.solves, history=run.history, timings=run.timings, penalty=run.weights.penalty)
