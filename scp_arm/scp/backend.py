"""The QP backend behind the SCP subproblem: one small interface, two interior-point implementations.

A backend solves min ½yᵀPy + qᵀy s.t. Ay + s = b, s ∈ {0}^m_eq × R+^(m − m_eq), with P (upper
triangle) and A as CSC matrices whose sparsity never changes between calls: the first call sets
the solver up, later calls only overwrite values. Clarabel is the reference; PIQP (a proximal
interior point) takes the inequality rows with one entry as variable bounds, which halves the time
per QP on the engine's small subproblems (:func:`make_backend` picks by size, measured); above
that size the banded interior point (:mod:`~scp_arm.scp.banded_ipm`, :func:`banded_ipm_applies`)
takes the trust-region QPs with bounds only.
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import clarabel
import numpy as np
import scipy.sparse as sp

from .types import Array

__all__ = ["BACKEND_NAMES", "PIQP_MAX_VARIABLES", "ClarabelBackend", "PiqpBackend", "QPBackend", "QPSolution",
           "answered_by", "banded_ipm_applies", "count_key", "make_backend", "read_only", "recent"]

#: PIQP for QPs with at most this many variables, Clarabel above. Measured on the torque move's
#: trust-region QPs (steady state, per QP): N = 50 (304 variables) 1.1 against 1.9 ms, N = 100
#: (604) 1.9 against 4.1 ms, N = 200 (1204) 3.5–5.0 against 7.5–11 ms; at N = 400 (2404) the QPs
#: with the exact Hessian take PIQP 43–62 iterations (38–56 ms against 15 ms) and at N = 800 one
#: reaches its 250-iteration limit.
PIQP_MAX_VARIABLES = 1500
#: a PIQP solve that has not converged in this many iterations (10–16 on the QPs above) is handed
#: to Clarabel
PIQP_MAX_ITER = 40
_PIQP_INFEASIBLE = {"PIQP_PRIMAL_INFEASIBLE": "PrimalInfeasible", "PIQP_DUAL_INFEASIBLE": "DualInfeasible"}


def recent(cache: OrderedDict[Any, Any], key: Any, kept: int, make: Callable[[], Any]) -> Any:
    """``cache[key]``, made by ``make()`` when absent; the cache keeps the ``kept`` most recent keys."""
    value = cache.get(key)
    if value is None:
        value = cache[key] = make()
        while len(cache) > kept:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return value


def read_only(maps: tuple[Any, ...]) -> tuple[Any, ...]:
    """``maps`` with every array in it made read-only (index maps shared between QPs)."""
    for v in maps:
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
    return maps


@dataclass(frozen=True, eq=False)
class QPSolution:
    """status (the backend's word), primal y, dual z (one per row of A), objective."""

    status: str
    y: Array
    z: Array
    objective: float

    @property
    def solved(self) -> bool:
        return self.status in ("Solved", "AlmostSolved")


class QPBackend(Protocol):
    def solve(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution:
        """Solve with the current values (same sparsity as every earlier call)."""
        ...


class ClarabelBackend:
    """Clarabel's interior point, set up once and updated in place."""

    def __init__(self, m_eq: int, m: int, tol: float, refinement: bool) -> None:
        self.cones = [clarabel.ZeroConeT(m_eq), clarabel.NonnegativeConeT(m - m_eq)]
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        st.input_sparse_dropzeros = False
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
        st.tol_ktratio = 1e-8
        st.max_iter = 200
        st.max_threads = 1  # one thread per solve: the search runs starts on all cores instead
        # iterative refinement doubles the time of these QPs and is needed only for the nearly
        # degenerate ones of flat costs with a proximal term (free final time on (h, x, u))
        st.iterative_refinement_enable = refinement
        self.settings = st
        self.solver: Any = None
        self.answered = 0  # QPs this backend answered

    def solve(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution:
        self.answered += 1
        if self.solver is None:
            self.solver = clarabel.DefaultSolver(P, q, A, b, self.cones, self.settings)
        else:
            self.solver.update(P=P.data, q=q, A=A.data, b=b)
        sol = self.solver.solve()
        return QPSolution(str(sol.status), np.asarray(sol.x), np.asarray(sol.z), float(sol.obj_val))


class PiqpBackend:
    """PIQP's sparse interior point, set up once and updated in place; the rows of the inequality
    block with one structural entry become variable bounds (the tightest per variable and side
    holds the multiplier), the others general rows. Anything but a solution or an infeasibility
    certificate — and a bound row whose entry is zero — is handed to ``fallback``, whose answer is
    returned; ``fallbacks`` counts those QPs."""

    #: the index maps of recently seen patterns (m_eq, A), per process: QPs of one pattern (every SCP
    #: run of a search, each re-solve) share them (0.6 ms per QP variant at N = 50). The solver is
    #: each backend's own, set up on its first QP: a solver set up once and updated gives other
    #: round-off than a fresh one, and a run's answer must not depend on what ran before it
    _shared: ClassVar[OrderedDict[bytes, tuple[Any, ...]]] = OrderedDict()
    _SHARED_KEPT: ClassVar[int] = 16

    def __init__(self, m_eq: int, m: int, tol: float, fallback: QPBackend) -> None:
        self.m_eq, self.m, self.tol, self.fallback = m_eq, m, tol, fallback
        self.fallbacks = 0
        self._maps: tuple[Any, ...] | None = None
        self.solver: Any = None
        self.answered = 0  # QPs PIQP answered (solutions and infeasibility certificates)

    def _attach(self, A: sp.csc_matrix) -> tuple[Any, ...]:
        key = b"|".join([np.int64(self.m_eq).tobytes(), A.indptr.tobytes(), A.indices.tobytes()])
        return recent(PiqpBackend._shared, key, PiqpBackend._SHARED_KEPT, lambda: self._index_maps(A))

    def _index_maps(self, A: sp.csc_matrix) -> tuple[Any, ...]:
        """Index maps from A's values to the equality block, the general rows and the bounds."""
        marker = sp.csc_matrix((np.arange(1, A.nnz + 1, dtype=float), A.indices, A.indptr), shape=A.shape)
        rows = marker.tocsr()
        counts = np.diff(rows.indptr)[self.m_eq:]
        bound_rows = self.m_eq + np.flatnonzero(counts == 1)
        gen_rows = self.m_eq + np.flatnonzero(counts != 1)
        Aeq = rows[: self.m_eq].tocsc()
        G = rows[gen_rows].tocsc()
        eq_idx = Aeq.data.astype(np.int64) - 1
        g_idx = G.data.astype(np.int64) - 1
        b_data = rows[bound_rows]
        b_idx = b_data.data.astype(np.int64) - 1
        b_col = b_data.indices.astype(np.int64)
        return read_only((Aeq, eq_idx, G, g_idx, gen_rows, bound_rows, b_idx, b_col))

    def solve(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution:
        if self._maps is None:
            shared = self._attach(A)
            Aeq, G = shared[0].copy(), shared[2].copy()  # their values are this backend's
            self._maps = (Aeq, shared[1], G, *shared[3:])
        Aeq, eq_idx, G, g_idx, gen_rows, bound_rows, b_idx, b_col = self._maps
        a = A.data[b_idx]
        if np.any(a == 0.0):
            return self._hand_over(P, q, A, b)
        n = P.shape[0]
        Aeq.data[:] = A.data[eq_idx]
        G.data[:] = A.data[g_idx]
        beq = b[: self.m_eq]
        hu = b[gen_rows]
        lim = b[bound_rows] / a
        upper = a > 0.0
        xu = np.full(n, np.inf)
        xl = np.full(n, -np.inf)
        np.minimum.at(xu, b_col[upper], lim[upper])
        np.maximum.at(xl, b_col[~upper], lim[~upper])
        general = gen_rows.size > 0
        solver = self.solver
        if solver is None:
            import piqp

            solver = self.solver = piqp.SparseSolver()
            st = solver.settings
            st.verbose = False
            st.eps_abs = st.eps_duality_gap_abs = self.tol
            st.eps_rel = st.eps_duality_gap_rel = self.tol
            st.max_iter = PIQP_MAX_ITER
            hl = np.full(gen_rows.size, -np.inf) if general else None
            solver.setup(P, q, Aeq, beq, G if general else None, hl, hu if general else None, xl, xu)
        else:
            solver.update(P=P, c=q, A=Aeq, b=beq, G=G if general else None,
                          h_u=hu if general else None, x_l=xl, x_u=xu)
        status = solver.solve().name
        if status in _PIQP_INFEASIBLE:
            self.answered += 1
            nan = np.full(self.m, np.nan)
            return QPSolution(_PIQP_INFEASIBLE[status], np.full(n, np.nan), nan, np.nan)
        if status != "PIQP_SOLVED":
            return self._hand_over(P, q, A, b)
        res = solver.result
        self.answered += 1
        z = np.zeros(self.m)
        z[: self.m_eq] = res.y
        if general:
            z[gen_rows] = res.z_u
        # each bound's multiplier to the row that sets it (the first such row on ties)
        bound = np.where(upper, xu[b_col], xl[b_col])
        holds = np.flatnonzero(lim == bound)
        key = 2 * b_col[holds] + upper[holds]
        _, first = np.unique(key, return_index=True)
        holds = holds[first]
        mult = np.where(upper[holds], res.z_bu[b_col[holds]], res.z_bl[b_col[holds]])
        z[bound_rows[holds]] = mult / np.abs(a[holds])
        return QPSolution("Solved", np.array(res.x), z, float(res.info.primal_obj))

    def _hand_over(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution:
        self.fallbacks += 1
        return self.fallback.solve(P, q, A, b)


#: the name of each backend in a result's ``solver`` ("scp+piqp+clarabel") and its timings' counts
BACKEND_NAMES = {"PiqpBackend": "piqp", "BandedIPMBackend": "banded-ipm", "ActiveSetBackend": "active-set",
                 "ClarabelBackend": "clarabel"}


def count_key(name: str) -> str:
    """The timings' key counting the QPs the backend ``name`` (:data:`BACKEND_NAMES`) answered."""
    return f"qps_{name.replace('-', '_')}"


def answered_by(backends: Iterable[Any]) -> dict[str, int]:
    """QPs answered per backend name (:data:`BACKEND_NAMES`), each backend's chain of fallbacks
    followed, every backend counted once."""
    out = dict.fromkeys(BACKEND_NAMES.values(), 0)
    seen: set[int] = set()
    for b in backends:
        while b is not None and id(b) not in seen:
            seen.add(id(b))
            name = BACKEND_NAMES.get(type(b).__name__)
            if name is not None:
                out[name] += int(getattr(b, "answered", 0))
            b = getattr(b, "fallback", None)
    return out


def banded_ipm_applies(kind: str, n: int, virtual: bool, parameters: bool, general_rows: bool) -> bool:
    """Does the banded interior point (:mod:`~scp_arm.scp.banded_ipm`) take a trust-region QP of
    ``n`` variables? For ``"banded"``, and for ``"auto"`` above :data:`PIQP_MAX_VARIABLES` (where
    Clarabel would: at N = 400 and 800, 8–9 and 15–18 ms per QP against Clarabel's 15–22 and
    34–45), when the QP has only variable bounds — no virtual controls, parameters or rows."""
    return (kind == "banded" or (kind == "auto" and n > PIQP_MAX_VARIABLES)) and not (
        virtual or parameters or general_rows)


def make_backend(m_eq: int, m: int, n: int, tol: float, refinement: bool, kind: str = "auto",
                 flat_cost: bool = False, virtual: bool = False, general_rows: bool = False) -> QPBackend:
    """The backend for a QP of ``n`` variables and ``m`` rows (``m_eq`` equalities): ``"clarabel"``,
    ``"piqp"`` (Clarabel behind it), or ``"auto"`` — PIQP up to :data:`PIQP_MAX_VARIABLES` when it
    is installed, for QPs without virtual controls (``virtual``: the SCvx QP's ℓ1 penalty makes it
    LP-like, and on the hard moves PIQP hands 40 % of those to Clarabel after its 40 iterations)
    and costs without flat directions (the LP-like QPs of free final time: T* to the last digits),
    whose inequalities are all variable bounds (``general_rows``: the ground's rows; on the pose
    problem's contact arcs PIQP's multipliers name other active rows than Clarabel's, and the
    polish took 59 Newton steps instead of 2 at N = 100), else Clarabel."""
    clarabel_backend = ClarabelBackend(m_eq, m, tol, refinement)
    if kind in ("clarabel", "banded") or (kind == "auto" and (refinement or flat_cost or virtual or general_rows
                                                  or n > PIQP_MAX_VARIABLES or not _has_piqp())):
        return clarabel_backend
    return PiqpBackend(m_eq, m, tol, clarabel_backend)


@functools.cache
def _has_piqp() -> bool:
    import importlib.util

    return importlib.util.find_spec("piqp") is not None
