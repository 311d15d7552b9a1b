"""The acceleration QP per joint on a banded KKT system: its solution on an active set, a
primal–dual active-set iteration on it, and the O(N) KKT check of a given point.

The QP separates by joint (every bound is on one joint's θ, θ̇ or θ̈). Per joint, in the polish's
variables θ_k, v_k = hθ̇_k (k = 0..N) and w_k = h²θ̈_k (k < N), with the cost Σ w_k² (the QP's cost
divided by a constant):

    min Σ w_k²   s.t.  θ_{k+1} − θ_k − v_k − w_k/2 = 0,  v_{k+1} − v_k − w_k = 0   (multipliers λθ_k, λv_k)
                       the end states, and the bounds on θ_k (k = 1..N−1), v_k (k = 1..N−1), w_k.

On an active set (the end states and the active bounds held as equalities) its KKT system has one
row per unknown, in stage order [θ_k, v_k, w_k, λθ_k, λv_k] (then θ_N, v_N): a free variable's row
is its stationarity ∇f + Eᵀλ = 0, a fixed variable's row is x_i = c_i — and its bound multiplier
is read off afterwards, μ_i = −(∇f + Eᵀλ)_i (an upper bound needs μ ≥ 0, a lower one μ ≤ 0). The
matrix is banded with 3 sub- and 3 super-diagonals: LAPACK's banded LU (``dgbtrf``, partial
pivoting) factors it in O(N), and two steps of iterative refinement on the exact band product give
the digits the ill-conditioning (≈ N⁴) costs.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..model.arm import Array
from .definition import JointBC, Problem

__all__ = ["JointKKT", "JointQP", "active_set_solve", "equality_solve", "joint_qps", "kkt_residual"]

#: sub- and super-diagonals of the KKT matrix in stage order
KL = KU = 3
#: primal–dual active-set rounds before the caller's fallback takes over
MAX_ROUNDS = 40


@dataclass(frozen=True)
class JointQP:
    """One joint's QP: N, its end states (θ, v = hθ̇) and bounds per variable (±inf where none),
    in the polish's variables; index layout: θ_0..θ_N, v_0..v_N, w_0..w_{N−1}."""

    n: int
    theta0: float
    v0: float
    thetaN: float  # noqa: N815 - the last node
    vN: float  # noqa: N815
    lo: Array  # (3N + 2,)
    hi: Array  # (3N + 2,)

    @property
    def size(self) -> int:
        return 3 * self.n + 2

    @property
    def floor(self) -> Array:
        """The scale of each variable's bounds, for relative tolerances: the bound's size for v
        and w (hθ̇ and h²θ̈ are small numbers), at least 1 rad for θ."""
        size = np.maximum(np.where(np.isfinite(self.lo), np.abs(self.lo), 0.0),
                          np.where(np.isfinite(self.hi), np.abs(self.hi), 0.0))
        size[:self.n + 1] = np.maximum(size[:self.n + 1], 1.0)
        return np.where(size > 0.0, size, 1.0)

    def ends(self) -> tuple[np.ndarray, Array]:
        """(indices, values) of the end states."""
        n = self.n
        return (np.array([0, n + 1, n, 2 * n + 1]), np.array([self.theta0, self.v0, self.thetaN, self.vN]))


def joint_qps(problem: Problem) -> tuple[JointQP, JointQP]:
    """The two joints' QPs of an acceleration problem (its bounds in the polish's variables)."""
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    n, h, c = problem.N, problem.h, problem.constraints
    out = []
    for j in range(2):
        lo, hi = np.full(3 * n + 2, -np.inf), np.full(3 * n + 2, np.inf)
        bounds = c.angle_bounds[j]
        if bounds is not None:
            lo[1:n], hi[1:n] = bounds
        if c.vmax is not None:
            lo[n + 2:2 * n + 1], hi[n + 2:2 * n + 1] = -c.vmax[j] * h, c.vmax[j] * h
        if c.amax is not None:
            lo[2 * n + 2:], hi[2 * n + 2:] = -c.amax[j] * h * h, c.amax[j] * h * h
        out.append(JointQP(n, problem.start.theta[j], h * problem.start.dtheta[j], problem.goal.theta[j],
                           h * problem.goal.dtheta[j], lo, hi))
    return out[0], out[1]


def _stage_order(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions in stage order of θ_k, v_k (k ≤ N), w_k, λθ_k, λv_k (k < N)."""
    k = np.arange(n)
    p_th = np.append(5 * k, 5 * n)
    p_v = np.append(5 * k + 1, 5 * n + 1)
    return p_th, p_v, 5 * k + 2, 5 * k + 3, 5 * k + 4


@functools.lru_cache(maxsize=8)
def _template(n: int) -> tuple[np.ndarray, np.ndarray, Array, np.ndarray, np.ndarray, np.ndarray]:
    """Every possible entry of the KKT matrix of a joint QP on N intervals, in stage order: rows,
    columns, values, the variable whose state decides the entry (−1: always there), and whether
    the entry belongs to a fixed variable's row (else a free variable's or a dynamics row); and the
    stage positions of the variables (θ_0..θ_N, v_0..v_N, w_0..w_{N−1})."""
    p_th, p_v, p_w, p_lt, p_lv = _stage_order(n)
    k = np.arange(n)
    var_pos = np.concatenate([p_th, p_v, p_w])
    var_of = np.full(5 * n + 2, -1)
    var_of[var_pos] = np.arange(3 * n + 2)
    # dynamics rows (λθ_k, λv_k): θ_{k+1} − θ_k − v_k − w_k/2 = 0, v_{k+1} − v_k − w_k = 0
    dr = np.concatenate([np.tile(p_lt, 4), np.tile(p_lv, 3)])
    dc = np.concatenate([p_th[k + 1], p_th[k], p_v[k], p_w, p_v[k + 1], p_v[k], p_w])
    dv = np.concatenate([np.full(n, 1.0), np.full(n, -1.0), np.full(n, -1.0), np.full(n, -0.5),
                         np.full(n, 1.0), np.full(n, -1.0), np.full(n, -1.0)])
    # a free variable's row: the transposed dynamics entries and ∇²f = 2 on w; a fixed one's: x_i = c_i
    rows = np.concatenate([dr, dc, p_w, var_pos])
    cols = np.concatenate([dc, dr, p_w, var_pos])
    vals = np.concatenate([dv, dv, np.full(n, 2.0), np.ones(var_pos.size)])
    owner = np.concatenate([np.full(dr.size, -1), var_of[dc], var_of[p_w], np.arange(3 * n + 2)])
    fixed_row = np.concatenate([np.zeros(2 * dr.size + n, dtype=bool), np.ones(var_pos.size, dtype=bool)])
    return rows, cols, vals, owner, fixed_row, var_pos


def _entries(n: int, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, Array, np.ndarray]:
    """(rows, columns, values) of the KKT matrix with the variables ``fixed`` (bool, (3N+2,)), and
    the variables' stage positions."""
    rows, cols, vals, owner, fixed_row, var_pos = _template(n)
    is_fixed = np.append(fixed, False)[owner]  # (owner −1 → the appended False)
    keep = (owner < 0) | (is_fixed == fixed_row)
    return rows[keep], cols[keep], vals[keep], var_pos


def _band(rows: np.ndarray, cols: np.ndarray, vals: Array, size: int) -> Array:
    """LAPACK's band storage for ``dgbtrf``: A[i, j] → ab[KL + KU + i − j, j] (KL extra rows for the fill-in)."""
    ab = np.zeros((2 * KL + KU + 1, size))
    ab[KL + KU + rows - cols, cols] = vals
    return ab


def equality_solve(qp: JointQP, fixed: np.ndarray, values: Array) -> tuple[Array, Array] | None:
    """The joint QP with the variables ``fixed`` (bool, (3N+2,); the end states always) held at
    ``values``: (its solution in the variables' layout, ∇f + Eᵀλ there — zero on the free
    variables, −μ on the fixed ones), or None when the system is singular."""
    n = qp.n
    size = 5 * n + 2
    rows, cols, vals, var_pos = _entries(n, fixed)
    rhs = np.zeros(size)
    rhs[var_pos[fixed]] = values[fixed]
    lu, piv, info = lapack.dgbtrf(_band(rows, cols, vals, size), KL, KU)
    if info != 0:
        return None
    sol, info = lapack.dgbtrs(lu, KL, KU, rhs, piv)
    if info != 0 or not np.all(np.isfinite(sol)):
        return None
    for _ in range(2):  # iterative refinement on the exact product
        residual = rhs - np.bincount(rows, weights=vals * sol[cols], minlength=size)
        sol = sol + lapack.dgbtrs(lu, KL, KU, residual, piv)[0]
    return sol[var_pos], _gradient(qp, sol, var_pos)


def _gradient(qp: JointQP, sol: Array, var_pos: np.ndarray) -> Array:
    """∇f + Eᵀλ at every variable, from the stage-ordered solution (primal and multipliers)."""
    n = qp.n
    _, _, _, p_lt, p_lv = _stage_order(n)
    lt, lv = sol[p_lt], sol[p_lv]
    return _stationarity(n, sol[var_pos], lt, lv)


def _stationarity(n: int, y: Array, lt: Array, lv: Array) -> Array:
    """∇f + Eᵀλ in the variables' layout, for multipliers λθ, λv ``(N,)``."""
    g = np.zeros(3 * n + 2)
    g[1:n + 1] += lt  # θ_k: +λθ_{k−1}
    g[:n] -= lt  # θ_k: −λθ_k
    g[n + 1:2 * n + 1] -= lt  # v_k: −λθ_k
    g[n + 2:2 * n + 2] += lv  # v_k: +λv_{k−1}
    g[n + 1:2 * n + 1] -= lv  # v_k: −λv_k
    g[2 * n + 2:] += 2.0 * y[2 * n + 2:] - 0.5 * lt - lv
    return g


def active_set_solve(qp: JointQP, y0: Array | None = None, tol: float = 1e-4,
                     rounds: int = MAX_ROUNDS) -> Array | None:
    """The joint QP's solution by primal–dual active sets, or None (no convergence within
    ``rounds``, or a singular active set: the caller's general solver decides).

    The first active set: the bounds ``y0`` holds within ``tol`` (relative), or those the
    bound-free optimum violates when ``y0`` is None; each round solves the equality QP on it and
    drops the bounds whose multiplier has the wrong sign, adds the violated ones. The answer
    satisfies every bound and every multiplier's sign."""
    ends, end_vals = qp.ends()
    bounded = np.isfinite(qp.lo) | np.isfinite(qp.hi)
    bounded[ends] = False
    floor = qp.floor
    if y0 is None:
        y0 = _free_solve(qp)
        if y0 is None:
            return None
        at_hi, at_lo = bounded & (y0 > qp.hi), bounded & (y0 < qp.lo)
    else:
        at_hi = bounded & (np.abs(y0 - qp.hi) <= tol * floor)
        at_lo = bounded & (np.abs(y0 - qp.lo) <= tol * floor)
    seen: set[bytes] = set()
    for _ in range(rounds):
        fixed = at_hi | at_lo
        fixed[ends] = True
        values = np.where(at_hi, qp.hi, np.where(at_lo, qp.lo, 0.0))
        values[ends] = end_vals
        solved = equality_solve(qp, fixed, values)
        if solved is None:
            return None
        y, grad = solved
        mu = -grad
        # relative to the largest multiplier (the gradient is 2h²θ̈: no absolute floor but a move of 1e-9 rad)
        scale = max(float(np.max(np.abs(grad))), 2e-9 / (qp.n * qp.n))
        wrong = (at_hi & (mu < -1e-9 * scale)) | (at_lo & (mu > 1e-9 * scale))
        over = bounded & ~at_hi & (y > qp.hi + 1e-12 * floor)
        under = bounded & ~at_lo & (y < qp.lo - 1e-12 * floor)
        if not (wrong.any() or over.any() or under.any()):
            return y
        key = np.packbits(np.concatenate([at_hi, at_lo])).tobytes()
        if key in seen:  # a cycle: the general solver decides
            return None
        seen.add(key)
        at_hi = (at_hi & ~wrong) | over
        at_lo = (at_lo & ~wrong) | under
    return None


def _free_solve(qp: JointQP) -> Array | None:
    """The bound-free optimum (end states only)."""
    fixed = np.zeros(qp.size, dtype=bool)
    ends, vals = qp.ends()
    fixed[ends] = True
    values = np.zeros(qp.size)
    values[ends] = vals
    solved = equality_solve(qp, fixed, values)
    return None if solved is None else solved[0]


@dataclass(frozen=True)
class JointKKT:
    """The scaled first-order residuals of a point of one joint QP (as :mod:`scp_arm.scp.kkt`
    defines them, relative to the largest gradient entry) and its active bounds."""

    stationarity: float
    sign: float
    complementarity: float
    gap: float
    active: int


@functools.lru_cache(maxsize=8)
def _multiplier_columns(n: int) -> tuple[np.ndarray, np.ndarray, Array, np.ndarray, Array]:
    """Eᵀ as (rows: variables, columns: multipliers interleaved λθ_0, λv_0, λθ_1, …, values), and
    per variable its ≤ 4 entries padded: columns ``(3N+2, 4)`` (−1: none) and values."""
    k = np.arange(n)
    r = np.concatenate([k + 1, k, n + 1 + k, 2 * n + 2 + k, n + 2 + k, n + 1 + k, 2 * n + 2 + k])
    c = np.concatenate([2 * k, 2 * k, 2 * k, 2 * k, 2 * k + 1, 2 * k + 1, 2 * k + 1])
    v = np.concatenate([np.ones(n), -np.ones(n), -np.ones(n), np.full(n, -0.5), np.ones(n), -np.ones(n),
                        -np.ones(n)])
    order = np.argsort(r, kind="stable")
    rs, cs, vs = r[order], c[order], v[order]
    starts = np.searchsorted(rs, np.arange(3 * n + 3))
    slot = np.arange(rs.size) - starts[rs]
    pc = np.full((3 * n + 2, 4), -1)
    pv = np.zeros((3 * n + 2, 4))
    pc[rs, slot], pv[rs, slot] = cs, vs
    return r, c, v, pc, pv


def kkt_residual(qp: JointQP, y: Array, active_tol: float = 1e-6, grad_floor: float | None = None) -> JointKKT:
    """The first-order residuals of a given point y (3N+2,) of the joint QP, in O(N), without the
    solver that produced it: the bounds within ``active_tol`` (relative) of y are its active set;
    the dynamics multipliers λ are the least-squares solution of the free variables' stationarity
    rows (banded normal equations, half-bandwidth 2 in interleaved order), the bound multipliers
    μ = −(∇f + Eᵀλ) on the active ones. Residuals as :class:`JointKKT`, relative to the largest
    gradient entry or ``grad_floor`` (the gradient's size at a negligible motion; None: 2e-9/N², the
    gradient 2w of a move of 1e-9 rad), whichever is larger."""
    n = qp.n
    size = qp.size
    ends, _ = qp.ends()
    floor = qp.floor
    at_hi = np.isfinite(qp.hi) & (np.abs(y - qp.hi) <= active_tol * floor)
    at_lo = np.isfinite(qp.lo) & (np.abs(y - qp.lo) <= active_tol * floor) & ~at_hi
    at_hi[ends] = at_lo[ends] = False
    fixed = at_hi | at_lo
    fixed[ends] = True
    g0 = np.zeros(size)
    g0[2 * n + 2:] = 2.0 * y[2 * n + 2:]
    r, c, v, pc, pv = _multiplier_columns(n)
    # the normal matrix (Eᵀ_free)ᵀ Eᵀ_free, in LAPACK's upper band storage (half-bandwidth 2):
    # each free variable's row adds the products of its ≤ 4 entries
    m = 2 * n
    free = ~fixed
    fc, fvals = pc[free], pv[free]
    normal = np.zeros(3 * m)
    for a in range(4):
        for b in range(a, 4):
            ok = (fc[:, a] >= 0) & (fc[:, b] >= 0)
            ca, cb = fc[ok, a], fc[ok, b]
            lo_, hi_ = np.minimum(ca, cb), np.maximum(ca, cb)
            normal += np.bincount((2 + lo_ - hi_) * m + hi_, weights=fvals[ok, a] * fvals[ok, b], minlength=3 * m)
    ok = fc >= 0
    rhs = -np.bincount(fc[ok], weights=(fvals * g0[free][:, None])[ok], minlength=m)
    _chol, lam, info = lapack.dpbsv(normal.reshape(3, m), rhs, lower=0)
    if info != 0:  # a rank-deficient free part (most variables fixed): least squares in general
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla

        keep = free[r]
        ef = sp.csr_matrix((v[keep], (r[keep], c[keep])), shape=(size, m))
        lam = spla.lsqr(ef, -g0, atol=1e-15, btol=1e-15)[0]
    e_lam = np.bincount(r, weights=v * lam[c], minlength=size)
    g = g0 + e_lam
    scale = max(float(np.max(np.abs(g0))), float(np.max(np.abs(e_lam))),
                grad_floor if grad_floor is not None else 2e-9 / (n * n))
    mu = -g
    bounds = np.where(at_hi, qp.hi, np.where(at_lo, qp.lo, 0.0))
    slack = np.abs(y - bounds) * (at_hi | at_lo)
    wrong = np.concatenate([np.maximum(-mu[at_hi], 0.0), np.maximum(mu[at_lo], 0.0)])
    f_value = float(np.sum(y[2 * n + 2:] ** 2))
    dyn = np.bincount(c, weights=v * y[r], minlength=m)  # E y: the dynamics rows' residuals
    gap = abs(float(lam @ dyn) + float(mu[at_hi | at_lo] @ (y - bounds)[at_hi | at_lo]))
    return JointKKT(float(np.max(np.abs(g[free]), initial=0.0)) / scale, float(np.max(wrong, initial=0.0)) / scale,
                    float(np.max(np.abs(mu) * slack, initial=0.0)) / scale, gap / max(f_value, scale),
                    int(np.count_nonzero(at_hi | at_lo)))
