"""The QP Hessian of an iteration: the cost's, or the exact Lagrangian Hessian made convex.

Near a solution (defect below ``exact_below``, multipliers known) the Hessian is
H = ∇²J + ∇²(μᵀF) + Σ λ∇²(inequalities), augmented by ρ(CᵀC + EᵀE): zero on every step that
satisfies the linearised dynamics and boundary conditions, and positive definite (Finsler) when
H is positive on their null space. Tried with ρ and 100ρ; then with the active bounds and
inequalities augmented too (that holds them on their face, so only when needed). When no try is
positive definite the cost Hessian is used.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..model import Array
from .hessians import dynamics_hessian, inequality_hessian
from .program import Evaluation
from .state import Run
from .subqp import SubQP

__all__ = ["HessianChoice", "active_inequalities", "choose_hessian"]


@dataclass(frozen=True)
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
    ev, N, nx, nu = run.ev, run.nlp.N, run.nlp.nx, run.nlp.nu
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
    if run.st.hessian != "exact" or run.duals is None or run.ev.infeasibility[0] > run.st.exact_below:
        return cost
    t0 = time.perf_counter()
    hl = _exact_hessian(run)
    rho = run.st.aug_factor * (1.0 + float(np.max(np.abs(hl))))
    zb, scale = run.zbar, run.scale
    on_bound = (run.nlp.z_hi - zb <= 1e-9 * scale) | (zb - run.nlp.z_lo <= 1e-9 * scale)
    if run.bound_hint is not None:  # only bounds the last QP held: ½ρd² on one about to be released slows it
        on_bound &= np.logical_or(*run.bound_hint)
    act_g, act_c = active_inequalities(run, run.ev)
    choice = cost
    for rho_t, with_active in ((rho, False), (100.0 * rho, False), (rho, True), (100.0 * rho, True)):
        blocks = hl + _inequality_augmentation(run, act_g, act_c, rho_t) if with_active else hl
        trial = HessianChoice(hl, blocks, run.ev, rho_t, on_bound.astype(float) if with_active else None,
                              (act_g, act_c) if with_active else None, exact=True)
        trial.apply(qp)
        if qp.box_hessian_positive():  # P on (dx, du, dp) is the same in every variant
            choice = trial
            break
    else:
        run.say("     exact Hessian not positive on the constraints' null space: cost Hessian used")
    run.tick("hessian", t0)
    return choice
