"""Verification of a returned trajectory and the gate on ``optimal``.

Everything here is recomputed from the model: the transcription's step for the
discrete defect; for the continuous figures the closed-form flow of θ̈ = u (acceleration control) or
scipy ``solve_ivp`` (DOP853, rtol 1e-10; torque control).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

import numpy as np

from .constraints import node_violations, path_violations
from .model import Array
from .problem import ControlMode, Problem
from .result import DEFECT_TOL, KKT_TOL, VIOLATION_TOL, Certificate, IterationRecord, Result, Status, Verification
from .transcription import double_integrator_rollout

__all__ = ["ATOL", "RTOL", "energy_objective", "finalize", "verify"]

RTOL = 1e-10
ATOL = 1e-12


def _flow_from_nodes(problem: Problem, h: float, x: Array, u: Array, refine: int) -> Array:
    """Exact flow over [0, h] from every node x_k under u_k, all intervals at once: closed form
    for θ̈ = u (acceleration control), one DOP853 solve of all intervals together otherwise.

    Returns ``(refine+1, N, 4)``: the state at fractions j/refine of each interval.
    """
    if problem.control is ControlMode.ACCEL:
        s = (h * np.linspace(0.0, 1.0, refine + 1))[:, None, None]
        th, v = x[None, :-1, :2], x[None, :-1, 2:]
        return np.concatenate([th + s * v + 0.5 * s * s * u[None], v + s * u[None]], axis=-1)
    from scipy.integrate import solve_ivp  # only here: scipy.integrate costs 0.4 s to import

    model = problem.model
    n = u.shape[0]

    def rhs(_t: float, y: Array) -> Array:
        return model.f(y.reshape(n, 4), u).ravel()

    sol = solve_ivp(rhs, (0.0, h), x[:-1].ravel(), method="DOP853", rtol=RTOL, atol=ATOL,
                    t_eval=np.linspace(0.0, h, refine + 1))
    if not sol.success:  # pragma: no cover - DOP853 on a smooth ODE
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.y.T.reshape(refine + 1, n, 4)


def _open_loop(problem: Problem, h: float, x0: Array, u: Array) -> Array:
    """One simulation from x0 under the ZOH controls, interval by interval; ``(N+1, 4)`` (the
    exact rollout in closed form for θ̈ = u)."""
    if problem.control is ControlMode.ACCEL:
        return double_integrator_rollout(x0[:2], x0[2:], u, h)
    from scipy.integrate import solve_ivp

    model = problem.model
    xs = [np.asarray(x0, dtype=float)]
    for uk in u:
        sol = solve_ivp(lambda _t, y, uk=uk: model.f(y, uk), (0.0, h), xs[-1], method="DOP853",
                        rtol=RTOL, atol=ATOL)
        xs.append(sol.y[:, -1])
        if not np.all(np.isfinite(xs[-1])) or np.max(np.abs(xs[-1])) > 1e6:
            xs.extend([np.full(4, np.nan)] * (u.shape[0] + 1 - len(xs)))
            break
    return np.array(xs)


def verify(problem: Problem, x: Array, u: Array, T: float | None = None, *, refine: int = 8,
           continuous: bool = True, kkt: bool = True) -> Verification:
    """The verification block for states x ``(N+1, 4)`` and controls u ``(N, 2)`` over T [s].

    ``continuous=False`` skips the ``solve_ivp`` figures (left NaN); ``kkt=False`` the KKT
    residual (left NaN: for results that claim no optimum).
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
        flows = _flow_from_nodes(problem, h, x, u, refine)
        flow_defect = float(np.max(np.abs(flows[-1] - x[1:])))
        uu = np.broadcast_to(u, flows.shape[:-1] + (2,))
        pv = path_violations(problem, flows, uu)
        refined = max((float(np.max(v)) for v in pv.values()), default=0.0)
        ol = _open_loop(problem, h, x[0], u)
        err = np.max(np.abs(ol - x), axis=1)
        drift = float(np.max(err)) if np.all(np.isfinite(err)) else math.inf
        final = float(err[-1]) if np.isfinite(err[-1]) else math.inf
    residual, parts = math.nan, dict[str, float]()
    if kkt and problem.joint_space and np.all(np.isfinite(x)) and np.all(np.isfinite(u)):
        residual, parts = _kkt(problem, x, u, T)
    return Verification(
        max_dynamics_defect=defect, max_constraint_violation=max_viol, max_flow_defect=flow_defect,
        max_refined_violation=refined, open_loop_drift=drift, open_loop_final_error=final,
        violations=viol, refine=refine if continuous else 0, time_s=time.perf_counter() - t0,
        kkt_residual=residual, kkt=parts)


def _kkt(problem: Problem, x: Array, u: Array, T: float) -> tuple[float, dict[str, float]]:
    """The KKT fields of the verification (see :mod:`scp_arm.scp.kkt`)."""
    from .nlp import build_nlp
    from .scp.kkt import kkt_check

    p = np.array([T / problem.N]) if problem.free_time else None
    chk = kkt_check(build_nlp(problem), x, u, p)
    parts = {"stationarity": chk.stationarity, "sign": chk.sign, "complementarity": chk.complementarity,
             "gap": chk.gap, "active": float(chk.active)}
    return chk.residual, parts


def energy_objective(u: Array) -> float:
    """J = (1/T) Σ h‖u_k‖² with h = T/N, i.e. the mean of ‖u_k‖² over the N intervals."""
    return float(np.sum(u * u) / u.shape[0])


def finalize(problem: Problem, *, status: Status, message: str, x: Array, u: Array, T: float,
             solver: str, iterations: int, solve_time_s: float, history: tuple[IterationRecord, ...] = (),
             method: str = "", optimality: str = "", initial_guess: str = "",
             timings: Mapping[str, float] | None = None, certificate: Certificate | None = None,
             verify_continuous: bool = True) -> Result:
    """Verify (x, u), compute the objective from them, and demote a failed ``optimal``.

    A solver's ``optimal`` whose defect or node violation exceeds 1e-8 becomes
    ``solver_error`` with the measured numbers in the message; ``optimality`` is kept only for
    an ``optimal`` result.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    n = u.shape[0]
    ver = (verify(problem, x, u, T, continuous=verify_continuous, kkt=status is Status.OPTIMAL)
           if np.all(np.isfinite(x)) else None)
    objective = float(T) if problem.free_time else energy_objective(u)
    if status is Status.OPTIMAL and ver is not None and ver.feasible and not ver.first_order:
        status = Status.SOLVER_ERROR
        what = ", ".join(f"{k} {v:.2g}" for k, v in ver.kkt.items() if k != "active")
        message = (f"solver reported optimal but the KKT residual is {ver.kkt_residual:.3g} (tol {KKT_TOL:g}; "
                   f"{what}): not a first-order point of the transcribed problem")
    if status is Status.OPTIMAL and (ver is None or not ver.passed):
        worst = "none" if ver is None else max(ver.violations, key=ver.violations.__getitem__, default="none")
        status = Status.SOLVER_ERROR
        message = (f"solver reported optimal but verification failed: dynamics defect "
                   f"{ver.max_dynamics_defect if ver else math.nan:.3g} (tol {DEFECT_TOL:g}), "
                   f"constraint violation {ver.max_constraint_violation if ver else math.nan:.3g} "
                   f"(tol {VIOLATION_TOL:g}, worst: {worst})")
    return Result(problem=problem, status=status, message=message, t=np.linspace(0.0, T, n + 1), x=x, u=u,
                  objective=objective, T=float(T), N=n, solver=solver, iterations=iterations,
                  solve_time_s=solve_time_s, verification=ver, history=history, method=method,
                  optimality=optimality if status is Status.OPTIMAL else "", initial_guess=initial_guess,
                  timings=dict(timings or {}), nonconvex_parts=tuple(problem.nonconvex_parts()),
                  certificate=certificate)
