"""A primal–dual interior point on a banded Cholesky factor, for the trust-region QPs of large N.

The trust-region QP without virtual controls, parameters or inequality rows is

    min ½yᵀPy + qᵀy  s.t.  dynamics rows E y = e, boundary conditions y_j = b_j, l ≤ y ≤ u

(the box: the trust region intersected with the variables' bounds). Mehrotra's predictor–corrector
keeps y strictly inside the box. Its Newton systems [P + Σ, Eᵀ; E, 0] (Σ = z_l/(y − l) +
z_u/(u − y)) are solved through the regularised Schur complement

    M = P + Σ + EᵀE/δ,    M Δy = r₁ + Eᵀr₂/δ,    Δλ = (E Δy − r₂)/δ,

the O(δ) error of each direction absorbed by the iteration, whose residuals and stopping test are
on the exact system (refining each solve changed no iteration count and cost 30 % more time). In
stage order (x_k, u_k, x_{k+1} …) M is a symmetric positive definite band matrix of half-bandwidth
≈ 2nx + nu — one LAPACK banded Cholesky (``dpbtrf``: O(N) work; 0.36 ms at N = 800 against 1.6 ms
for the banded LU of the KKT matrix) per iteration. Anything but a solution — no convergence, a
factorisation that fails, a non-finite iterate — is handed to ``fallback`` (Clarabel), so an
infeasible QP gets its certificate there.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack

from .active_set import StageLayout
from .backend import QPBackend, QPSolution, recent
from .types import Array

__all__ = ["BandedIPMBackend"]

Ints = np.ndarray

#: Mehrotra iterations before the QP is handed over
MAX_ITER = 60
#: fraction of the step to the boundary taken
STEP_FRACTION = 0.995
#: δ of the regularised Schur complement
DELTA = 1e-8


class BandedIPMBackend:
    """Mehrotra's interior point on the banded Cholesky factor of P + Σ + EᵀE/δ; ``fallback``
    when it does not converge. ``fallbacks`` counts the QPs handed over, ``answered`` those it
    solved, ``iterations`` the last solve's."""

    #: index maps of recently seen patterns, per process (every QP of a structure shares them)
    _shared: ClassVar[OrderedDict[bytes, _Maps]] = OrderedDict()
    _KEPT: ClassVar[int] = 8

    def __init__(self, layout: StageLayout, fallback: QPBackend, tol: float) -> None:
        if layout.gen_rows.size:
            raise ValueError("the banded interior point takes bounds only, no inequality rows")
        self.lay, self.fallback, self.tol = layout, fallback, tol
        self.fallbacks = 0
        self.answered = 0
        self.iterations = 0
        self._maps: _Maps | None = None

    # ------------------------------------------------------------------ structure
    def _structure(self, P: sp.csc_matrix, A: sp.csc_matrix) -> _Maps:
        """Index maps of one pattern (P's upper triangle and A): where each value goes."""
        lay = self.lay
        n = lay.n
        m_dyn = lay.dyn_rows.size
        if not np.array_equal(lay.dyn_rows, np.arange(m_dyn)):
            raise ValueError("the dynamics rows must come first")
        fixed = np.zeros(n, dtype=bool)
        fixed[lay.bc_vars] = True
        order = np.argsort(lay.var_pos, kind="stable")
        free = order[~fixed[order]]  # the free variables in stage order
        at = np.full(n, -1, dtype=np.int64)
        at[free] = np.arange(free.size)
        nf = free.size
        # P's entries (upper triangle) as the full symmetric matrix: (row, col, index into P.data)
        pc = np.repeat(np.arange(n), np.diff(P.indptr))
        pr = P.indices
        off = pr != pc
        rows = np.concatenate([pr, pc[off]])
        cols = np.concatenate([pc, pr[off]])
        pidx = np.concatenate([np.arange(P.nnz), np.flatnonzero(off)])
        # A's dynamics entries: (row, col, index into A.data)
        ac = np.repeat(np.arange(n), np.diff(A.indptr))
        ein = np.flatnonzero(A.indices < m_dyn)
        er, ec = A.indices[ein], ac[ein]
        # the free part: P_ff (CSR in stage order), E_f and E_fᵀ, the held columns
        fp = (at[rows] >= 0) & (at[cols] >= 0)
        p_ff = _csr(at[rows[fp]], at[cols[fp]], pidx[fp], (nf, nf))
        hp = (at[rows] >= 0) & fixed[cols]
        p_fh = _csr(at[rows[hp]], cols[hp], pidx[hp], (nf, n))
        fe = at[ec] >= 0
        e_f = _csr(er[fe], at[ec[fe]], ein[fe], (m_dyn, nf))
        e_ft = _csr(at[ec[fe]], er[fe], ein[fe], (nf, m_dyn))
        e_h = _csr(er[~fe], ec[~fe], ein[~fe], (m_dyn, n))
        # M = P_ff + E_fᵀE_f/δ in LAPACK's upper band: P's entries, then every pair of entries in a row of E
        r_f, c_f = at[rows[fp]], at[cols[fp]]
        upp = r_f <= c_f
        kd_p = int(np.max(c_f[upp] - r_f[upp], initial=0))
        order_e = np.lexsort((at[ec[fe]], er[fe]))
        e_rows, e_cols, e_ids = er[fe][order_e], at[ec[fe]][order_e], ein[fe][order_e]
        starts = np.searchsorted(e_rows, np.arange(m_dyn + 1))
        width = int(np.max(np.diff(starts), initial=0))
        pa, pb = [], []
        for i in range(width):
            for j in range(i, width):
                has = starts[:-1] + j < starts[1:]
                pa.append(starts[:-1][has] + i)
                pb.append(starts[:-1][has] + j)
        ia, ib = np.concatenate(pa), np.concatenate(pb)
        ca, cb = e_cols[ia], e_cols[ib]
        lo_c, hi_c = np.minimum(ca, cb), np.maximum(ca, cb)
        kd = max(kd_p, int(np.max(hi_c - lo_c, initial=0)))
        band_p = (kd + r_f[upp] - c_f[upp]) * nf + c_f[upp]  # flat positions in (kd+1, nf) C order
        band_e = (kd + lo_c - hi_c) * nf + hi_c
        return _Maps(free, nf, kd, p_ff, p_fh, e_f, e_ft, e_h, pidx[fp][upp], band_p, e_ids[ia], e_ids[ib], band_e)

    # ------------------------------------------------------------------ solve
    def solve(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution:
        if self._maps is None:
            lay = self.lay
            key = b"|".join(a.tobytes() for a in (lay.var_pos, lay.bc_vars, lay.hi_vars, lay.lo_vars, P.indptr,
                                                   P.indices, A.indptr, A.indices))
            self._maps = recent(BandedIPMBackend._shared, key, BandedIPMBackend._KEPT, lambda: self._structure(P, A))
        with np.errstate(all="ignore"):
            sol = self._solve(P, q, A, b)
        if sol is not None:
            self.answered += 1
            return sol
        self.fallbacks += 1
        return self.fallback.solve(P, q, A, b)

    def _free_qp(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> _FreeQP | None:
        """The QP in the free variables (stage order), the held ones' terms moved to q and e, and
        M's band without Σ; None when a held value or the box is inconsistent (Clarabel says why)."""
        lay, mp = self.lay, self._maps
        assert mp is not None
        n, nf, kd, free = lay.n, mp.nf, mp.kd, mp.free
        ub_all, lb_all = np.full(n, np.inf), np.full(n, -np.inf)
        ub_all[lay.hi_vars] = b[lay.hi_rows]
        lb_all[lay.lo_vars] = -b[lay.lo_rows]
        y_all = np.zeros(n)
        y_all[lay.bc_vars] = fv = b[lay.bc_rows]
        slack = self.tol * (1.0 + np.abs(fv))
        if np.any(fv > ub_all[lay.bc_vars] + slack) or np.any(fv < lb_all[lay.bc_vars] - slack):
            return None
        ub, lb = ub_all[free], lb_all[free]
        if np.any(lb >= ub):
            return None
        ab0 = np.bincount(mp.band_e, weights=A.data[mp.e_a] * A.data[mp.e_b] / DELTA, minlength=(kd + 1) * nf)
        ab0 += np.bincount(mp.band_p, weights=P.data[mp.p_up], minlength=(kd + 1) * nf)
        iu_idx, il_idx = np.flatnonzero(np.isfinite(ub)), np.flatnonzero(np.isfinite(lb))
        return _FreeQP(mp.load(mp.p_ff, P.data), mp.load(mp.e_f, A.data), mp.load(mp.e_ft, A.data),
                       q[free] + mp.load(mp.p_fh, P.data) @ y_all, b[lay.dyn_rows] - mp.load(mp.e_h, A.data) @ y_all,
                       ub, lb, ab0.reshape(kd + 1, nf).astype(float, copy=False), y_all, iu_idx, il_idx)

    def _solve(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution | None:
        qp = self._free_qp(P, q, A, b)
        if qp is None:
            return None
        mp = self._maps
        assert mp is not None
        tol, nf, free = self.tol, mp.nf, mp.free
        Pff, Ef, Eft, qf, e, ub, lb = qp.P, qp.E, qp.Et, qp.q, qp.e, qp.ub, qp.lb
        iu_idx, il_idx, iu, il, n_c = qp.iu_idx, qp.il_idx, qp.iu, qp.il, qp.n_c
        scale_q = 1.0 + float(np.max(np.abs(qf), initial=0.0))
        scale_e = 1.0 + float(np.max(np.abs(e), initial=0.0))
        both = np.isfinite(ub) & np.isfinite(lb)
        margin = np.where(both, np.minimum(0.01 * (ub - lb), 1.0), 1.0)
        y = np.clip(np.zeros(nf), lb + margin, ub - margin)
        lam = np.zeros(e.size)
        zu, zl = np.ones(iu_idx.size), np.ones(il_idx.size)
        for it in range(MAX_ITER):
            su, sl = ub[iu] - y[iu], y[il] - lb[il]
            py = Pff @ y
            grad = py + qf + Eft @ lam
            r_d = grad.copy()
            r_d[iu] += zu
            r_d[il] -= zl
            r_p = Ef @ y - e
            gap = float(su @ zu + sl @ zl)
            mu = gap / n_c
            obj = 0.5 * float(py @ y) + float(qf @ y)
            if (float(np.max(np.abs(r_d))) <= tol * scale_q
                    and float(np.max(np.abs(r_p), initial=0.0)) <= tol * scale_e
                    and gap <= tol * (1.0 + abs(obj))):
                self.iterations = it
                qp.y_all[free] = y
                return self._solution(P, q, A, qp.y_all, lam, zu, zl, free[iu_idx], free[il_idx])
            d = qp.direction(grad, r_p, su, sl, zu, zl, mu)
            if d is None:
                return None
            dy, dlam, dzu, dzl = d
            a = STEP_FRACTION * _step(su, -dy[iu], sl, dy[il], zu, dzu, zl, dzl)
            y = y + a * dy
            lam = lam + a * dlam
            zu, zl = zu + a * dzu, zl + a * dzl
            if not (np.all(np.isfinite(y)) and np.all(np.isfinite(lam))):
                return None
        return None

    def _solution(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, y: Array, lam: Array,
                  zu: Array, zl: Array, iu: Ints, il: Ints) -> QPSolution | None:
        """The answer in the backend's terms: y, every row's multiplier (a held variable's from
        its stationarity), the objective."""
        lay = self.lay
        z = np.zeros(lay.m)
        z[lay.dyn_rows] = lam
        zrow_u, zrow_l = np.zeros(lay.n), np.zeros(lay.n)
        zrow_u[iu] = zu
        zrow_l[il] = zl
        z[lay.hi_rows] = zrow_u[lay.hi_vars]
        z[lay.lo_rows] = zrow_l[lay.lo_vars]
        py = P @ y + P.T @ y - P.diagonal() * y
        grad = py + q + A[: lay.dyn_rows.size].T @ lam
        z[lay.bc_rows] = -grad[lay.bc_vars]
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
            return None
        return QPSolution("Solved", y, z, 0.5 * float(py @ y) + float(q @ y))


@dataclass(frozen=True)
class _FreeQP:
    """One QP in the free variables: P_ff, E_f, E_fᵀ (CSR), q and the dynamics' right-hand side
    with the held values' terms moved over, the box, M's band without Σ ``(kd+1, nf)``, every
    variable's value so far (the held ones' set), the boxed variables' indices; Mehrotra's
    direction from its iterate."""

    P: sp.csr_matrix
    E: sp.csr_matrix
    Et: sp.csr_matrix
    q: Array
    e: Array
    ub: Array
    lb: Array
    band: Array
    y_all: Array
    iu_idx: Ints
    il_idx: Ints

    @property
    def iu(self) -> Any:
        """The variables with an upper bound: a slice when all are (the trust region's QPs)."""
        return slice(None) if self.iu_idx.size == self.q.size else self.iu_idx

    @property
    def il(self) -> Any:
        return slice(None) if self.il_idx.size == self.q.size else self.il_idx

    @property
    def n_c(self) -> int:
        """Complementarity pairs (at least 1)."""
        return max(self.iu_idx.size + self.il_idx.size, 1)

    def newton(self, r1: Array, r2: Array, chol: Array) -> tuple[Array, Array] | None:
        """Δy, Δλ of [P + Σ, Eᵀ; E, −δI] [Δy; Δλ] = [r1; r2] through M's factor (the O(δ) error
        is the interior point's to absorb: its residuals are measured on the exact system)."""
        x, info = lapack.dpbtrs(chol, r1 + self.Et @ (r2 / DELTA))
        if info != 0:
            return None
        return x, (self.E @ x - r2) / DELTA

    def direction(self, grad: Array, r_p: Array, su: Array, sl: Array, zu: Array, zl: Array, mu: float
                  ) -> tuple[Array, Array, Array, Array] | None:
        """Mehrotra's (Δy, Δλ, Δz_u, Δz_l): one factorisation of M, the predictor (σ = 0),
        then the corrector with σ = (μ_aff/μ)³ and the second-order term."""
        iu, il = self.iu, self.il
        sig = np.zeros(self.q.size)  # Σ = z_u/s_u + z_l/s_l
        sig[iu] += zu / su
        sig[il] += zl / sl
        ab = np.array(self.band, order="F")  # a copy: M without Σ is kept for the next iteration
        ab[-1] += sig
        chol, info = lapack.dpbtrf(ab, overwrite_ab=1)
        if info != 0:
            return None
        out = self.newton(-grad, -r_p, chol)
        if out is None:
            return None
        dy = out[0]
        dzu = -zu + zu / su * dy[iu]
        dzl = -zl - zl / sl * dy[il]
        a = _step(su, -dy[iu], sl, dy[il], zu, dzu, zl, dzl)
        mu_aff = ((su - a * dy[iu]) @ (zu + a * dzu) + (sl + a * dy[il]) @ (zl + a * dzl)) / self.n_c
        sigma = min((mu_aff / mu) ** 3, 1.0) if mu > 0 else 0.0
        tu = sigma * mu + dy[iu] * dzu  # targets of s·z: σμ − Δs_aff Δz_aff (Δs_u = −Δy)
        tl = sigma * mu - dy[il] * dzl
        rhs = -grad
        rhs[iu] -= tu / su
        rhs[il] += tl / sl
        out = self.newton(rhs, -r_p, chol)
        if out is None:
            return None
        dy, dlam = out
        return dy, dlam, (tu - su * zu + zu * dy[iu]) / su, (tl - sl * zl - zl * dy[il]) / sl


@dataclass(frozen=True)
class _Maps:
    """Index maps of one pattern: the free variables in stage order, the matrices of the free
    part (data: indices into P.data or A.data), and where P's and EᵀE's products go in M's band."""

    free: Ints
    nf: int
    kd: int
    p_ff: sp.csr_matrix
    p_fh: sp.csr_matrix
    e_f: sp.csr_matrix
    e_ft: sp.csr_matrix
    e_h: sp.csr_matrix
    p_up: Ints
    band_p: Ints
    e_a: Ints
    e_b: Ints
    band_e: Ints

    @staticmethod
    def load(m: sp.csr_matrix, data: Array) -> sp.csr_matrix:
        """``m``'s pattern with the values ``data[m.data]``."""
        return sp.csr_matrix((data[m.data.astype(np.int64)], m.indices, m.indptr), shape=m.shape)


def _csr(r: Ints, c: Ints, idx: Ints, shape: tuple[int, int]) -> sp.csr_matrix:
    """A CSR pattern whose data are the indices ``idx`` (as floats; exact below 2⁵³)."""
    m = sp.coo_matrix((idx.astype(float), (r, c)), shape=shape).tocsr()
    m.sort_indices()
    return m


def _step(su: Array, dsu: Array, sl: Array, dsl: Array, zu: Array, dzu: Array, zl: Array, dzl: Array) -> float:
    """The largest α ≤ 1 keeping every slack and multiplier nonnegative."""
    v = np.concatenate([su, sl, zu, zl])
    dv = np.concatenate([dsu, dsl, dzu, dzl])
    ratio = np.divide(-v, dv, out=np.full(v.size, np.inf), where=dv < 0)
    return min(1.0, float(np.min(ratio, initial=np.inf)))
