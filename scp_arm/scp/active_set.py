"""A primal–dual active-set QP backend on the banded KKT system of the stage-structured QP.

For the subproblems without virtual controls and without parameters the QP is

    min ½yᵀPy + qᵀy  s.t.  dynamics rows E y = e, boundary conditions y_j = b_j,
                           lb ≤ y ≤ ub (box rows), G y ≤ h (per-stage inequality rows)

with P block-banded in stage order. Taking the unknowns stage by stage — x_k, u_k, the
multipliers of stage k's inequality rows, then the dynamics multipliers λ_k — the KKT matrix
[P Aᵀ; A 0] is banded (half-bandwidth ≈ 2nx + nu), so one solve is LAPACK's banded LU
(``dgbsv``): O(N) work, no sparse factorisation, no interior-point iterations.

Each round fixes the variables on an active bound (their KKT row becomes the unit row, its
right-hand side the bound), keeps the active inequality rows as equalities and sets the others'
multipliers to zero; bounds whose multipliers come out wrong-signed are released, violated ones
added (the primal–dual active-set rule). When no set changes, the KKT conditions of the convex
QP hold — stationarity, primal feasibility, dual signs — so the point is its optimum (P is
positive semidefinite, as for every backend). The search starts from the active set of the
last solve; when it cycles, does not settle within ``max_rounds`` or meets a singular system,
the fallback backend (Clarabel) solves the QP instead.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack

from .backend import QPBackend, QPSolution, read_only, recent
from .types import Array

__all__ = ["ActiveSetBackend", "BandedKKT", "StageLayout"]

Ints = np.ndarray
Mask = np.ndarray


@dataclass(frozen=True)
class StageLayout:
    """Where the rows and variables of a stage-structured QP go (built by ``SubQP``).

    ``var_pos`` ``(n,)`` and ``row_pos`` ``(m,)`` are positions in the KKT unknowns (−1 for
    rows that are not in the KKT matrix: boundary conditions and box rows); ``bc_rows`` /
    ``bc_vars`` the boundary-condition rows and the variables they fix; ``hi_rows`` /
    ``hi_vars`` and ``lo_rows`` / ``lo_vars`` the box rows (y_j ≤ b and −y_j ≤ b); ``dyn_rows``
    the equality rows in the KKT matrix; ``gen_rows`` the inequality rows in it; ``*_run`` orders
    variables and rows by (component, node), ``*_node`` their nodes (violations of one component
    at neighbouring nodes form a run)."""

    n: int
    m: int
    n_kkt: int
    var_pos: Ints
    row_pos: Ints
    bc_rows: Ints
    bc_vars: Ints
    hi_rows: Ints
    hi_vars: Ints
    lo_rows: Ints
    lo_vars: Ints
    dyn_rows: Ints
    gen_rows: Ints
    var_run: Ints  # (n,) the variables in order of (component, node): neighbours in time adjacent
    var_node: Ints  # (n,) node of each variable
    gen_run: Ints  # the same for the inequality rows
    gen_node: Ints


class BandedKKT:
    """The KKT matrix [P Aᵀ; A 0] of a stage-structured QP in LAPACK's banded storage: index maps
    from the (fixed) patterns of P (upper triangle) and A, the values loaded by :meth:`load`."""

    #: index maps of recently seen (layout, P pattern, A pattern) triples, per process: every QP of
    #: a structure (each SCP run of a search, each re-solve) reuses them (0.65 ms at N = 50)
    _maps: ClassVar[OrderedDict[bytes, tuple[Any, ...]]] = OrderedDict()
    _MAPS_KEPT: ClassVar[int] = 16

    def __init__(self, lay: StageLayout, P: sp.csc_matrix, A: sp.csc_matrix) -> None:
        self.lay = lay
        key = b"|".join(a.tobytes() for a in (lay.var_pos, lay.row_pos, P.indptr, P.indices, A.indptr, A.indices))
        maps = recent(BandedKKT._maps, key, BandedKKT._MAPS_KEPT, lambda: self._index_maps(lay, P, A))
        self.p_off, self.a_in, bw, self.flat, self.diag_flat, self.k_order, k_indices, k_indptr = maps
        self.kl = self.ku = bw
        self.n_rows = 2 * bw + bw + 1
        n = self.n = lay.n_kkt
        # a whole KKT row i lives at band rows 2bw − o, columns i + o, o ∈ [−bw, bw]
        self.offsets = np.arange(-bw, bw + 1)
        # the KKT matrix itself (CSR, fixed pattern) for the residuals: K w = [P y + Aᵀz; A y]
        self.K = sp.csr_matrix((np.zeros(k_indices.size), k_indices.copy(), k_indptr.copy()), shape=(n, n))
        self.ab0 = np.zeros((self.n_rows, n), order="F")  # LAPACK's order: no copy in the call

    @staticmethod
    def _index_maps(lay: StageLayout, P: sp.csc_matrix, A: sp.csc_matrix) -> tuple[Any, ...]:
        """Where each value of P and A goes in the banded storage and in K (read-only arrays)."""
        vp, rp = lay.var_pos, lay.row_pos
        pcol = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
        prow = P.indices
        off = prow != pcol
        acol = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
        arow = A.indices
        ain = rp[arow] >= 0  # entries of the rows in the KKT matrix
        p_off = np.flatnonzero(off)
        a_in = np.flatnonzero(ain)
        i = np.concatenate([vp[prow], vp[pcol[off]], rp[arow[ain]], vp[acol[ain]]])
        j = np.concatenate([vp[pcol], vp[prow[off]], vp[acol[ain]], rp[arow[ain]]])
        if np.unique(np.concatenate([vp, rp[rp >= 0]])).size != vp.size + int(np.sum(rp >= 0)) or (
                max(int(vp.max(initial=0)), int(rp.max(initial=0))) >= lay.n_kkt):
            raise ValueError("the stage layout's positions are not distinct positions of the KKT unknowns")
        bw = int(np.max(np.abs(i - j), initial=0))
        n = lay.n_kkt
        flat = (bw + bw + i - j) * n + j
        diag_flat = (bw + bw) * n + np.arange(n)
        order = np.lexsort((j, i))
        k_indptr = np.searchsorted(i[order], np.arange(n + 1))
        return read_only((p_off, a_in, bw, flat, diag_flat, order, j[order], k_indptr))

    def load(self, P: sp.csc_matrix, A: sp.csc_matrix) -> None:
        """Take the current values of P and A (same patterns as at construction)."""
        vals = np.concatenate([P.data, P.data[self.p_off], A.data[self.a_in], A.data[self.a_in]])
        self.ab0.flat[self.flat] = vals
        self.K.data[:] = vals[self.k_order]

    def solve(self, rhs: Array, unit: Ints) -> Array | None:
        """Solve K w = rhs with the KKT rows at positions ``unit`` replaced by unit rows (the
        unknown there is its right-hand side: a variable held, a multiplier set to zero).
        None when the matrix is singular or the solution not finite."""
        ab = self.ab0.copy(order="F")
        if unit.size:
            cols = unit[:, None] + self.offsets[None, :]
            band = np.broadcast_to(self.kl + self.ku - self.offsets, cols.shape)
            ok = (cols >= 0) & (cols < self.n)
            ab[band[ok], cols[ok]] = 0.0
            ab.flat[self.diag_flat[unit]] = 1.0
        _, _, x, info = lapack.dgbsv(self.kl, self.ku, ab, rhs[:, None], overwrite_ab=1, overwrite_b=0)
        if info != 0:
            return None
        w = x[:, 0]
        return w if np.all(np.isfinite(w)) else None


@dataclass
class _Sets:
    at_hi: Mask  # (n,) variables on their upper bound
    at_lo: Mask
    rows: Mask  # (len(gen_rows),) active inequality rows

    def key(self) -> bytes:
        return np.packbits(np.concatenate([self.at_hi, self.at_lo, self.rows])).tobytes()


@dataclass(frozen=True, eq=False)
class _Data:
    """One QP's numbers in the search's terms: bounds (±inf where none), held variables, the
    right-hand side with every row solved for, tolerances, the inequality rows."""

    q: Array
    ub: Array
    lb: Array
    fixed: Mask  # held by the boundary conditions
    rhs0: Array
    gen_b: Array
    tol_hi: Array
    tol_lo: Array
    tol_g: Array
    A_gen: sp.csc_matrix | None  # the inequality rows of A
    const: Mask  # inequality rows on held variables only


@dataclass(frozen=True, eq=False)
class _Round:
    """A banded solve's answer: the KKT unknowns w, K w, the primal y, the multipliers z of the
    rows in the KKT matrix, and r, the Lagrangian's gradient without the box and boundary rows."""

    w: Array
    kw: Array
    y: Array
    z: Array
    r: Array


class ActiveSetBackend:
    """Primal–dual active-set rounds on the banded KKT matrix; ``fallback`` when they do not
    settle. ``fallbacks`` counts the QPs handed over."""

    def __init__(self, layout: StageLayout, fallback: QPBackend, tol: float, max_rounds: int = 6) -> None:
        self.lay, self.fallback, self.tol, self.max_rounds = layout, fallback, tol, max_rounds
        self.maps: BandedKKT | None = None
        self.last: _Sets | None = None
        self.fallbacks = 0
        self.answered = 0  # QPs the active set settled
        # hand-overs in a row: after one only a short search (is the warm start right?), after two none
        self._strikes = 0

    def kkt(self, P: sp.csc_matrix, A: sp.csc_matrix) -> BandedKKT:
        """The banded KKT matrix with the current values of P and A."""
        if self.maps is None:
            self.maps = BandedKKT(self.lay, P, A)
        self.maps.load(P, A)
        return self.maps

    def solve(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution:
        sol = None
        if self._strikes < 2:
            mp = self.kkt(P, A)
            with np.errstate(all="ignore"):
                sol = self._active_set(mp, q, A, b)
        if sol is not None:
            self._strikes = 0
            self.answered += 1
            return sol
        self.fallbacks += 1
        self._strikes += 1
        out = self.fallback.solve(P, q, A, b)
        if out.solved:  # the next search starts from Clarabel's active set
            self.last = self._sets_from_duals(out.z)
        return out

    def warm_start(self, at_hi: Mask, at_lo: Mask, rows: Mask | None) -> None:
        """Start the next search from these bounds ``(n,)`` and inequality rows (None: none)."""
        lay = self.lay
        r = np.zeros(lay.gen_rows.size, dtype=bool) if rows is None else np.asarray(rows, dtype=bool).ravel()
        self.last = _Sets(np.asarray(at_hi, dtype=bool).copy(), np.asarray(at_lo, dtype=bool).copy(), r)

    def _sets_from_duals(self, z: Array) -> _Sets:
        lay = self.lay
        tol = 1e-8 * (1.0 + float(np.max(np.abs(z), initial=0.0)))
        at_hi, at_lo = np.zeros(lay.n, dtype=bool), np.zeros(lay.n, dtype=bool)
        at_hi[lay.hi_vars] = z[lay.hi_rows] > tol
        at_lo[lay.lo_vars] = z[lay.lo_rows] > tol
        return _Sets(at_hi, at_lo & ~at_hi, z[lay.gen_rows] > tol)

    def _active_set(self, mp: BandedKKT, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution | None:
        """Rounds from the warm start until no set changes (the optimum), or None."""
        d = self._data(q, A, b)
        if d is None:
            return None
        sets = self._start_sets(d)
        seen: set[bytes] = set()
        for _ in range(2 if self._strikes else self.max_rounds):
            key = sets.key()
            if key in seen:
                return None  # cycling
            seen.add(key)
            rnd = self._round(mp, d, sets)
            if rnd is None:
                return None
            nxt = self._corrections(d, sets, rnd)
            if nxt is None:
                return self._solution(mp, d, sets, rnd)
            sets = nxt
        return None

    def _data(self, q: Array, A: sp.csc_matrix, b: Array) -> _Data | None:
        """The QP's bounds, right-hand side and tolerances; None when a box is empty or a row on
        held variables only is violated (infeasible as given: Clarabel says so)."""
        lay = self.lay
        n, vp, rp = lay.n, lay.var_pos, lay.row_pos
        ub, lb = np.full(n, np.inf), np.full(n, -np.inf)
        ub[lay.hi_vars] = b[lay.hi_rows]
        lb[lay.lo_vars] = -b[lay.lo_rows]
        fixed = np.zeros(n, dtype=bool)
        fixed[lay.bc_vars] = True
        if np.any(lb[~fixed] > ub[~fixed]):
            return None
        rhs0 = np.zeros(lay.n_kkt)
        rhs0[vp] = -q
        in_kkt = rp >= 0
        rhs0[rp[in_kkt]] = b[in_kkt]
        rhs0[vp[lay.bc_vars]] = b[lay.bc_rows]
        gen_b = b[lay.gen_rows]
        tol_g = self.tol * (1.0 + np.abs(gen_b))
        A_gen = A[lay.gen_rows] if lay.gen_rows.size else None
        const = np.zeros(lay.gen_rows.size, dtype=bool)
        if A_gen is not None:
            # rows on held variables only (an inequality at a node the boundary conditions fix)
            # have no multiplier of their own: never active, only checked
            const = (abs(A_gen) @ (~fixed).astype(float)) == 0.0
            if np.any(const & (A_gen @ np.where(fixed, rhs0[vp], 0.0) - gen_b > tol_g)):
                return None
        return _Data(q, ub, lb, fixed, rhs0, gen_b, self.tol * (1.0 + np.abs(np.where(np.isfinite(ub), ub, 0.0))),
                     self.tol * (1.0 + np.abs(np.where(np.isfinite(lb), lb, 0.0))), tol_g, A_gen, const)

    def _start_sets(self, d: _Data) -> _Sets:
        """The warm start, restricted to what can be active in this QP."""
        lay, n = self.lay, self.lay.n
        sets = self.last if self.last is not None else _Sets(np.zeros(n, bool), np.zeros(n, bool),
                                                             np.zeros(lay.gen_rows.size, bool))
        return _Sets(sets.at_hi & ~d.fixed & np.isfinite(d.ub),
                     sets.at_lo & ~d.fixed & np.isfinite(d.lb) & ~sets.at_hi, sets.rows & ~d.const)

    def _round(self, mp: BandedKKT, d: _Data, sets: _Sets) -> _Round | None:
        """One banded solve with ``sets`` held; None when the matrix is singular."""
        lay = self.lay
        vp, rp = lay.var_pos, lay.row_pos
        rhs = d.rhs0.copy()
        rhs[vp[sets.at_hi]] = d.ub[sets.at_hi]
        rhs[vp[sets.at_lo]] = d.lb[sets.at_lo]
        off_rows = rp[lay.gen_rows[~sets.rows]]
        rhs[off_rows] = 0.0
        w = mp.solve(rhs, np.concatenate([vp[sets.at_hi | sets.at_lo | d.fixed], off_rows]))
        if w is None:
            return None
        in_kkt = rp >= 0
        z = np.zeros(lay.m)
        z[in_kkt] = w[rp[in_kkt]]
        kw = mp.K @ w
        return _Round(w, kw, w[vp], z, kw[vp] + d.q)

    def _corrections(self, d: _Data, sets: _Sets, rnd: _Round) -> _Sets | None:
        """The next sets (wrong-signed bounds and rows released, each run's peak violation
        added), or None when nothing changes: the KKT conditions hold."""
        lay, tol, y, r = self.lay, self.tol, rnd.y, rnd.r
        wrong_hi = sets.at_hi & (-r < -tol * (1.0 + np.abs(r)))
        wrong_lo = sets.at_lo & (r < -tol * (1.0 + np.abs(r)))
        free = ~(sets.at_hi | sets.at_lo | d.fixed)
        over = _peaks(free & (y > d.ub + d.tol_hi), y - d.ub, lay.var_run, lay.var_node)
        under = _peaks(free & (y < d.lb - d.tol_lo), d.lb - y, lay.var_run, lay.var_node)
        if d.A_gen is not None:
            mu = rnd.z[lay.gen_rows]
            gval = d.A_gen @ y - d.gen_b
            wrong_r = sets.rows & (mu < -tol * (1.0 + np.abs(mu)))
            viol_r = _peaks(~sets.rows & ~d.const & (gval > d.tol_g), gval, lay.gen_run, lay.gen_node)
        else:
            wrong_r = viol_r = np.zeros(0, dtype=bool)
        if not (wrong_hi.any() or wrong_lo.any() or over.any() or under.any() or wrong_r.any() or viol_r.any()):
            return None
        return _Sets((sets.at_hi & ~wrong_hi) | over, (sets.at_lo & ~wrong_lo) | under,
                     (sets.rows & ~wrong_r) | viol_r)

    def _solution(self, mp: BandedKKT, d: _Data, sets: _Sets, rnd: _Round) -> QPSolution | None:
        """The settled round as the QP's solution, every row's multiplier in the backend's
        convention; None when the solve was not accurate."""
        lay = self.lay
        vp, y, z, r, w = lay.var_pos, rnd.y, rnd.z.copy(), rnd.r, rnd.w
        # a nearly singular system solves without an error but not accurately: the rows
        # solved for (free variables' stationarity, equalities, active rows) must hold
        held_rows = np.zeros(lay.n_kkt, dtype=bool)
        held_rows[vp[sets.at_hi | sets.at_lo | d.fixed]] = True
        held_rows[lay.row_pos[lay.gen_rows[~sets.rows]]] = True
        res = np.abs(rnd.kw - d.rhs0)[~held_rows]
        if res.size and float(np.max(res)) > 1e-8 * (1.0 + float(np.max(np.abs(d.rhs0))) + float(np.max(np.abs(w)))):
            return None
        z[lay.bc_rows] = -r[lay.bc_vars]
        z[lay.hi_rows] = np.where(sets.at_hi[lay.hi_vars], np.maximum(-r[lay.hi_vars], 0.0), 0.0)
        z[lay.lo_rows] = np.where(sets.at_lo[lay.lo_vars], np.maximum(r[lay.lo_vars], 0.0), 0.0)
        if lay.gen_rows.size:
            z[lay.gen_rows] = np.where(sets.rows, np.maximum(z[lay.gen_rows], 0.0), 0.0)
        if not np.all(np.isfinite(y)) or not np.all(np.isfinite(z)):
            return None
        self.last = sets
        wy = np.zeros(lay.n_kkt)
        wy[vp] = y
        return QPSolution("Solved", y, z, float(0.5 * (mp.K @ wy)[vp] @ y + d.q @ y))


def _peaks(mask: Mask, amount: Array, order: Ints, node: Ints) -> Mask:
    """The most violated entry of each run of ``mask`` (one component at consecutive nodes).

    Violations of a state bound come in runs over neighbouring nodes; holding the whole run
    gives the inner nodes wrong-signed multipliers (a touch point, or an arc still growing), so
    the search adds each run's peak and lets later rounds extend the arc."""
    if not mask.any():
        return mask
    o = order
    m, nd = mask[o], node[o]
    same = np.zeros(o.size, dtype=bool)
    same[1:] = m[:-1] & (nd[1:] == nd[:-1] + 1)
    start = m & ~same
    rid = np.cumsum(start)
    sel = np.flatnonzero(m)
    k = np.lexsort((-amount[o[sel]], rid[sel]))
    first = np.ones(k.size, dtype=bool)
    first[1:] = rid[sel[k[1:]]] != rid[sel[k[:-1]]]
    out = np.zeros_like(mask)
    out[o[sel[k[first]]]] = True
    return out
