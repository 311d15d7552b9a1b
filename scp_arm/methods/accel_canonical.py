"""The acceleration QP compiled once per structure: CVXPY's canonical data, its parameter map, and a
Clarabel solver updated in place.

A structure is (N, which of the θ2 bounds, acceleration and velocity limits are on). Every number
that varies within a structure — the end states, T (through the limits' scaling), the limits'
values — is a CVXPY Parameter, so the canonical QP (P, q, A and the cones) is the same for every
problem of the structure and only b moves. The first problem of a structure pays CVXPY (build,
DCP/QP/DPP check, ``get_problem_data``); later ones, in this process, map their parameters to b by
the canonical program's own affine map (one sparse product, read off CVXPY's parameter tensor
and checked against CVXPY's b when built) and re-solve Clarabel after ``update(b=…)``
(presolve off: Clarabel keeps its symbolic factorisation).

In normalised time s = t/T (the module :mod:`~scp_arm.methods.accel_qp` states the QP): Θ
``(N+1, 2)``, V = T θ̇ ``(N+1, 2)``, W = T² θ̈ ``(N, 2)``.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from ..errors import UnsupportedProblemError
from ..model.arm import Array
from ..problem.definition import JointBC, Problem
from ..results.result import Status

if TYPE_CHECKING:
    import cvxpy as cp

__all__ = ["Canonical", "CanonicalSolve", "Structure", "canonical", "parameter_values", "structure_of"]

#: structures kept per process (each a few hundred kB at N = 800)
KEPT = 8


@dataclass(frozen=True)
class Structure:
    """What the canonical QP depends on: the grid and which inequalities exist."""

    N: int
    theta2: bool
    amax: bool
    vmax: bool
    theta1: bool = False


def structure_of(problem: Problem) -> Structure:
    """The structure of the acceleration QP of ``problem``."""
    c = problem.constraints
    return Structure(problem.N, c.theta2_bounds is not None, c.amax is not None, c.vmax is not None,
                     c.theta1_bounds is not None)


def parameter_values(problem: Problem) -> dict[str, Array]:
    """The parameter values of ``problem``: its end states and limits in the QP's units."""
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    T, c = problem.T, problem.constraints
    out = {"x0": np.concatenate([problem.start.theta, T * np.asarray(problem.start.dtheta)]),
           "xf": np.concatenate([problem.goal.theta, T * np.asarray(problem.goal.dtheta)])}
    if c.theta2_bounds is not None:
        out["th2"] = np.asarray(c.theta2_bounds, dtype=float)
    if c.theta1_bounds is not None:
        out["th1"] = np.asarray(c.theta1_bounds, dtype=float)
    if c.amax is not None:
        out["a"] = np.asarray(c.amax, dtype=float) * T * T
    if c.vmax is not None:
        out["v"] = np.asarray(c.vmax, dtype=float) * T
    return out


@dataclass(frozen=True)
class CanonicalSolve:
    """One Clarabel solve: status, (Θ, V, W) in the QP's variables (NaN unless solved), Clarabel's
    status string, its own solve time and iterations [s]."""

    status: Status
    theta: Array
    v: Array
    w: Array
    message: str
    solver_time_s: float
    iterations: int


@dataclass(eq=False)
class Canonical:
    """The canonical data of one structure and its persistent Clarabel solver (per tolerance)."""

    structure: Structure
    cvx: cp.Problem
    params: dict[str, cp.Parameter]
    variables: dict[str, cp.Variable]  # "theta", "v", "w"
    P: sp.csc_matrix
    q: Array
    A: sp.csc_matrix
    zero: int
    nonneg: int
    cols: dict[str, int]  # first column of Θ, V, W in the solver's x (column-major blocks)
    param_cols: dict[str, tuple[int, int]]  # name → (offset, size) in the parameter vector
    param_size: int
    b_rows: np.ndarray  # the rows of b that depend on the parameters or the constant ...
    b_map: sp.csr_matrix  # ... and their map from the parameter vector (constant last)
    build_time_s: float
    solvers: dict[float, Any] = field(default_factory=dict)  # Clarabel solvers by tolerance
    lock: threading.Lock = field(default_factory=threading.Lock)  # one update-and-solve at a time (threads)

    def b(self, values: dict[str, Array]) -> Array:
        """The canonical b ``(zero + nonneg,)`` for parameter values."""
        vec = np.zeros(self.param_size + 1)
        for name, (offset, size) in self.param_cols.items():
            vec[offset:offset + size] = np.ravel(values[name], order="F")
        vec[-1] = 1.0
        out = np.zeros(self.zero + self.nonneg)
        out[self.b_rows] = self.b_map @ vec
        return out

    def solve(self, b: Array, tol: float) -> CanonicalSolve:
        """Clarabel on (P, q, A, b) — its solver for ``tol`` made once, then updated with b."""
        import clarabel

        with self.lock:  # the solver is updated in place: a second thread must not update it mid-solve
            solver = self.solvers.get(tol)
            if solver is None:
                solver = clarabel.DefaultSolver(self.P, self.q, self.A, b, self.cones(), _settings(tol))
                self.solvers[tol] = solver
            else:
                solver.update(b=b)
            sol = solver.solve()
            return self._read(sol)

    def solve_raw(self, b: Array, tol: float) -> tuple[float, float]:
        """The limit: Clarabel's own setup and solve on the canonical QP, a fresh solver
        (wall [s], objective of the QP) — what any caller of this QP pays at least."""
        import clarabel

        t0 = time.perf_counter()
        sol = clarabel.DefaultSolver(self.P, self.q, self.A, b, self.cones(), _settings(tol)).solve()
        return time.perf_counter() - t0, float(sol.obj_val)

    def cones(self) -> list[Any]:
        import clarabel

        return [clarabel.ZeroConeT(self.zero), clarabel.NonnegativeConeT(self.nonneg)]

    def _read(self, sol: Any) -> CanonicalSolve:
        n = self.structure.N
        status = _STATUS.get(str(sol.status), Status.SOLVER_ERROR)
        if status is Status.OPTIMAL:
            x = np.asarray(sol.x)
            th, v, w = (x[self.cols[k]:self.cols[k] + size].reshape((rows, 2), order="F")
                        for k, rows, size in (("theta", n + 1, 2 * (n + 1)), ("v", n + 1, 2 * (n + 1)),
                                              ("w", n, 2 * n)))
        else:
            th = v = np.full((n + 1, 2), np.nan)
            w = np.full((n, 2), np.nan)
        return CanonicalSolve(status, th, v, w, f"clarabel: {sol.status}", float(sol.solve_time), int(sol.iterations))


#: Clarabel's statuses (its Python enum's names)
_STATUS = {"Solved": Status.OPTIMAL, "AlmostSolved": Status.OPTIMAL,  # a claim only: polished, then the gates
           "PrimalInfeasible": Status.INFEASIBLE, "AlmostPrimalInfeasible": Status.INFEASIBLE}


def _settings(tol: float) -> Any:
    import clarabel

    st = clarabel.DefaultSettings()
    st.verbose = False
    st.presolve_enable = False  # data updates need the problem as given
    st.input_sparse_dropzeros = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
    st.tol_ktratio = 1e-8
    st.iterative_refinement_enable = False
    return st


_CACHE: OrderedDict[Structure, Canonical] = OrderedDict()
_CACHE_LOCK = threading.Lock()


def canonical(problem: Problem) -> Canonical:
    """The canonical QP of ``problem``'s structure (built on first use in this process, the
    :data:`KEPT` most recent kept)."""
    key = structure_of(problem)
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    built = _build(key, problem)
    with _CACHE_LOCK:
        built = _CACHE.setdefault(key, built)  # (another thread may have built it meanwhile: one is kept)
        while len(_CACHE) > KEPT:
            _CACHE.popitem(last=False)
    return built


def _build(key: Structure, problem: Problem) -> Canonical:
    import cvxpy as cp

    t0 = time.perf_counter()
    n = key.N
    TH = cp.Variable((n + 1, 2), name="theta")
    V = cp.Variable((n + 1, 2), name="v")  # T θ̇
    W = cp.Variable((n, 2), name="w")  # T² θ̈
    params = {"x0": cp.Parameter(4, name="x0"), "xf": cp.Parameter(4, name="xf")}
    x0, xf = params["x0"], params["xf"]
    cons = [TH[1:] == TH[:-1] + V[:-1] / n + W / (2.0 * n * n), V[1:] == V[:-1] + W / n,
            TH[0] == x0[:2], V[0] == x0[2:], TH[n] == xf[:2], V[n] == xf[2:]]
    if key.theta2:
        th2 = params["th2"] = cp.Parameter(2, name="theta2_bounds")
        cons += [TH[:, 1] >= th2[0], TH[:, 1] <= th2[1]]
    if key.theta1:
        th1 = params["th1"] = cp.Parameter(2, name="theta1_bounds")
        cons += [TH[:, 0] >= th1[0], TH[:, 0] <= th1[1]]
    for name, flag, var in (("a", key.amax, W), ("v", key.vmax, V)):
        if flag:
            lim = params[name] = cp.Parameter(2, nonneg=True, name=f"{name}_limit")
            row = cp.reshape(lim, (1, 2), order="C")
            cons += [var <= row, var >= -row]
    cvx = cp.Problem(cp.Minimize(cp.sum_squares(W) / n), cons)
    if not (cvx.is_dcp() and cvx.is_qp() and cvx.is_dpp()):  # pragma: no cover
        raise UnsupportedProblemError("internal: the accel problem failed CVXPY's DCP/QP/DPP check")
    probe = parameter_values(problem)
    for name, par in params.items():
        par.value = probe[name]
    data, _, _ = cvx.get_problem_data(cp.CLARABEL)
    prog = data["param_prob"]
    var_cols = {"theta": prog.var_id_to_col[TH.id], "v": prog.var_id_to_col[V.id], "w": prog.var_id_to_col[W.id]}
    param_cols = {name: (prog.param_id_to_col[par.id], int(par.size)) for name, par in params.items()}
    rows, b_map = _b_map(prog)
    out = Canonical(key, cvx, params, {"theta": TH, "v": V, "w": W}, sp.triu(data["P"]).tocsc(),
                    np.asarray(data["c"], dtype=float), sp.csc_matrix(data["A"]), int(data["dims"].zero),
                    int(data["dims"].nonneg), var_cols,
                    param_cols, int(prog.total_param_size), rows, b_map, 0.0)
    if not np.array_equal(out.b(probe), np.asarray(data["b"], dtype=float)):  # pragma: no cover - a CVXPY change
        raise UnsupportedProblemError("internal: CVXPY's parameter tensor does not give its own b")
    out.build_time_s = time.perf_counter() - t0
    return out


def _b_map(prog: Any) -> tuple[Array, sp.csr_matrix]:
    """The rows of b and their linear map from the parameter vector, read off the canonical
    program's tensor: [A b] is a CSC matrix whose data are (tensor @ parameter vector); b is its
    last column."""
    reduced = prog.reduced_A
    reduced.cache(False)
    if reduced.problem_data_index is None:  # pragma: no cover - a program without parameters
        raise UnsupportedProblemError("internal: the accel QP has no parameter tensor")
    indices, indptr, shape = reduced.problem_data_index
    last = shape[1] - 1
    part = slice(int(indptr[last]), int(indptr[last + 1]))
    return np.asarray(indices[part], dtype=np.int64), sp.csr_matrix(reduced.reduced_mat[part])
