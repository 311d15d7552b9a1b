"""The QP Hessian of an iteration: the cost's, or the exact Lagrangian Hessian made convex.

Near a solution (defect below ``exact_below``, multipliers known) the Hessian is
H = ∇²J + ∇²(μᵀF) + Σ λ∇²(inequalities), augmented by ρ(CᵀC + EᵀE): zero on every step that
satisfies the linearised dynamics and boundary conditions, and positive definite (Finsler) when
H is positive on their null space. Finsler's threshold on ρ grows with the grid (the dynamics
Jacobian's smallest singular values fall like 1/N), and where the Lagrangian is negative on that
null space only the active constraints' faces make it positive. The tries (:func:`hessian_tries`):
ρ and 100ρ; with the active nonconvex inequalities augmented too (ρGᵀG: steps that leave such a
face pay for it, so only when needed), up to 10⁴ρ; with the bounds the last QP held augmented as
well — early when the last two QPs held the same bounds, last while they change. A held bound
can move only by a sliver per iteration, and on a contact arc the held bounds can change at
every QP: the pose problem's up branch rides the θ2 limit, touching it at some nodes and 1e-4
below at others, and at N = 800 its SCP took 46 convex solves with those bounds held (or the
cost Hessian), converging linearly, against 8 with the ground rows' faces alone at 10⁴ρ. When no
try is positive definite the cost Hessian is used.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .hessians import dynamics_hessian, inequality_hessian
from .program import Evaluation
from .state import Run
from .subqp import SubQP
from .types import Array

__all__ = ["HessianChoice", "active_inequalities", "choose_hessian", "hessian_tries"]


#: the convexification's tries in order, (factor of ρ, active inequalities augmented, held bounds too):
#: while the held bounds change from QP to QP, the inequalities' faces alone up to 10⁴ρ before any bound
#: is held; once the last two QPs held the same bounds, the bounds (with the faces) before 10⁴ρ
_TRIES_UNSETTLED: tuple[tuple[float, bool, bool], ...] = (
    (1.0, False, False), (1.0, True, False), (1e2, False, False), (1e2, True, False), (1e4, True, False),
    (1.0, True, True), (1e2, True, True))
_TRIES_SETTLED: tuple[tuple[float, bool, bool], ...] = (
    (1.0, False, False), (1e2, False, False), (1.0, True, True), (1e2, True, True), (1e4, True, False))


@dataclass(frozen=True, eq=False)
class HessianChoice:
    """The model's curvature ``model`` (for the predicted decrease) and what P is built from."""

    model: Array  # (N, nz, nz)
    blocks: Array  # the per-interval blocks given to SubQP.set_hessian
    ev: Evaluation | None = None  # the linearisation whose C_k is augmented (None: no augmentation)
    rho: float = 0.0
    active: Array | None = None  # 0/1 mask of augmented bounds over (dx, du, dp)
    aug_rows: tuple[Array, Array] | None = None  # augmented active inequality rows
    exact: bool = False

    def apply(self, qp: SubQP) -> None:
        qp.set_hessian(self.blocks, self.ev, self.rho, self.active)
        qp.aug_ineq = self.aug_rows


def hessian_tries(has_ineq: bool, has_bounds: bool, settled: bool) -> list[tuple[float, bool, bool]]:
    """The convexification's tries (factor of ρ, augment the active inequalities, augment the held
    bounds) in order, each a different P; ``settled``: the last two QPs held the same bounds. A try
    whose augmentation has nothing to augment is left out: without active inequalities 10⁴ρ is
    not tried, and the tries are ρ, 100ρ, then the held bounds with ρ and 100ρ (measured: 10⁴ρ on
    the torque move at N = 800 replaced the cost Hessian at an early iterate and cost a convex
    solve)."""
    out: list[tuple[float, bool, bool]] = []
    for factor, ineq, bounds in (_TRIES_SETTLED if settled else _TRIES_UNSETTLED):
        if ineq and not has_ineq and not (bounds and has_bounds):
            continue
        t = (factor, ineq and has_ineq, bounds and has_bounds)
        if t not in out:
            out.append(t)
    return out


def active_inequalities(run: Run, ev: Evaluation) -> tuple[Array, Array]:
    """Masks of the nonconvex inequalities active at z̄ with a positive multiplier."""
    out = []
    for vals, lam in ((ev.g, run.ineq_duals[0]), (ev.c, run.ineq_duals[1])):
        if vals is None or lam is None:
            out.append(np.zeros((0, 0), dtype=bool))
        else:
            out.append((vals >= -1e-7) & (lam > 1e-9 * (1.0 + float(np.max(lam)))))
    return out[0], out[1]


def _inequality_augmentation(run: Run, act_g: Array, act_c: Array, rho: float) -> Array:
    """ρ Σ GᵀG over the active inequality rows, per interval ``(N, nz, nz)`` (node N has no
    block: it is left out, as its curvature is)."""
    ev, N, nx, nu = run.evaluation, run.nlp.N, run.nlp.nx, run.nlp.nu
    out = np.zeros_like(run.qp.cost_hess)
    if act_g.size and ev.G is not None:
        G = ev.G[:N] * act_g[:N, :, None]
        out[:, :nx, :nx] += rho * np.einsum("kia,kib->kab", G, G)
    if act_c.size and ev.Cx is not None and ev.Cu is not None:
        C = np.concatenate([ev.Cx, ev.Cu], axis=2) * act_c[:, :, None]
        out[:, :nx + nu, :nx + nu] += rho * np.einsum("kia,kib->kab", C, C)
    return out


def _exact_hessian(run: Run) -> Array:
    nlp, eps = run.nlp, run.scale_eps
    assert run.duals is not None
    hl = dynamics_hessian(nlp, run.x[:-1], run.u, run.p, -run.duals, eps) + run.qp.cost_hess
    return hl + inequality_hessian(nlp, run.x, run.u, run.ineq_duals[0], run.ineq_duals[1], eps)


def choose_hessian(run: Run) -> HessianChoice:
    """The QP Hessian for this iteration (see the module docstring); sets it on the SCvx QP."""
    qp = run.qp
    cost = HessianChoice(qp.cost_hess, qp.cost_hess)
    settings = run.settings
    if settings.hessian != "exact" or run.duals is None or run.evaluation.infeasibility[0] > settings.exact_below:
        return cost
    t0 = time.perf_counter()
    hl = _exact_hessian(run)
    rho = run.settings.aug_factor * (1.0 + float(np.max(np.abs(hl))))
    zb, scale = run.zbar, run.scale
    on_bound = (run.nlp.z_hi - zb <= 1e-9 * scale) | (zb - run.nlp.z_lo <= 1e-9 * scale)
    if run.bound_hint is not None:  # only bounds the last QP held: ½ρd² on one about to be released slows it
        on_bound &= np.logical_or(*run.bound_hint)
    act_g, act_c = active_inequalities(run, run.evaluation)
    choice = cost
    for factor, ineq, bounds in hessian_tries(bool(act_g.any() or act_c.any()), bool(on_bound.any()), run.settled):
        rho_t = factor * rho
        blocks = hl + _inequality_augmentation(run, act_g, act_c, rho_t) if ineq else hl
        trial = HessianChoice(hl, blocks, run.evaluation, rho_t, on_bound.astype(float) if bounds else None,
                              (act_g, act_c) if ineq else None, exact=True)
        trial.apply(qp)
        if qp.box_hessian_positive():  # P on (dx, du, dp) is the same in every variant
            choice = trial
            break
    else:
        run.say("     exact Hessian not positive on the constraints' null space: cost Hessian used")
    run.tick("hessian", t0)
    return choice
