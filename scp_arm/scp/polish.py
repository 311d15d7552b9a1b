"""Newton–Lagrange steps on the KKT system of the active set that SCP has identified.

Bounds active at the SCP iterate and the boundary conditions fix their variables; active
nonconvex inequalities become equalities. The Hessian is the exact Lagrangian Hessian (not
convexified). A bound or inequality whose multiplier comes out with the wrong sign is released,
a violated one is added, and the round repeated. The polished point is accepted only when the
defect vanishes, nothing is violated, every multiplier has the right sign, the reduced Hessian
is positive (a strict local minimum) and the point moved only locally.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._io import c_output_silenced
from .active_set import ActiveSetBackend
from .hessians import dynamics_hessian, inequality_hessian, reduced_hessian_positive
from .program import NLP, Evaluation, evaluate
from .settings import SCPSettings
from .subqp import SubQP
from .types import Array

__all__ = ["PolishOutcome", "newton_polish"]

Mask = np.ndarray  # boolean arrays
Ints = np.ndarray  # index arrays

#: Newton steps per round of the active set
_NEWTON_STEPS = 8
#: a scaled Newton step this small that shrank by less than 4× is at the rounding floor of the
#: KKT solve (1e-10 … 1e-9 at N = 800, measured): the run stops there instead of taking all
#: _NEWTON_STEPS (the converged-step test 1e-12 is below that floor on long grids)
_STEP_FLOOR = 1e-8


@dataclass(frozen=True, eq=False)
class PolishOutcome:
    ok: bool
    x: Array
    u: Array
    p: Array
    reason: str
    steps: int  # Newton steps taken
    ev: Evaluation | None = None  # the NLP evaluated at the polished point (when ok)


@dataclass
class _ActiveSet:
    """Masks: bounds (over z) held at their upper / lower value, active inequalities."""

    at_hi: Mask
    at_lo: Mask
    g: Mask  # (N+1, m)
    c: Mask  # (N, q)

    def rows(self, qp: SubQP) -> tuple[Ints, Ints, Ints]:
        """(flat indices of active g, of active c, their rows in the QP's A)."""
        g_rows, c_rows = np.flatnonzero(self.g.ravel()), np.flatnonzero(self.c.ravel())
        return g_rows, c_rows, np.concatenate([qp.row_g + g_rows, qp.row_c + c_rows])


class _NewtonFailedError(Exception):
    """The Newton run failed; the message says why."""


def newton_polish(nlp: NLP, qp: SubQP, x: Array, u: Array, p: Array, mu: Array, scale: Array,
                  st: SCPSettings, say: Callable[[str], None] | None = None,
                  hint: tuple[Mask, Mask] | None = None,
                  ineq_hint: tuple[Mask, Mask] | None = None, banded: SubQP | None = None) -> PolishOutcome:
    """Polish (x, u, p) with dynamics multipliers ``mu`` ``(N, nx)``; ``hint`` / ``ineq_hint``
    are the bounds and inequalities the last QP held with a positive multiplier. ``banded``: a
    QP variant with the same rows whose backend has a banded KKT matrix (stage order), used for
    the Newton steps instead of a sparse LU of the assembled system."""
    polisher = _Polisher(nlp, qp, st, scale, say or (lambda _m: None), np.concatenate([x.ravel(), u.ravel(), p]))
    if banded is not None and isinstance(banded.backend, ActiveSetBackend) and not banded.diagonal_p:
        polisher.banded = banded
    with np.errstate(all="ignore"):  # a diverging Newton run is detected and declined, not warned about
        ok, z, reason = polisher.run(polisher.active_set(x, u, hint, ineq_hint), mu)
    xx, uu, pp = polisher.unpack(z) if ok else (x, u, p)
    return PolishOutcome(ok, xx.copy(), uu.copy(), pp.copy(), reason, polisher.steps, polisher.final_ev if ok else None)


class _Polisher:
    def __init__(self, nlp: NLP, qp: SubQP, st: SCPSettings, scale: Array, say: Callable[[str], None],
                 z_start: Array) -> None:
        self.nlp, self.qp, self.settings, self.scale, self.say, self.z_start = nlp, qp, st, scale, say, z_start
        self.lo, self.hi = nlp.z_lo, nlp.z_hi
        N, nx, nu = nlp.N, nlp.nx, nlp.nu
        self.bc_fixed = np.zeros(qp.n_box, dtype=bool)
        self.bc_fixed[qp.o_x + qp.bc0] = True
        self.bc_fixed[qp.o_x + N * nx + qp.bcN] = True
        self.eps = np.concatenate([scale[:nx], scale[qp.o_u:qp.o_u + nu], scale[qp.o_p:]]) * st.hessian_eps
        self.steps = 0
        self.banded: SubQP | None = None
        self._blocks = np.zeros(0)  # the banded path's last Hessian blocks
        self.final_ev: Evaluation | None = None  # the evaluation of the last point checked

    def unpack(self, z: Array) -> tuple[Array, Array, Array]:
        N, nx, nu, qp = self.nlp.N, self.nlp.nx, self.nlp.nu, self.qp
        return z[:qp.o_u].reshape(N + 1, nx), z[qp.o_u:qp.o_p].reshape(N, nu), z[qp.o_p:]

    def active_set(self, x: Array, u: Array, hint: tuple[Mask, Mask] | None,
                   ineq_hint: tuple[Mask, Mask] | None) -> _ActiveSet:
        """Bounds within 1e-7·scale and inequalities within 1e-7 of active, sharpened by the QP's
        multipliers; inequalities at nodes the boundary conditions fix are left out (zero rows)."""
        nlp, z = self.nlp, self.z_start
        tol = 1e-7 * self.scale
        at_hi, at_lo = self.hi - z <= tol, z - self.lo <= tol
        if hint is not None:
            at_hi, at_lo = at_hi & hint[0], at_lo & hint[1]
        node_fixed = np.all(self.bc_fixed[: (nlp.N + 1) * nlp.nx].reshape(nlp.N + 1, nlp.nx), axis=1)
        g = np.zeros((nlp.N + 1, nlp.n_state_ineq), dtype=bool)
        c = np.zeros((nlp.N, nlp.n_stage_ineq), dtype=bool)
        if nlp.state_ineq is not None:
            g = (nlp.state_ineq(x)[0] >= -1e-7) & ~node_fixed[:, None]
            if ineq_hint is not None and ineq_hint[0].size:
                g &= ineq_hint[0]
        if nlp.stage_ineq is not None:
            c = nlp.stage_ineq(x[:-1], u)[0] >= -1e-7
            if ineq_hint is not None and ineq_hint[1].size:
                c &= ineq_hint[1]
        return _ActiveSet(at_hi, at_lo, g, c)

    def _linearise(self, z: Array, act: _ActiveSet) -> tuple[Array, sp.csc_matrix, Array]:
        """(active constraint values, their Jacobian on (dx, du, dp), the cost gradient)."""
        nlp, qp = self.nlp, self.qp
        xx, uu, pp = self.unpack(z)
        ev = self.final_ev = evaluate(nlp, xx, uu, pp)
        g_rows, c_rows, ineq_rows = act.rows(qp)
        vals = [-ev.defect.ravel()]
        if ev.g is not None:
            vals.append(ev.g.ravel()[g_rows])
        if ev.c is not None:
            vals.append(ev.c.ravel()[c_rows])
        qp.set_jacobians(ev)
        jac = qp.A[np.concatenate([np.arange(nlp.N * nlp.nx), ineq_rows]), :qp.n_box]
        grad = nlp.cost_gradient(uu)
        return np.concatenate(vals), jac, grad

    def _multipliers(self, lam: Array, act: _ActiveSet) -> tuple[Array, Array]:
        """The inequality multipliers of the active rows, as ``(N+1, m)`` and ``(N, q)``."""
        nlp = self.nlp
        N, nx, mg, mc = nlp.N, nlp.nx, nlp.n_state_ineq, nlp.n_stage_ineq
        g_rows, c_rows, _ = act.rows(self.qp)
        lg, lc = np.zeros((N + 1) * mg), np.zeros(N * mc)
        lg[g_rows] = lam[N * nx:N * nx + g_rows.size]
        lc[c_rows] = lam[N * nx + g_rows.size:]
        return lg.reshape(N + 1, mg), lc.reshape(N, mc)

    def _hessian_blocks(self, z: Array, lam: Array, act: _ActiveSet) -> Array:
        """The Lagrangian's per-interval Hessian blocks ``(N, nz, nz)``."""
        nlp = self.nlp
        xx, uu, pp = self.unpack(z)
        w = -lam[: nlp.N * nlp.nx].reshape(nlp.N, nlp.nx)
        hess = dynamics_hessian(nlp, xx[:-1], uu, pp, w, self.eps) + self.qp.cost_hess
        if act.rows(self.qp)[2].size:
            hess = hess + inequality_hessian(nlp, xx, uu, *self._multipliers(lam, act), self.eps)
        return hess

    def _hessian(self, z: Array, lam: Array, act: _ActiveSet, free: Ints) -> sp.csc_matrix:
        return self.qp.full_hessian(self._hessian_blocks(z, lam, act))[free][:, free]

    def _banded_step(self, band: SubQP, z: Array, ev: Evaluation, blocks: Array, act: _ActiveSet, held: Mask
                     ) -> tuple[Array, Array, float]:
        """The Newton step on the banded KKT matrix at z (``ev``: the NLP evaluated there): (d on
        every variable, λ ordered as the sparse path's, the largest dynamics defect)."""
        nlp = self.nlp
        uu = self.unpack(z)[1]
        band.set_curvature(blocks)
        band.set_jacobians(ev)
        assert isinstance(band.backend, ActiveSetBackend)
        kkt = band.backend.kkt(band.P, band.A)
        lay = band.backend.lay
        vp, rp = lay.var_pos, lay.row_pos
        g_rows, c_rows, _ = act.rows(self.qp)
        on_rows = np.concatenate([band.row_g + g_rows, band.row_c + c_rows])
        rhs = np.zeros(lay.n_kkt)
        rhs[vp] = -nlp.cost_gradient(uu)
        rhs[rp[: nlp.N * nlp.nx]] = ev.defect.ravel()
        if ev.g is not None:
            rhs[rp[band.row_g + g_rows]] = -ev.g.ravel()[g_rows]
        if ev.c is not None:
            rhs[rp[band.row_c + c_rows]] = -ev.c.ravel()[c_rows]
        off = np.ones(band.m, dtype=bool)
        off[on_rows] = False
        off_pos = rp[lay.gen_rows[off[lay.gen_rows]]]
        rhs[vp[held]] = 0.0
        w = kkt.solve(rhs, np.concatenate([vp[held], off_pos]))
        if w is None:
            raise _NewtonFailedError("singular KKT system")
        return w[vp], np.concatenate([w[rp[: nlp.N * nlp.nx]], w[rp[on_rows]]]), float(np.max(np.abs(ev.defect)))

    def _newton(self, act: _ActiveSet, mu: Array) -> tuple[Array, Array, sp.csc_matrix | None, Ints]:
        """Newton steps on the KKT system with the variables in ``act`` fixed; returns
        (z, λ, the reduced Hessian on the free variables — None on the banded path, whose
        per-interval blocks are kept in ``_blocks`` —, the free variables)."""
        free = np.flatnonzero(~(act.at_hi | act.at_lo | self.bc_fixed))
        z = self.z_start.copy()
        z[act.at_hi], z[act.at_lo] = self.hi[act.at_hi], self.lo[act.at_lo]
        lam = np.concatenate([mu.ravel(), np.zeros(act.rows(self.qp)[2].size)])
        hess_mat, last_step, prev_step = None, math.inf, math.inf
        o_p, scale = self.qp.o_p, self.scale[free]
        band, blocks = self.banded, None
        held = act.at_hi | act.at_lo | self.bc_fixed
        for _ in range(_NEWTON_STEPS):
            self.steps += 1
            if band is not None:  # the banded KKT matrix in stage order
                ev = evaluate(self.nlp, *self.unpack(z))  # first: the Hessian's RK4 sweep reuses its stages
                if blocks is None or last_step > 1e-3:  # the last Hessian once the steps are small
                    blocks = self._hessian_blocks(z, lam, act)
                d_all, lam, c_norm = self._banded_step(band, z, ev, blocks, act, held)
                d = d_all[free]
            else:
                c, jac, grad = self._linearise(z, act)
                if hess_mat is None or last_step > 1e-6:  # reuse the Hessian once the steps are small
                    hess_mat = self._hessian(z, lam, act, free)
                cf = jac[:, free]
                if free.size > cf.shape[0] and not np.any(hess_mat.data):  # would be singular (SuperLU warns)
                    raise _NewtonFailedError("no curvature and fewer active constraints than free variables: "
                                             "a face of optimal points, not a vertex")
                kkt = sp.bmat([[hess_mat, cf.T], [cf, None]], format="csc")
                try:
                    with c_output_silenced():  # a singular system: SuperLU's BLAS prints before raising
                        sol = spla.splu(kkt).solve(np.concatenate([-grad[free], -c]))
                except RuntimeError as exc:  # singular KKT matrix
                    raise _NewtonFailedError(f"singular KKT system: {exc}") from None
                if not np.all(np.isfinite(sol)):
                    raise _NewtonFailedError("non-finite Newton step")
                d = sol[: free.size]
                lam = sol[free.size:]
                c_norm = float(np.max(np.abs(c)))
            if not np.all(np.isfinite(z[free] + d)) or np.max(np.abs(d) / scale) > 1e3:
                raise _NewtonFailedError("the Newton iteration diverged")
            z[free] += d
            prev_step, last_step = last_step, float(np.max(np.abs(d) / scale))
            self.say(f"     newton {self.steps}: |c| {c_norm:.2e}  step {last_step:.2e}")
            if last_step <= 1e-12 or (last_step <= _STEP_FLOOR and (last_step > 0.25 * prev_step
                                                                   or last_step * last_step <= 1e-12 * prev_step)):
                # converged; at the rounding floor (a step that no longer shrinks); or converging so fast
                # that the next step, at most this one times the last ratio, would be below 1e-12
                break
            if np.any(z[o_p:] < self.lo[o_p:]) or np.any(z[o_p:] > self.hi[o_p:]):
                break  # a parameter left its bounds (h ≤ 0 has no dynamics): fix it and retry
        if band is not None:  # the check's curvature: the blocks of the last step
            assert blocks is not None
            self._blocks = blocks
            hess_mat = None
        return z, lam, hess_mat, free

    def run(self, act: _ActiveSet, mu: Array) -> tuple[bool, Array, str]:
        """Rounds of Newton runs and active-set corrections; (ok, z, reason)."""
        N, nx = self.nlp.N, self.nlp.nx
        for rnd in range(self.settings.polish_rounds):
            try:
                z, lam, hess_mat, free = self._newton(act, mu)
                verdict = self._check(act, z, lam, hess_mat, free, rnd)
            except _NewtonFailedError as exc:
                return False, self.z_start, str(exc)
            if verdict == "ok":
                return True, z, "ok"
            mu = lam[: N * nx]
        return False, self.z_start, f"the active set did not settle in {self.settings.polish_rounds} rounds"

    def _banded_check(self, band: SubQP, act: _ActiveSet, z: Array, lam: Array, free: Ints
                      ) -> tuple[float, bool, Array, Array] | None:
        """(defect, reduced Hessian shown positive, ∇J + Jᵀλ over z, ∇J) on the banded matrix:
        H + ρ(CᵀC + EᵀE + Σ active rows' GᵀG) positive definite — banded Cholesky in stage order —
        proves dᵀHd > 0 on the null space of the active constraints for any ρ (Finsler's easy
        direction). None when an active row at node N on a free state would be left out."""
        nlp, qp = self.nlp, self.qp
        N, nx, nu = nlp.N, nlp.nx, nlp.nu
        held = np.ones(qp.n_box, dtype=bool)
        held[free] = False
        if np.any(band.prox) or (act.g[N].any() and not held[qp.o_x + N * nx:qp.o_u].all()):
            return None
        xx, uu, pp = self.unpack(z)
        ev = self.final_ev = evaluate(nlp, xx, uu, pp)
        band.set_jacobians(ev)
        g_rows, c_rows, _ = act.rows(qp)
        zfull = np.zeros(band.m)
        zfull[: N * nx] = lam[: N * nx]
        zfull[band.row_g + g_rows] = lam[N * nx:N * nx + g_rows.size]
        zfull[band.row_c + c_rows] = lam[N * nx + g_rows.size:]
        grad = nlp.cost_gradient(uu)
        r = grad + band.A.T @ zfull
        blocks = self._blocks.copy()
        parts = [ev.A, ev.B]
        if ev.G is not None:
            G = ev.G[:N] * act.g[:N, :, None]
            parts.append(G)
        if ev.Cx is not None and ev.Cu is not None:
            C = np.concatenate([ev.Cx, ev.Cu], axis=2) * act.c[:, :, None]
            parts.append(C)
        jmax = max(1.0, *(float(np.max(np.abs(a), initial=0.0)) for a in parts))
        rho = 1e4 * (1.0 + float(np.max(np.abs(blocks)))) / (jmax * jmax)
        if ev.G is not None:
            blocks[:, :nx, :nx] += rho * np.einsum("kia,kib->kab", G, G)
        if ev.Cx is not None and ev.Cu is not None:
            blocks[:, :nx + nu, :nx + nu] += rho * np.einsum("kia,kib->kab", C, C)
        band.set_hessian(blocks, ev, rho, held.astype(float))
        return float(np.max(np.abs(ev.defect))), band.box_hessian_positive(), r, grad

    def _check(self, act: _ActiveSet, z: Array, lam: Array, hess_mat: sp.csc_matrix | None, free: Ints,
               rnd: int) -> str:
        """"ok", or "retry" after correcting ``act`` in place; raises when the run fails."""
        st, scale, N, nx = self.settings, self.scale, self.nlp.N, self.nlp.nx
        over, under = z > self.hi + 1e-12 * scale, z < self.lo - 1e-12 * scale
        self.say(f"     round {rnd}: {int(act.at_hi.sum() + act.at_lo.sum())} active bounds, "
                 f"{int(over.sum() + under.sum())} violated")
        if over.any() or under.any():  # add the violated bounds to the active set, try again
            act.at_hi |= over
            act.at_lo |= under
            return "retry"
        parts = None if self.banded is None else self._banded_check(self.banded, act, z, lam, free)
        if parts is None:
            if hess_mat is None:
                hess_mat = self.qp.full_hessian(self._blocks)[free][:, free]
            c, jac, grad = self._linearise(z, act)
            defect = float(np.max(np.abs(c[: N * nx])))
            parts = defect, reduced_hessian_positive(hess_mat, jac[:, free]), grad + jac.T @ lam, grad
        defect, positive, r, grad = parts
        if defect > 1e-2 * st.defect_tol:
            raise _NewtonFailedError(f"Newton did not converge (defect {defect:.1e})")
        if float(np.max(np.abs(z - self.z_start) / scale)) > st.polish_max_move:
            raise _NewtonFailedError("the polish moved away from the SCP iterate")
        if not positive:
            raise _NewtonFailedError("second-order sufficiency not shown (reduced Hessian not positive)")
        if self._add_violated_inequalities(act, z, rnd):
            return "retry"
        return self._release_wrong_signs(act, lam, r, grad, rnd)

    def _add_violated_inequalities(self, act: _ActiveSet, z: Array, rnd: int) -> bool:
        nlp, tol = self.nlp, 1e-2 * self.settings.constraint_tol
        xx, uu, _ = self.unpack(z)
        viol_g, viol_c = np.zeros_like(act.g), np.zeros_like(act.c)
        if nlp.state_ineq is not None:
            viol_g = (nlp.state_ineq(xx)[0] > tol) & ~act.g
        if nlp.stage_ineq is not None:
            viol_c = (nlp.stage_ineq(xx[:-1], uu)[0] > tol) & ~act.c
        if not (viol_g.any() or viol_c.any()):
            return False
        act.g |= viol_g
        act.c |= viol_c
        self.say(f"     round {rnd}: {int(viol_g.sum() + viol_c.sum())} inequalities violated")
        return True

    def _release_wrong_signs(self, act: _ActiveSet, lam: Array, r: Array, grad: Array, rnd: int) -> str:
        """Release inequalities, then bounds, whose multipliers have the wrong sign; "ok" if none.
        At an upper bound (∇f + Jᵀλ)_b ≤ 0 is right, at a lower bound ≥ 0."""
        N, nx = self.nlp.N, self.nlp.nx
        lam_g, lam_c = self._multipliers(lam, act)
        tol_l = 1e-8 * (1.0 + float(np.max(np.abs(lam[N * nx:]), initial=0.0)))
        wrong_g, wrong_c = act.g & (lam_g < -tol_l), act.c & (lam_c < -tol_l)
        tol_r = 1e-8 * (1.0 + float(np.max(np.abs(grad))))
        wrong_hi = act.at_hi & ~self.bc_fixed & (r > tol_r)
        wrong_lo = act.at_lo & ~self.bc_fixed & (r < -tol_r)
        n_wrong = int(wrong_hi.sum() + wrong_lo.sum() + wrong_g.sum() + wrong_c.sum())
        self.say(f"     round {rnd}: {n_wrong} with wrong-signed multipliers")
        if not n_wrong:
            return "ok"
        if wrong_g.any() or wrong_c.any():  # the inequalities first
            act.g &= ~wrong_g
            act.c &= ~wrong_c
        elif rnd < self.settings.polish_rounds // 3:  # all wrong bounds in the first rounds ...
            act.at_hi &= ~wrong_hi
            act.at_lo &= ~wrong_lo
        else:  # ... then the most wrong-signed one at a time (that avoids cycling)
            worst = int(np.argmax(np.where(wrong_hi, r, 0.0) - np.where(wrong_lo, r, 0.0)))
            act.at_hi[worst] = act.at_lo[worst] = False
        return "retry"
