"""Verification of a returned trajectory and the gate on ``optimal``.

Everything here is recomputed from the model: the transcription's step for the
discrete defect; for the continuous figures the closed-form flow of θ̈ = u (acceleration control) or
a reference flow under torque control: classic RK4 with the substeps doubled until two successive
results agree to 1e-10 relative (Richardson: the finer one's error is 1/15 of their difference),
vectorised over the intervals — no scipy.integrate on the path of a solve.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..model.arm import Array
from ..problem.accel_kkt import joint_qps, kkt_residual
from ..problem.constraints import node_violations, path_violations
from ..problem.definition import ControlMode, Problem
from ..problem.transcription import RK4, double_integrator_rollout, end_state_map
from ..scp import NLP
from .result import KKT_TOL, Result, Status, Verification

__all__ = ["ATOL", "DRIFT_WARNING", "FLOW_WARNING", "RTOL", "accuracy_warning", "energy_objective", "flow_gate",
           "verify"]

RTOL = 1e-10
ATOL = 1e-12
#: the open-loop simulation's accuracy (× (1 + the state's size)): the drift is a figure of 1e-3 and
#: more, a warning above 1e-2; the sequential fallback's own error is up to 1e-6 (at 128 substeps)
DRIFT_TOL = 1e-9


#: substeps of the reference flow per sample point: first, and the most before it stops doubling
#: (from 1, the torque preset's flow stops at 4 for N = 50 and 100, at 2 from N = 200; from 4 it
#: always ran 4 and 8: the verification at N = 100 took 42 ms, now 25)
_FLOW_SUBSTEPS, _FLOW_MAX_SUBSTEPS = 1, 1024


def _rk4_samples(problem: Problem, x0: Array, u: Array, h: float, refine: int, per: int) -> Array:
    """RK4 with ``per`` substeps per sample from every row of x0 under its control, all rows at
    once: the states at fractions j/refine of h, ``(refine+1, n, 4)``."""
    step = RK4(problem.model, h / refine, per)
    out = [np.asarray(x0, dtype=float)]
    for _ in range(refine):
        out.append(step(out[-1], u))
    return np.stack(out)


def _reference_flow(problem: Problem, h: float, x0: Array, u: Array, refine: int) -> tuple[Array, int]:
    """The flow over [0, h] from every row of x0 under its ZOH control, sampled at j/refine:
    RK4 with the substeps doubled until two successive results agree to RTOL (relative to the
    state's size; at most ``_FLOW_MAX_SUBSTEPS`` per sample). ((refine+1, n, 4), substeps per sample)."""
    per = _FLOW_SUBSTEPS
    coarse = _rk4_samples(problem, x0, u, h, refine, per)
    while True:
        fine = _rk4_samples(problem, x0, u, h, refine, 2 * per)
        per *= 2
        if not np.all(np.isfinite(fine)):
            return fine, per
        if np.max(np.abs(fine - coarse)) / 15.0 <= RTOL * (1.0 + np.max(np.abs(fine))) or per >= _FLOW_MAX_SUBSTEPS:
            return fine, per
        coarse = fine


def _flow_from_nodes(problem: Problem, h: float, x: Array, u: Array, refine: int) -> tuple[Array, int]:
    """Flow over [0, h] from every node x_k under u_k, all intervals at once: closed form for
    θ̈ = u (acceleration control), :func:`_reference_flow` otherwise.

    Returns ``(refine+1, N, 4)``: the state at fractions j/refine of each interval, and the RK4
    substeps per interval used (0: closed form).
    """
    if problem.control is ControlMode.ACCEL:
        s = (h * np.linspace(0.0, 1.0, refine + 1))[:, None, None]
        th, v = x[None, :-1, :2], x[None, :-1, 2:]
        return np.concatenate([th + s * v + 0.5 * s * s * u[None], v + s * u[None]], axis=-1), 0
    flows, per = _reference_flow(problem, h, x[:-1], u, refine)
    return flows, per * refine


def _open_loop(problem: Problem, h: float, x: Array, u: Array, substeps: int = 64,
               first: Array | None = None) -> Array:
    """One simulation from x[0] under the ZOH controls; ``(N+1, 4)`` (the exact rollout in closed
    form for θ̈ = u). Under torque control y_{k+1} = Φ(y_k, u_k) with Φ the reference flow's RK4
    (``substeps`` per interval), solved for all nodes at once by Newton's method on the shooting
    equations (the one-step RK4 Jacobians as its derivative: a few vectorised sweeps instead of N
    sequential integrations), started from the nodes' own states; interval by interval if that
    does not converge. ``first``: Φ(x_k, u_k) for every node when already known (the reference
    flow's last samples: the same substeps, bit for bit), saving the first sweep. A simulation
    that blows up (|y| > 1e6) is NaN from there on."""
    x = np.asarray(x, dtype=float)
    if problem.control is ControlMode.ACCEL:
        return double_integrator_rollout(x[0, :2], x[0, 2:], u, h)
    fine, coarse = RK4(problem.model, h, substeps), RK4(problem.model, h)
    return _shooting(fine, coarse, x, u, first)


def _shooting(fine: RK4, coarse: RK4, x: Array, u: Array, first: Array | None = None) -> Array:
    """y_0 = x_0, y_{k+1} = fine(y_k, u_k) for all k, by Newton's method from y = x (``first``:
    fine(x_k, u_k), when known)."""
    n = u.shape[0]
    y = x.copy()
    prev = math.inf
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging sweep falls back, below
        for sweep in range(30):
            r = (first if sweep == 0 and first is not None else fine(y[:-1], u)) - y[1:]
            size = float(np.max(np.abs(y)))
            if not np.all(np.isfinite(r)) or size > 1e6:
                break
            e = float(np.max(np.abs(r)))
            if e <= ATOL * (1.0 + size):
                return y
            jac = coarse.jacobians(y[:-1], u)[1]
            d = np.zeros(4)
            for k in range(n):  # δ_{k+1} = J_k δ_k + r_k
                d = jac[k] @ d + r[k]
                y[k + 1] += d
            # the next residual if the last contraction e/prev only holds (Newton's converges faster):
            # below the tolerance, the correction just made is the answer (saves one sweep of 4–10)
            if sweep and e * e / prev <= DRIFT_TOL * (1.0 + size):
                return y
            prev = e
    # interval by interval, with at most 128 substeps (the drift of a diverging simulation is a
    # coarse figure; 128 against 512 substeps changed the heavy-forearm move's drift by < 1e-6)
    return _sequential(RK4(fine.model, fine.h, min(fine.substeps, 128)), x[0], u, n)


def _sequential(fine: RK4, x0: Array, u: Array, n: int) -> Array:
    """The simulation interval by interval (the fallback of :func:`_shooting`)."""
    xs = [np.asarray(x0, dtype=float)]
    for k in range(n):
        with np.errstate(over="ignore", invalid="ignore"):
            xs.append(fine(xs[-1], u[k]))
        if not np.all(np.isfinite(xs[-1])) or np.max(np.abs(xs[-1])) > 1e6:
            xs.extend([np.full(4, np.nan)] * (n + 1 - len(xs)))
            break
    return np.array(xs)


def verify(problem: Problem, x: Array, u: Array, T: float | None = None, *, refine: int = 8,
           continuous: bool = True, kkt: bool = True, nlp: NLP | None = None,
           known: Verification | None = None) -> Verification:
    """The verification block for states x ``(N+1, 4)`` and controls u ``(N, 2)`` over T [s].

    ``continuous=False`` skips the ``solve_ivp`` figures (left NaN); ``kkt=False`` the KKT
    residual (left NaN: for results that claim no optimum). The KKT check runs on ``nlp`` when
    given (the transcription the run built: :func:`~scp_arm.problem.nlp.build_nlp` of
    ``problem``), and is taken from ``known`` (a verification of the same x, u on the same
    problem) when that has it.
    """
    t0 = time.perf_counter()
    T = problem.T if T is None else float(T)
    n = u.shape[0]
    h = T / n
    step = problem.step(h)
    defect = float(np.max(np.abs(step(x[:-1], u) - x[1:])))
    viol = node_violations(problem, x, u)
    max_viol = max(viol.values(), default=0.0)
    flow_defect = refined = drift = final = math.nan
    if continuous and np.all(np.isfinite(x)) and np.all(np.isfinite(u)):
        flows, substeps = _flow_from_nodes(problem, h, x, u, refine)
        flow_defect = float(np.max(np.abs(flows[-1] - x[1:])))
        uu = np.broadcast_to(u, flows.shape[:-1] + (2,))
        pv = path_violations(problem, flows, uu)
        refined = max((float(np.max(v)) for v in pv.values()), default=0.0)
        ol = _open_loop(problem, h, x, u, max(substeps, 1), flows[-1] if substeps else None)
        err = np.max(np.abs(ol - x), axis=1)
        drift = float(np.max(err)) if np.all(np.isfinite(err)) else math.inf
        final = float(err[-1]) if np.isfinite(err[-1]) else math.inf
    residual, parts = math.nan, dict[str, float]()
    if kkt and known is not None and not math.isnan(known.kkt_residual):
        residual, parts = known.kkt_residual, dict(known.kkt)
    elif kkt and problem.joint_space and np.all(np.isfinite(x)) and np.all(np.isfinite(u)):
        residual, parts = _kkt(problem, x, u, T, nlp)
    return Verification(
        max_dynamics_defect=defect, max_constraint_violation=max_viol, max_flow_defect=flow_defect,
        max_refined_violation=refined, open_loop_drift=drift, open_loop_final_error=final,
        violations=viol, refine=refine if continuous else 0, time_s=time.perf_counter() - t0,
        kkt_residual=residual, kkt=parts)


def _kkt(problem: Problem, x: Array, u: Array, T: float, nlp: NLP | None = None) -> tuple[float, dict[str, float]]:
    """The KKT fields of the verification (see :mod:`scp_arm.scp.kkt`), on ``nlp`` (None: built)."""
    from ..problem.nlp import build_nlp
    from ..scp.kkt import kkt_check

    structured = _double_integrator_kkt(problem, x, u, T)
    if structured is not None and (structured[0] <= KKT_TOL or structured[1]["active"] == 0.0):
        return structured
    # (a failed structured check with active bounds: its least-squares multipliers are not unique
    # where the active rows are dependent — every bound active at the minimum time — and the
    # general check, which releases wrong-signed rows and falls back to bounded least squares, decides)
    p = np.array([T / problem.N]) if problem.free_time else None
    chk = kkt_check(nlp if nlp is not None else build_nlp(problem), x, u, p)
    parts = {"stationarity": chk.stationarity, "sign": chk.sign, "complementarity": chk.complementarity,
             "gap": chk.gap, "active": float(chk.active)}
    return chk.residual, parts


def _double_integrator_kkt(problem: Problem, x: Array, u: Array, T: float) -> tuple[float, dict[str, float]] | None:
    """The KKT residual of an acceleration-controlled energy problem with convex bounds, O(N);
    None for other problems.

    Where no inequality is active (every slack above 1e-6 of its bound's scale) only the equalities
    carry multipliers, and for min (1/N) Σ‖u_k‖² subject to the double integrator from x_0 to x_N
    the stationarity says u lies in the row space of the end-state map G (per joint, v_N − v_0 =
    h Σu_k, θ_N − θ_0 − N h v_0 = h² Σ (N − k − ½) u_k): the residual is the part of u off that
    space, relative to max |u|. Elsewhere each joint's QP is checked on its banded KKT system
    (:func:`~scp_arm.problem.accel_kkt.kkt_residual`: least-squares multipliers of the free
    variables' stationarity rows, the bound multipliers' signs, complementarity and gap)."""
    c = problem.constraints
    if (problem.control is not ControlMode.ACCEL or problem.free_time or not problem.joint_space
            or c.ground or c.tau_max is not None):
        return None
    # inactive: a margin at every node (the same relative 1e-6 as the generic check's active set)
    inactive = not (any(b is not None and (np.min(x[:, j] - b[0]) <= 1e-6 or np.max(x[:, j] - b[1]) >= -1e-6)
                        for j, b in enumerate(c.angle_bounds))
                    or (c.amax is not None and np.any(np.abs(u) >= np.asarray(c.amax) * (1 - 1e-6)))
                    or (c.vmax is not None and np.any(np.abs(x[:, 2:]) >= np.asarray(c.vmax) * (1 - 1e-6))))
    if not inactive:
        return _banded_kkt(problem, x, u, T)
    G = end_state_map(problem.N, T / problem.N)  # (2, N)
    y, *_ = np.linalg.lstsq(G.T, u, rcond=None)  # the nearest u in the row space, per joint
    # relative to max |u|, floored at 1e-9 rad over T² (a move of zero length has u = 0 up to noise)
    scale = max(float(np.max(np.abs(u))), 1e-9 / (T * T))
    stationarity = float(np.max(np.abs(u - G.T @ y))) / scale
    return stationarity, {"stationarity": stationarity, "sign": 0.0, "complementarity": 0.0, "gap": 0.0,
                          "active": 0.0}


def _banded_kkt(problem: Problem, x: Array, u: Array, T: float) -> tuple[float, dict[str, float]]:
    """The KKT fields from each joint's banded check, the worse joint's figures."""
    h = T / problem.N
    checks = [kkt_residual(qp, np.concatenate([x[:, j], h * x[:, 2 + j], h * h * u[:, j]]))
              for j, qp in enumerate(joint_qps(problem.replace(T=T)))]
    names = ("stationarity", "sign", "complementarity", "gap")
    parts = {name: max(getattr(ch, name) for ch in checks) for name in names}
    parts["active"] = float(sum(ch.active for ch in checks))
    return max(parts[k] for k in names), parts


def energy_objective(u: Array) -> float:
    """J = (1/T) Σ h‖u_k‖² with h = T/N, i.e. the mean of ‖u_k‖² over the N intervals."""
    return float(np.sum(u * u) / u.shape[0])


def flow_gate(result: Result) -> Result:
    """The accuracy gate of a resolved problem: an ``optimal`` result whose exact-flow defect
    (measured by the continuous verification) exceeds the problem's ``flow_tol`` is not the arm's
    motion — it becomes ``solver_error`` with the numbers in the message. Results of other problems,
    and results without the continuous figures, pass unchanged."""
    p, v = result.problem, result.verification
    if (result.status is not Status.OPTIMAL or not p.resolved or v is None or p.flow_tol is None
            or math.isnan(v.max_flow_defect) or v.max_flow_defect <= p.flow_tol):
        return result
    return replace(result, status=Status.SOLVER_ERROR, optimality="",
                   message=(f"not resolved: the exact flow misses a node by {v.max_flow_defect:.3g} > flow_tol = "
                            f"{p.flow_tol:g} on up to {p.max_substeps} RK4 substeps per interval"))


#: above this flow defect [state units] or open-loop drift [rad, rad/s] an optimal raw-grid torque
#: result gets an :class:`~scp_arm.errors.AccuracyWarning`
FLOW_WARNING = 1e-3
DRIFT_WARNING = 0.1


def accuracy_warning(result: Result) -> str | None:
    """Why an optimal raw-grid torque result is not the arm's motion (its flow defect above
    :data:`FLOW_WARNING` or its open-loop drift above :data:`DRIFT_WARNING`), or None."""
    v, p = result.verification, result.problem
    if (result.status is not Status.OPTIMAL or v is None or p.resolved or p.control is not ControlMode.TORQUE
            or math.isnan(v.max_flow_defect)):
        return None
    large = [what for what, value, limit in (
        (f"the flow defect {v.max_flow_defect:.1e} (the exact flow against the RK4 step over one interval; "
         f"above {FLOW_WARNING:g})", v.max_flow_defect, FLOW_WARNING),
        (f"the open-loop drift {v.open_loop_drift:.2g} (above {DRIFT_WARNING:g})", v.open_loop_drift,
         DRIFT_WARNING)) if value > limit]
    if not large:
        return None
    return (f"{' and '.join(large)} at N = {result.N}, {p.substeps} RK4 step(s) per interval (the raw grid): "
            f"this is the integrator's motion, not the arm's; with flow_tol (the default 1e-6; CLI: without "
            f"--flow-tol none) the transcription is resolved")
