"""The acceleration-controlled minimum-energy problem as one convex QP (CVXPY).

The QP is posed in normalised time s = t/T ∈ [0, 1], so that its numbers do not depend on T:
positions Θ ``(N+1, 2)`` [rad], velocities V = T θ̇ ``(N+1, 2)`` and accelerations W = T² θ̈
``(N, 2)`` [rad per unit s], with Δs = 1/N; constraints vectorised over k:

    Θ[k+1] = Θ[k] + V[k]/N + W[k]/(2N²),  V[k+1] = V[k] + W[k]/N   (exact ZOH, double integrator)
    (Θ, V)[0] = x0,  (Θ, V)[N] = xf      (Parameters: re-solves reuse the compiled problem)
    θ2 bounds, |W| ≤ T² amax, |V| ≤ T vmax   (affine, when the problem has them)
    minimise (1/N) Σ‖W_k‖² = T⁴ J,   J = (1/N) Σ‖θ̈_k‖²

Both solvers meet their tolerances alike from T = 1e-4 s to 1e4 s (measured: the closed form to
2e-16 on Clarabel and OSQP), and every solution is polished on its active set
(:func:`polish_active_set`) before the verification's feasibility and KKT gates judge it.

The problem is checked with ``is_dcp()``, ``is_qp()`` and ``is_dpp()`` when built.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.metadata import version as _osqp_version
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InvalidParameterError, UnsupportedProblemError
from ..model.arm import Array
from ..problem.accel_kkt import active_set_solve, joint_qps
from ..problem.definition import ControlMode, JointBC, Objective, Problem
from ..results.finalize import finalize
from ..results.result import Result, Status
from .accel_canonical import _CACHE, Canonical, CanonicalSolve, canonical, parameter_values, structure_of
from .closed_form import min_energy_closed_form, min_energy_closed_forms

if TYPE_CHECKING:
    import cvxpy as cp

__all__ = ["SOLVERS", "AccelQP", "QPSettings", "polish_active_set"]

SOLVERS = ("clarabel", "osqp")
# OSQP 1.0 renamed the setting "polish" to "polishing"
_OSQP_POLISH = "polishing" if int(_osqp_version("osqp").split(".")[0]) >= 1 else "polish"


@dataclass(frozen=True)
class QPSettings:
    """Tolerances of the QP solvers (CVXPY passes them through)."""

    clarabel_tol: float = 1e-10  # gap and feasibility tolerance of Clarabel, range (1e-12, 1e-6)
    osqp_eps: float = 1e-4  # eps_abs = eps_rel of OSQP, range (1e-10, 1e-3); the active-set polish refines it
    osqp_max_iter: int = 20_000  # OSQP iteration cap, range (4e3, 1e6)
    osqp_rho: tuple[float, ...] = (0.1, 10.0, 1.0)  # OSQP's initial ADMM steps, tried in turn until one converges
    clarabel_refinement: bool = False  # Clarabel's iterative refinement (not needed for this QP's digits)

    def options(self, solver: str, attempt: int = 0) -> dict[str, Any]:
        """The solver options of one attempt (OSQP: the ``attempt``-th ADMM step size)."""
        if solver == "clarabel":
            t = self.clarabel_tol
            return {"solver": "CLARABEL", "tol_gap_abs": t, "tol_gap_rel": t, "tol_feas": t,
                    "tol_ktratio": 1e-8, "iterative_refinement_enable": self.clarabel_refinement}
        return {"solver": "OSQP", "eps_abs": self.osqp_eps, "eps_rel": self.osqp_eps, _OSQP_POLISH: True,
                "max_iter": self.osqp_max_iter, "rho": self.osqp_rho[attempt], "eps_prim_inf": 1e-9,
                "eps_dual_inf": 1e-9, "warm_start": attempt == 0}  # a stalled attempt is no start for the next

    def attempts(self, solver: str) -> int:
        return len(self.osqp_rho) if solver == "osqp" else 1


#: CVXPY's status strings (``cvxpy.OPTIMAL`` …; CVXPY is imported only when a QP is built)
_CVXPY_STATUS = {
    "optimal": Status.OPTIMAL,
    "optimal_inaccurate": Status.OPTIMAL,  # a claim only: polished, then the gates decide
    "infeasible": Status.INFEASIBLE,
    "infeasible_inaccurate": Status.INFEASIBLE,
}


def check_convex_qp(problem: Problem) -> None:
    """Raise :class:`UnsupportedProblemError` unless the problem is the convex accel QP."""
    parts = problem.nonconvex_parts()
    if parts:
        raise UnsupportedProblemError("the problem is not a convex QP: " + "; ".join(parts))
    if problem.control is not ControlMode.ACCEL or problem.objective is not Objective.ENERGY:
        raise UnsupportedProblemError(  # pragma: no cover - every other combination is nonconvex
            f"the convex QP handles acceleration control with the energy objective, not "
            f"control={problem.control.value}, objective={problem.objective.value}")


class AccelQP:
    """The QP of one problem's grid and constraints; re-solve with new end states.

    The canonical QP is compiled once per structure and process
    (:func:`~scp_arm.methods.accel_canonical.canonical`): a new ``AccelQP`` of a structure already
    seen, or a re-solve, maps its parameters to the solver's b and updates Clarabel in place."""

    def __init__(self, problem: Problem, settings: QPSettings | None = None) -> None:
        check_convex_qp(problem)
        self.problem = problem
        self.settings = settings or QPSettings()
        self.build_time_s = 0.0  # the structure's CVXPY build, when this object's first solve made it

    @property
    def cvx(self) -> cp.Problem:
        """The CVXPY problem of the structure (built, and checked DCP/QP/DPP, on first use), its
        parameters set to this problem's values."""
        canon = self._canonical()
        for name, value in parameter_values(self.problem).items():
            canon.params[name].value = value
        return canon.cvx

    def _canonical(self) -> Canonical:
        fresh = structure_of(self.problem) not in _CACHE
        canon = canonical(self.problem)
        if fresh:
            self.build_time_s = canon.build_time_s
        return canon

    def solve(self, start: JointBC | None = None, goal: JointBC | None = None, *,
              solver: str = "clarabel", verify_continuous: bool = True, structured: bool = True) -> Result:
        """Solve for the problem's end states (or new ones). With ``structured`` (the default) the
        closed-form optimum without inequalities (:func:`~scp_arm.methods.closed_form.min_energy_closed_form`,
        O(N)) is tried first: where it meets every inequality at the nodes it is the QP's unique
        optimum and no QP solver runs (``solver`` "closed form"); otherwise, or with
        ``structured=False``, ``solver`` solves the canonical QP (Clarabel directly, updated in
        place; OSQP through CVXPY's parameter cache).

        ``solve_time_s`` is this call's time (solver and active-set polish, verification excluded),
        a structure's first compilation in this process included.
        """
        if solver not in SOLVERS:
            raise InvalidParameterError("solver", solver, f"must be one of {', '.join(SOLVERS)}")
        prob = self.problem
        if start is not None or goal is not None:
            prob = prob.replace(start=start or prob.start, goal=goal or prob.goal)
        assert isinstance(prob.start, JointBC) and isinstance(prob.goal, JointBC)
        t0 = time.perf_counter()
        if structured:
            closed = min_energy_closed_form(prob)
            if closed is not None:  # no inequality binds: the relaxation's optimum is feasible, hence optimal
                return _closed_result(prob, closed, time.perf_counter() - t0, verify_continuous)
        return self._solve_qp(prob, solver, verify_continuous, t0)

    def solve_many(self, moves: Sequence[tuple[JointBC, JointBC]], *, solver: str = "clarabel",
                   verify_continuous: bool = True, structured: bool = True) -> list[Result]:
        """:meth:`solve` for many (start, goal) pairs on this grid and these constraints, in
        order, each equal to its own :meth:`solve`: the closed forms of all of them from one
        factorisation (one end-state map, 2 × len(moves) right-hand sides), the canonical QP
        (compiled once, Clarabel updated in place) for those where a bound binds. Each result's
        ``solve_time_s`` is its share of the batch's closed form plus its own QP, if any."""
        if solver not in SOLVERS:
            raise InvalidParameterError("solver", solver, f"must be one of {', '.join(SOLVERS)}")
        t0 = time.perf_counter()
        probs = [self.problem.replace(start=a, goal=b) for a, b in moves]
        closed = min_energy_closed_forms(self.problem, moves) if structured else [None] * len(probs)
        share = (time.perf_counter() - t0) / max(len(probs), 1)
        out = []
        for prob, c in zip(probs, closed):
            t1 = time.perf_counter()
            out.append(_closed_result(prob, c, share, verify_continuous) if c is not None
                       else self._solve_qp(prob, solver, verify_continuous, t1 - share))
        return out

    def _solve_qp(self, prob: Problem, solver: str, verify_continuous: bool, t0: float) -> Result:
        """The canonical QP for ``prob`` (this object's structure), polished and verified."""
        canon = self._canonical()
        values = parameter_values(prob)
        if solver == "clarabel":
            out = canon.solve(canon.b(values), self.settings.clarabel_tol)
        else:
            out = _osqp(canon, values, self.settings)
        status, message = out.status, out.message
        t_polish = time.perf_counter()
        n = prob.N
        if status is Status.OPTIMAL:  # the polish works per interval: h θ̇ = V/N, h² θ̈ = W/N²
            th, v, w = out.theta, out.v / n, out.w / (n * n)
            polished = polish_active_set(prob, th, v, w)
            if polished is not None:
                th, v, w = polished
                message += "; polished on its active set"
            h = prob.h
            x = np.hstack([th, v / h])
            u = w / (h * h)
        else:
            x, u = np.full((n + 1, 4), np.nan), np.full((n, 2), np.nan)
            if status is Status.INFEASIBLE:
                message = (f"{solver}: the QP is infeasible (the constraints admit no trajectory "
                           f"between the boundary conditions on this grid)")
        done = time.perf_counter()
        return finalize(prob, status=status, message=message, x=x, u=u, T=prob.T, solver=solver,
                        iterations=out.iterations, solve_time_s=done - t0, verify_continuous=verify_continuous,
                        method="convex QP", optimality="global (convex QP)",
                        timings={"solver": out.solver_time_s, "polish": done - t_polish,
                                 "canonical_build": self.build_time_s})


def _closed_result(prob: Problem, closed: tuple[Array, Array], seconds: float, verify_continuous: bool) -> Result:
    """The Result of a closed-form optimum (:func:`~scp_arm.methods.closed_form.min_energy_closed_form`)."""
    return finalize(prob, status=Status.OPTIMAL, message="closed form: no inequality binds", x=closed[0],
                    u=closed[1], T=prob.T, solver="closed form", iterations=0, solve_time_s=seconds,
                    verify_continuous=verify_continuous, method="convex QP", optimality="global (convex QP)",
                    timings={"closed_form": seconds})


def _osqp(canon: Canonical, values: dict[str, Array], settings: QPSettings) -> CanonicalSolve:
    """OSQP on the structure's CVXPY problem (its parameter cache: no re-canonicalisation), another
    ADMM step size while it stalls."""
    from cvxpy.error import SolverError

    for name, value in values.items():
        canon.params[name].value = value
    cvx, n = canon.cvx, canon.structure.N
    status, message = Status.SOLVER_ERROR, ""
    for attempt in range(settings.attempts("osqp")):
        try:
            with warnings.catch_warnings():  # an inaccurate solve is reported as a status instead
                warnings.simplefilter("ignore", UserWarning)
                cvx.solve(**settings.options("osqp", attempt))
            status = _CVXPY_STATUS.get(cvx.status, Status.SOLVER_ERROR)
            message = f"osqp: {cvx.status}" + (f" (attempt {attempt + 1})" if attempt else "")
        except SolverError as exc:
            status, message = Status.SOLVER_ERROR, f"osqp failed: {exc}"
        if status is not Status.SOLVER_ERROR:
            break
    th, v, w = (canon.variables[k].value for k in ("theta", "v", "w"))
    if status is not Status.OPTIMAL or w is None:
        status = Status.INFEASIBLE if status is Status.INFEASIBLE else (
            Status.SOLVER_ERROR if status is Status.OPTIMAL else status)
        th = v = np.full((n + 1, 2), np.nan)
        w = np.full((n, 2), np.nan)
    return CanonicalSolve(status, np.asarray(th), np.asarray(v), np.asarray(w), message, _solver_time(cvx), 1)


def polish_active_set(problem: Problem, th: Array, v: Array, w: Array,
                      tol: float = 1e-4) -> tuple[Array, Array, Array] | None:
    """The QP's exact solution on the active set of a solver's approximate one, or None.

    In the QP's variables (Θ, V = hθ̇, W = h²θ̈, see the module docstring): the bounds within
    ``tol`` (relative) of being active become equalities, and the equality-constrained QP
    min N³‖W‖² is solved from its KKT system (one sparse LU of it regularised by 1e-12, then
    iterative refinement on the exact system); bounds whose
    multiplier has the wrong sign are released and violated ones added, up to 8 times. The
    result is returned only when it satisfies every bound and every active bound's multiplier
    has the right sign — the QP's optimum; the gates of :func:`~scp_arm.verify.finalize` check
    it independently.
    """
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    banded = _polish_banded(problem, th, v, w, tol)
    if banded is not None:
        return banded
    n = problem.N
    nT = 2 * (n + 1)
    iT = np.arange(nT).reshape(n + 1, 2)
    iV = nT + iT
    iW = 2 * nT + np.arange(2 * n).reshape(n, 2)
    nz = 2 * nT + 2 * n
    y = np.concatenate([th.ravel(), v.ravel(), w.ravel()])
    eq = _equality_rows(problem, iT, iV, iW)
    b_idx, b_val, b_sgn = _bounds(problem, iT, iV, iW)
    floor = np.maximum(1.0, np.abs(b_val))
    active = np.abs(y[b_idx] - b_val) <= tol * floor

    def shaped(yp: Array) -> tuple[Array, Array, Array]:
        return yp[:nT].reshape(n + 1, 2), yp[nT:2 * nT].reshape(n + 1, 2), yp[2 * nT:].reshape(n, 2)

    def violated(yp: Array) -> Array:
        return b_sgn * (yp[b_idx] - b_val) > 1e-12 * floor

    for _ in range(8):  # active-set corrections: drop wrong-signed multipliers, add violated bounds
        on = np.flatnonzero(active)
        solved = _equality_qp(eq, b_idx[on], b_val[on], nz, iW, n)
        if solved is None:
            return None
        yp, lam_active = solved
        wrong = np.zeros_like(active)
        wrong[on] = b_sgn[on] * lam_active < -1e-9
        bad = violated(yp)
        if not wrong.any() and not bad.any():
            return shaped(yp)
        active = (active & ~wrong) | bad
    # dependent active rows (every bound active at the minimum time) make the multipliers
    # non-unique and their signs meaningless: hold the bounds the solver's point holds tightly,
    # and if that is feasible let the KKT gate of the verification (nonnegative multipliers by
    # bounded least squares) decide
    tight = np.flatnonzero(np.abs(y[b_idx] - b_val) <= 1e-7 * floor)
    solved = _equality_qp(eq, b_idx[tight], b_val[tight], nz, iW, n)
    if solved is not None and not violated(solved[0]).any():
        return shaped(solved[0])
    return None


def _polish_banded(problem: Problem, th: Array, v: Array, w: Array, tol: float) -> tuple[Array, Array, Array] | None:
    """The polish per joint on its banded KKT system (:func:`~scp_arm.problem.accel_kkt.active_set_solve`
    from the solver's active set, O(N)); None when a joint's active set does not settle or is
    singular (then the general polish below)."""
    n = problem.N
    out = []
    for j, qp in enumerate(joint_qps(problem)):
        y0 = np.concatenate([th[:, j], v[:, j], w[:, j]])
        # the active set read at 1e-8 first (an interior point's actives are that close: 1–2 rounds at
        # N = 20000, where 1e-4 takes in near-active bounds and 40 rounds do not settle), then looser
        # (an ADMM point's, OSQP at eps 1e-4)
        y = next((y for t, rounds in ((1e-8, 12), (1e-6, 12), (tol, 40)) if t <= tol
                  and (y := active_set_solve(qp, y0, tol=t, rounds=rounds)) is not None), None)
        if y is None:
            return None
        out.append(y)
    ys = np.stack(out, axis=1)  # (3N + 2, 2)
    return ys[:n + 1], ys[n + 1:2 * n + 2], ys[2 * n + 2:]


def _equality_rows(problem: Problem, iT: np.ndarray, iV: np.ndarray, iW: np.ndarray) -> _Rows:
    """The QP's equality rows in the polish's variables: per (k, j) Θ_{k+1} − Θ_k − V_k − W_k/2 = 0
    and V_{k+1} − V_k − W_k = 0, then the boundary conditions (Θ and V = hθ̇ at both ends)."""
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    n, h = problem.N, problem.h
    k, j = (g.ravel() for g in np.meshgrid(np.arange(n), np.arange(2), indexing="ij"))
    r_th, r_v = 4 * k + 2 * j, 4 * k + 2 * j + 1
    ends = ((0, problem.start.theta, h * np.asarray(problem.start.dtheta)),
            (n, problem.goal.theta, h * np.asarray(problem.goal.dtheta)))
    end_cols = np.array([[iT[node, jj], iV[node, jj]] for node, _, _ in ends for jj in range(2)]).ravel()
    end_rhs = np.array([[theta[jj], vel[jj]] for _, theta, vel in ends for jj in range(2)], dtype=float).ravel()
    r_end = 4 * n + np.arange(end_cols.size)
    rows = np.concatenate([np.repeat(r_th, 4), np.repeat(r_v, 3), r_end])
    cols = np.concatenate([np.stack([iT[k + 1, j], iT[k, j], iV[k, j], iW[k, j]], axis=1).ravel(),
                           np.stack([iV[k + 1, j], iV[k, j], iW[k, j]], axis=1).ravel(), end_cols])
    vals = np.concatenate([np.tile([1.0, -1.0, -1.0, -0.5], k.size), np.tile([1.0, -1.0, -1.0], k.size),
                           np.ones(end_cols.size)])
    return _Rows(rows, cols, vals, np.concatenate([np.zeros(4 * n), end_rhs]), 4 * n + end_cols.size)


def _bounds(problem: Problem, iT: np.ndarray, iV: np.ndarray, iW: np.ndarray) -> tuple[np.ndarray, Array, Array]:
    """The QP's bounds in the polish's variables: (index, value, +1 upper / −1 lower) arrays."""
    n, h, c = problem.N, problem.h, problem.constraints
    idx_l: list[np.ndarray] = []
    val_l: list[Array] = []
    sgn_l: list[Array] = []
    for j, bounds in enumerate(c.angle_bounds):
        if bounds is None:
            continue
        inner = iT[1:n, j]
        for bound, sg in ((bounds[1], 1.0), (bounds[0], -1.0)):
            idx_l.append(inner)
            val_l.append(np.full(inner.size, bound))
            sgn_l.append(np.full(inner.size, sg))
    for lim, block in ((c.amax, iW), (c.vmax, iV[1:n])):
        if lim is not None:
            scale = h * h if block is iW else h
            for sg in (1.0, -1.0):
                idx_l.append(block.ravel())
                val_l.append(np.tile(sg * np.asarray(lim) * scale, block.shape[0]))
                sgn_l.append(np.full(block.size, sg))
    if not idx_l:
        return np.zeros(0, int), np.zeros(0), np.zeros(0)
    return np.concatenate(idx_l).astype(int), np.concatenate(val_l), np.concatenate(sgn_l)


@dataclass(frozen=True)
class _Rows:
    """Equality rows in COO form: M[rows, cols] = vals, M y = rhs, ``count`` rows."""

    rows: Array
    cols: Array
    vals: Array
    rhs: Array
    count: int


def _equality_qp(eq: _Rows, act_idx: Array, act_val: Array, nz: int, iW: np.ndarray,
                 n: int) -> tuple[Array, Array] | None:
    """min N³‖W‖² subject to the equality rows and the active bounds y[act_idx] = act_val held as
    equalities: (y, the active bounds' multipliers scaled by the largest equality multiplier), or None."""
    m = eq.count + act_idx.size
    r = np.concatenate([eq.rows, eq.count + np.arange(act_idx.size)])
    c = np.concatenate([eq.cols, act_idx])
    v = np.concatenate([eq.vals, np.ones(act_idx.size)])
    p_diag = np.zeros(nz)
    p_diag[iW.ravel()] = 2.0 * float(n) ** 3
    dz, dm = np.arange(nz), nz + np.arange(m)
    # K = [[P, Mᵀ], [M, 0]], and regularised (dependent active rows: a move at its minimum time)
    k_rows = np.concatenate([dz, nz + r, c])
    k_cols = np.concatenate([dz, c, nz + r])
    K = sp.csc_matrix((np.concatenate([p_diag, v, v]), (k_rows, k_cols)), shape=(nz + m, nz + m))
    reg = sp.csc_matrix((np.concatenate([np.full(nz, 1e-12), np.full(m, -1e-12)]),
                         (np.concatenate([dz, dm]), np.concatenate([dz, dm]))), shape=(nz + m, nz + m))
    b_kkt = np.concatenate([np.zeros(nz), eq.rhs, act_val])
    try:
        lu = spla.splu(sp.csc_matrix(K + reg))
    except RuntimeError:  # pragma: no cover - the regularised system is nonsingular
        return None
    sol = lu.solve(b_kkt)
    for _ in range(5):  # iterative refinement on the exact system (ill-conditioned: ≈ N⁴)
        sol = sol + lu.solve(b_kkt - K @ sol)
    if not np.all(np.isfinite(sol)):
        return None
    lam = sol[nz:]
    scale = max(1.0, float(np.max(np.abs(lam[:eq.count])))) if eq.count else 1.0
    return sol[:nz], lam[eq.count:] / scale  # P y + Mᵀλ = 0: an active upper bound needs λ ≥ 0, a lower one λ ≤ 0


def _solver_time(p: cp.Problem) -> float:
    """The QP solver's own time [s] as CVXPY reports it (NaN when it does not)."""
    stats = p.solver_stats
    return math.nan if stats is None or stats.solve_time is None else float(stats.solve_time)
