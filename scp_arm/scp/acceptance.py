"""Accepting a step: a filter on (θ, J) with sufficient decrease, the second-order correction,
and the trust-radius update.

θ is the scaled ℓ1 infeasibility. A step is a cost step ("f-type") when its predicted decrease
of J is at least κθ²; it then needs ρ = actual/predicted decrease of J ≥ rho1, otherwise
(restoration) ρ = actual/predicted decrease of θ ≥ rho1. A ratio test on an ℓ1 merit alone
stalls on the torque problem (the Maratos effect), hence the filter and the correction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .program import Evaluation
from .state import Run
from .step import Shift, Step

__all__ = ["Prediction", "Verdict", "acceptable", "correction_shift", "judge", "update_filter",
           "update_radius"]


@dataclass(frozen=True)
class Prediction:
    """What the QP's model says about a step from z̄."""

    theta0: float  # θ at z̄
    cost0: float  # J at z̄
    decrease: float  # predicted decrease of J
    theta_model: float  # θ of the linearised model after the step (virtual controls and slacks)
    f_type: bool  # a cost step


@dataclass(frozen=True)
class Verdict:
    ok: bool
    rho: float  # ratio of actual to predicted decrease
    rho_radius: float  # the ratio that drives the radius


def acceptable(run: Run, theta: float, cost: float, filt: list[tuple[float, float]]) -> bool:
    """Is (θ, J) acceptable to the filter entries ``filt`` (and below θ_max)?"""
    if theta > run.theta_max:
        return False
    st = run.settings
    return all(theta <= st.filter_beta * tj or cost <= fj - st.filter_gamma * theta for tj, fj in filt)


def judge(run: Run, pred: Prediction, trial: Evaluation) -> Verdict:
    """Acceptance of the point whose evaluation is ``trial``. The radius follows ρ, except that a
    cost step which multiplies θ by more than ``theta_growth`` (beyond ``theta_small``) counts as
    a poor model: the linearised dynamics were trusted too far."""
    st = run.settings
    th_t, f_t = run.theta(trial), trial.cost
    ok = acceptable(run, th_t, f_t, run.filt)
    if pred.f_type:
        r = (pred.cost0 - f_t) / pred.decrease
        ok = ok and r >= st.rho1 and acceptable(run, th_t, f_t, [(pred.theta0, pred.cost0)])
        r_tr = r if th_t <= max(st.theta_growth * pred.theta0, st.theta_small) else 0.0
    else:
        r = r_tr = (pred.theta0 - th_t) / max(pred.theta0 - pred.theta_model, 1e-300)
        ok = ok and r >= st.rho1
    return Verdict(ok, r, r_tr)


def correction_shift(ev: Evaluation, step: Step, trial: Evaluation) -> Shift:
    """Second-order correction: the linearised constraints shifted by the error just measured."""
    lin = ev.defect + np.einsum("kij,kj->ki", ev.A, step.dx[:-1]) + np.einsum("kij,kj->ki", ev.B, step.du)
    if ev.P.shape[2]:
        lin = lin + np.einsum("kij,j->ki", ev.P, step.dp)
    lin = lin - step.dx[1:]
    g = c = None
    if ev.G is not None and trial.g is not None:
        g = trial.g - np.einsum("kij,kj->ki", ev.G, step.dx)
    if ev.Cx is not None and ev.Cu is not None and trial.c is not None:
        c = trial.c - np.einsum("kij,kj->ki", ev.Cx, step.dx[:-1]) - np.einsum("kij,kj->ki", ev.Cu, step.du)
    return Shift(dyn=ev.defect + (trial.defect - lin), g=g, c=c)


def update_filter(run: Run, pred: Prediction) -> None:
    """After an accepted restoration step, (θ0, J0) enters the filter (dominated entries leave)."""
    if not pred.f_type:
        t0, f0 = pred.theta0, pred.cost0
        run.filt = [(tj, fj) for tj, fj in run.filt if not (tj >= t0 and fj >= f0)] + [(t0, f0)]


def update_radius(run: Run, verdict: Verdict, step_size: float) -> None:
    """Grow on a very good step, shrink (to below the step taken) on a poor or rejected one."""
    st = run.settings
    if verdict.ok and verdict.rho_radius >= st.rho2:
        run.eta = min(run.eta * st.grow, st.trust_max)
    elif not verdict.ok or verdict.rho_radius < st.rho1:
        run.eta = max(min(run.eta, step_size) / st.shrink, st.trust_min)
