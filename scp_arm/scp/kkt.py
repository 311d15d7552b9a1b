"""First-order optimality of a point of the NLP, checked without the solver that produced it.

At z = (x, u, p) the active constraints are collected — dynamics rows F(x_k, u_k, p) − x_{k+1}
(Jacobian [A_k, −I, B_k, P_k]), the fixed boundary values, the bounds within ``active_tol``
of z (scaled), the nonconvex inequalities within ``active_tol`` of zero — and the multipliers
are recomputed by least squares on the stationarity condition ∇J + Σ ν_i ∇c_i = 0 (one sparse
augmented system, rows normalised, variables scaled by their magnitudes); an active inequality
whose multiplier comes out negative is released and the rest solved again (a weakly active,
degenerate row carries no multiplier; at a point that is not stationary, releasing it leaves a
large stationarity residual). Reported relative to
‖∇J‖∞ (scaled), so that neither J's units nor its size matter:

* stationarity — ‖∇J + Σ ν_i ∇c_i‖∞ of the least-squares multipliers;
* sign — the largest wrong-signed inequality multiplier (an inequality can only push outward);
* complementarity — max ν_i · slack_i over the active inequalities;
* gap — |Σ ν_i c_i(z)| / max(|J|, ‖∇J‖), the Lagrangian's departure from J (the duality gap of a
  convex QP at these multipliers).

A point passes when all four are below the tolerance. For a convex QP that is a certificate of
global optimality (to the tolerance); for a nonconvex NLP, of a first-order point.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._io import c_output_silenced
from .program import NLP, Evaluation, evaluate
from .types import Array

__all__ = ["KKTCheck", "kkt_check"]


@dataclass(frozen=True)
class KKTCheck:
    """Scaled first-order residuals at a point (see the module docstring)."""

    stationarity: float
    sign: float
    complementarity: float
    gap: float
    active: int  # active inequality rows (bounds and nonconvex inequalities)

    @property
    def residual(self) -> float:
        """The largest of the four."""
        return max(self.stationarity, self.sign, self.complementarity, self.gap)


def kkt_check(nlp: NLP, x: Array, u: Array, p: Array | None = None, *, active_tol: float = 1e-6,
              fallback_above: float = 1e-5) -> KKTCheck:
    """The first-order residuals of (x ``(N+1, nx)``, u ``(N, nu)``, p ``(np,)``). The bounded
    least squares (slow: seconds at N = 100) runs only when the stationarity of the released-rows
    multipliers exceeds ``fallback_above`` (the gate's tolerance: below it the point passes anyway)."""
    N = nlp.N
    p = np.zeros(nlp.n_p) if p is None else np.asarray(p, dtype=float)
    ev = evaluate(nlp, x, u, p)
    sx, su, spp = nlp.magnitudes(x, u, p, _SCALE_FLOOR)
    scale = np.concatenate([np.tile(sx, N + 1), np.tile(su, N), spp])
    M, cval, ineq_start = _active_rows(nlp, ev, np.concatenate([x.ravel(), u.ravel(), p]), scale, active_tol)
    m = M.shape[0]
    # derivatives with respect to the scaled variables, each row normalised by its largest entry
    # (entry-wise on the CSR arrays: the same numbers as M·diag(scale) and diag(1/norms)·(...))
    row_of = np.repeat(np.arange(m), np.diff(M.indptr))
    vals = M.data * scale[M.indices]
    norms = np.zeros(m)
    np.maximum.at(norms, row_of, np.abs(vals))
    norms[norms == 0.0] = 1.0
    Ms = sp.csr_matrix((vals / norms[row_of], M.indices, M.indptr), shape=M.shape)
    g = nlp.cost_gradient(u) * scale
    gnorm = max(float(np.max(np.abs(g))), 1e-300)  # relative: J's own scale does not matter
    mult = _released_least_squares(Ms, g, ineq_start, gnorm)
    if mult is None:  # pragma: no cover - the regularised system is nonsingular
        return KKTCheck(math.inf, math.inf, math.inf, math.inf, m - ineq_start)
    stationarity = float(np.max(np.abs(g + Ms.T @ mult))) / gnorm
    if stationarity > fallback_above and m > ineq_start:  # dependent active rows: nonnegative multipliers
        mult, stationarity = _bounded_least_squares(Ms, g, ineq_start, mult, stationarity, gnorm)
    ineq = mult[ineq_start:]
    sign = float(max(0.0, -float(np.min(ineq)))) / gnorm if ineq.size else 0.0
    slack = -cval[ineq_start:] / norms[ineq_start:]
    complementarity = float(np.max(np.abs(ineq * slack))) / gnorm if ineq.size else 0.0
    # relative to J, or to the gradient's size where J vanishes (start = goal: J = 0 at u = 0, where
    # |J| is rounding and the ratio meaningless)
    gap = abs(float(mult @ (cval / norms))) / max(abs(ev.cost), gnorm)
    return KKTCheck(stationarity, sign, complementarity, gap, m - ineq_start)


#: refinement steps of the multipliers' least squares (each one more solve with the same factors)
_REFINE_STEPS = 3

#: the floor of a component's scale where the NLP gives no characteristic size (as the engine's default)
_SCALE_FLOOR = 1e-2


def _active_rows(nlp: NLP, ev: Evaluation, z: Array, scale: Array, active_tol: float
                 ) -> tuple[sp.csr_matrix, Array, int]:
    """The Jacobian rows of the equalities (dynamics, fixed boundary values) and of the active
    inequalities (bounds, nonconvex inequalities) at z, ``(m, nz)``; the constraint values
    ``(m,)``; the index of the first inequality row."""
    N, nx, nu, n_p = nlp.N, nlp.nx, nlp.nu, nlp.n_p
    nX, nU = (N + 1) * nx, N * nu
    nz = nX + nU + n_p
    ix = np.arange(nX).reshape(N + 1, nx)
    iu = nX + np.arange(nU).reshape(N, nu)
    ip = nX + nU + np.arange(n_p)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[Array] = []
    values: list[Array] = []  # the constraint value c_i(z) of every row
    n_rows = 0

    def add(r: np.ndarray, c: np.ndarray, v: Array, value: Array) -> None:
        """Entries (r + n_rows, c, v) of rows whose values are ``value`` (one per row)."""
        nonlocal n_rows
        rows.append((np.asarray(r) + n_rows).ravel())
        cols.append(np.asarray(c).ravel())
        vals.append(np.asarray(v, dtype=float).ravel())
        values.append(np.asarray(value, dtype=float).ravel())
        n_rows += int(np.asarray(value).size)

    # dynamics: row (k, i) = F_i(x_k, u_k, p) − x_{k+1, i}, Jacobian [A_k, −I, B_k, P_k]
    rk = np.arange(N * nx).reshape(N, nx)
    blocks = [(np.broadcast_to(ix[:-1, None, :], (N, nx, nx)), ev.A), (ix[1:, :, None], -np.ones((N, nx, 1))),
              (np.broadcast_to(iu[:, None, :], (N, nx, nu)), ev.B)]
    if n_p:
        blocks.append((np.broadcast_to(ip[None, None, :], (N, nx, n_p)), ev.P))
    rows += [np.broadcast_to(rk[:, :, None], c.shape).ravel() for c, _ in blocks]
    cols += [c.ravel() for c, _ in blocks]
    vals += [np.asarray(v, dtype=float).ravel() for _, v in blocks]
    values.append(ev.defect.ravel())
    n_rows = N * nx
    # boundary values
    fixed = np.zeros(nz, dtype=bool)
    for node, target in ((0, nlp.x0), (N, nlp.xN)):
        free = ~np.isfinite(target)
        idx = ix[node][~free]
        fixed[idx] = True
        add(np.arange(idx.size), idx, np.ones(idx.size), z[idx] - target[~free])
    ineq_start = n_rows
    # active bounds (not on components the boundary values fix): upper z − hi ≤ 0, lower lo − z ≤ 0
    lo, hi = nlp.z_lo, nlp.z_hi
    tol = active_tol * scale
    up = np.flatnonzero(np.isfinite(hi) & (z >= hi - tol) & ~fixed)
    dn = np.flatnonzero(np.isfinite(lo) & (z <= lo + tol) & ~fixed)
    add(np.arange(up.size), up, np.ones(up.size), z[up] - hi[up])
    add(np.arange(dn.size), dn, -np.ones(dn.size), lo[dn] - z[dn])
    # active nonconvex inequalities
    if ev.g is not None and ev.G is not None:
        for a, b in zip(*np.nonzero(ev.g >= -active_tol)):
            if np.all(fixed[ix[a]] | (ev.G[a, b] == 0.0)):
                continue  # on a node the boundary values fix: its rows already hold it (no multiplier)
            add(np.zeros(nx, dtype=int), ix[a], ev.G[a, b], ev.g[a, b:b + 1])
    if ev.c is not None and ev.Cx is not None and ev.Cu is not None:
        for a, b in zip(*np.nonzero(ev.c >= -active_tol)):
            add(np.zeros(nx + nu, dtype=int), np.concatenate([ix[a], iu[a]]),
                np.concatenate([ev.Cx[a, b], ev.Cu[a, b]]), ev.c[a, b:b + 1])
    M = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_rows, nz))
    return M, np.concatenate(values), ineq_start


def _released_least_squares(Ms: sp.csr_matrix, g: Array, ineq_start: int, gnorm: float) -> Array | None:
    """Least-squares multipliers, inequality rows whose multiplier comes out negative released and
    the rest solved again (up to 6 rounds): a degenerate, weakly active row carries none."""
    keep = np.ones(Ms.shape[0], dtype=bool)
    mult = None
    for _ in range(6):
        mult = _least_squares(Ms, g, keep)
        if mult is None:  # pragma: no cover
            return None
        wrong = np.flatnonzero(mult[ineq_start:] < -1e-12 * gnorm) + ineq_start
        if wrong.size == 0:
            break
        keep[wrong] = False
    return mult


def _least_squares(Ms: sp.csr_matrix, g: Array, keep: np.ndarray) -> Array | None:
    """ν minimising ‖g + Msᵀν‖ with ν = 0 on the rows not kept: the augmented system
    [[I, Aᵀ], [A, −δI]] [r; −ν] = [g; 0] with A the kept rows (δ = 1e-13 regularises dependent rows)."""
    nz, m = Ms.shape[1], int(np.sum(keep))
    A = Ms[np.flatnonzero(keep)].tocoo()
    d = np.arange(nz)
    exact = sp.csc_matrix((np.concatenate([np.ones(nz), A.data, A.data]),
                           (np.concatenate([d, nz + A.row, A.col]), np.concatenate([d, A.col, nz + A.row]))),
                          shape=(nz + m, nz + m))
    delta = sp.csc_matrix((np.full(m, 1e-13), (nz + np.arange(m), nz + np.arange(m))), shape=exact.shape)
    rhs = np.concatenate([g, np.zeros(m)])
    try:
        with c_output_silenced():
            lu = spla.splu((exact - delta).tocsc())
        sol = lu.solve(rhs)
        # refined towards the unregularised system with the regularised factors: δ biases the
        # multipliers by δ·ν, and they grow along a long dynamics chain (the closed-form optimum of
        # the accel QP showed a stationarity residual of 2e-6 at N = 5000 and 8e-4 at N = 100000
        # from δ alone; refined: 3e-13 and 5e-12); dependent rows keep the regularised answer's size
        for _ in range(_REFINE_STEPS):
            step = lu.solve(rhs - exact @ sol)
            if not np.all(np.isfinite(step)):  # pragma: no cover
                break
            sol = sol + step
    except RuntimeError:  # pragma: no cover
        return None
    nu = np.zeros(Ms.shape[0])
    nu[keep] = -sol[nz:]
    return nu


def _bounded_least_squares(Ms: sp.csr_matrix, g: Array, ineq_start: int, mult: Array, stationarity: float,
                           gnorm: float) -> tuple[Array, float]:
    """min ‖g + Msᵀν‖ with ν ≥ 0 on the inequality rows (scipy ``lsq_linear``): the multipliers
    of a point whose active constraints are dependent (LICQ fails; for linear constraints
    nonnegative ones still exist at an optimum). Kept when better than the released-rows ones."""
    from scipy.optimize import lsq_linear

    m = Ms.shape[0]
    lb = np.full(m, -np.inf)
    lb[ineq_start:] = 0.0
    A = Ms.T.toarray() if Ms.shape[0] * Ms.shape[1] <= 4_000_000 else Ms.T.tocsr()
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        res = lsq_linear(A, -g, bounds=(lb, np.full(m, np.inf)), lsmr_tol="auto", tol=1e-14, max_iter=2000)
    if not np.all(np.isfinite(res.x)):
        return mult, stationarity
    st = float(np.max(np.abs(g + Ms.T @ res.x))) / gnorm
    return (res.x, st) if st < stationarity else (mult, stationarity)
