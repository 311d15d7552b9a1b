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
from dataclasses import dataclass
from importlib.metadata import version as _osqp_version
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import InvalidParameterError, UnsupportedProblemError
from .model import Array
from .problem import ControlMode, JointBC, Objective, Problem
from .result import Result, Status
from .verify import finalize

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
    """The compiled QP for one problem's grid and constraints; re-solve with new end states."""

    def __init__(self, problem: Problem, settings: QPSettings | None = None) -> None:
        import cvxpy as cp

        check_convex_qp(problem)
        t0 = time.perf_counter()
        self.problem = problem
        self.settings = settings or QPSettings()
        n, T = problem.N, problem.T
        self.TH = cp.Variable((n + 1, 2), name="theta")
        self.V = cp.Variable((n + 1, 2), name="v")  # T θ̇
        self.W = cp.Variable((n, 2), name="w")  # T² θ̈
        self.x0 = cp.Parameter(4, name="x0")  # (θ, T θ̇) at t = 0
        self.xf = cp.Parameter(4, name="xf")
        TH, V, W = self.TH, self.V, self.W
        cons = [TH[1:] == TH[:-1] + V[:-1] / n + W / (2.0 * n * n), V[1:] == V[:-1] + W / n,
                TH[0] == self.x0[:2], V[0] == self.x0[2:], TH[n] == self.xf[:2], V[n] == self.xf[2:]]
        c = problem.constraints
        if c.theta2_bounds is not None:
            lo, hi = c.theta2_bounds
            cons += [TH[:, 1] >= lo, TH[:, 1] <= hi]
        if c.amax is not None:
            a = np.asarray(c.amax) * T * T
            cons += [W <= a[None, :], W >= -a[None, :]]
        if c.vmax is not None:
            v = np.asarray(c.vmax) * T
            cons += [V <= v[None, :], V >= -v[None, :]]
        self.cvx = cp.Problem(cp.Minimize(cp.sum_squares(W) / n), cons)
        if not (self.cvx.is_dcp() and self.cvx.is_qp() and self.cvx.is_dpp()):  # pragma: no cover
            raise UnsupportedProblemError("internal: the accel problem failed CVXPY's DCP/QP/DPP check")
        self.build_time_s = time.perf_counter() - t0
        self._solved_once: set[str] = set()

    def solve(self, start: JointBC | None = None, goal: JointBC | None = None, *,
              solver: str = "clarabel", verify_continuous: bool = True) -> Result:
        """Solve for the problem's end states (or new ones); the first call per solver compiles.

        ``solve_time_s`` is the build time plus this call's time for the first solve,
        this call's time alone for later ones.
        """
        from cvxpy.error import SolverError

        if solver not in SOLVERS:
            raise InvalidParameterError("solver", solver, f"must be one of {', '.join(SOLVERS)}")
        prob = self.problem
        if start is not None or goal is not None:
            prob = prob.replace(start=start or prob.start, goal=goal or prob.goal)
        assert isinstance(prob.start, JointBC) and isinstance(prob.goal, JointBC)
        t0 = time.perf_counter()
        T = prob.T
        self.x0.value = np.concatenate([prob.start.theta, T * np.asarray(prob.start.dtheta)])
        self.xf.value = np.concatenate([prob.goal.theta, T * np.asarray(prob.goal.dtheta)])
        message = ""
        for attempt in range(self.settings.attempts(solver)):  # OSQP: another step size when ADMM stalls
            try:
                with warnings.catch_warnings():  # an inaccurate solve is reported as a status instead
                    warnings.simplefilter("ignore", UserWarning)
                    self.cvx.solve(**self.settings.options(solver, attempt))
                status = _CVXPY_STATUS.get(self.cvx.status, Status.SOLVER_ERROR)
                message = f"{solver}: {self.cvx.status}" + (f" (attempt {attempt + 1})" if attempt else "")
            except SolverError as exc:
                status, message = Status.SOLVER_ERROR, f"{solver} failed: {exc}"
            if status is not Status.SOLVER_ERROR:
                break
        elapsed = time.perf_counter() - t0
        if not self._solved_once:
            elapsed += self.build_time_s
        self._solved_once.add(solver)
        n = prob.N
        if self.W.value is not None and status is Status.OPTIMAL:
            n = prob.N  # the polish works per interval: h θ̇ = V/N, h² θ̈ = W/N²
            th, v, w = np.asarray(self.TH.value), np.asarray(self.V.value) / n, np.asarray(self.W.value) / (n * n)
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
        return finalize(prob, status=status, message=message, x=x, u=u, T=prob.T, solver=solver,
                        iterations=1, solve_time_s=elapsed, verify_continuous=verify_continuous,
                        method="convex QP", optimality="global (convex QP)",
                        timings={"solver": _solver_time(self.cvx)})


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
    n, h, c = problem.N, problem.h, problem.constraints
    nT = 2 * (n + 1)
    iT = np.arange(nT).reshape(n + 1, 2)
    iV = nT + iT
    iW = 2 * nT + np.arange(2 * n).reshape(n, 2)
    nz = 2 * nT + 2 * n
    y = np.concatenate([th.ravel(), v.ravel(), w.ravel()])
    rows: list[list[tuple[int, float]]] = []
    rhs: list[float] = []
    for k in range(n):
        for j in range(2):
            rows.append([(iT[k + 1, j], 1.0), (iT[k, j], -1.0), (iV[k, j], -1.0), (iW[k, j], -0.5)])
            rhs.append(0.0)
            rows.append([(iV[k + 1, j], 1.0), (iV[k, j], -1.0), (iW[k, j], -1.0)])
            rhs.append(0.0)
    ends = ((0, problem.start.theta, h * np.asarray(problem.start.dtheta)),
            (n, problem.goal.theta, h * np.asarray(problem.goal.dtheta)))
    for node, theta, vel in ends:
        for j in range(2):
            rows += [[(iT[node, j], 1.0)], [(iV[node, j], 1.0)]]
            rhs += [float(theta[j]), float(vel[j])]
    bounds: list[tuple[int, float, float]] = []  # (index, bound, +1 upper / −1 lower)
    if c.theta2_bounds is not None:
        bounds += [(int(iT[k, 1]), b, s) for k in range(1, n) for b, s in ((c.theta2_bounds[1], 1.0),
                                                                             (c.theta2_bounds[0], -1.0))]
    if c.amax is not None:
        a = np.asarray(c.amax) * h * h
        bounds += [(int(iW[k, j]), s * a[j], s) for k in range(n) for j in range(2) for s in (1.0, -1.0)]
    if c.vmax is not None:
        vm = np.asarray(c.vmax) * h
        bounds += [(int(iV[k, j]), s * vm[j], s) for k in range(1, n) for j in range(2) for s in (1.0, -1.0)]
    active = {k for k, (i, b, _) in enumerate(bounds) if abs(y[i] - b) <= tol * max(1.0, abs(b))}

    def shaped(yp: Array) -> tuple[Array, Array, Array]:
        return yp[:nT].reshape(n + 1, 2), yp[nT:2 * nT].reshape(n + 1, 2), yp[2 * nT:].reshape(n, 2)

    def violated(yp: Array) -> set[int]:
        return {k for k, (i, b, s) in enumerate(bounds) if s * (yp[i] - b) > 1e-12 * max(1.0, abs(b))}

    for _ in range(8):  # active-set corrections: drop wrong-signed multipliers, add violated bounds
        solved = _equality_qp(rows, rhs, [bounds[k] for k in sorted(active)], nz, iW, n)
        if solved is None:
            return None
        yp, lam_active = solved
        wrong = {k for k, mult in zip(sorted(active), lam_active) if bounds[k][2] * mult < -1e-9}
        bad = violated(yp)
        if not wrong and not bad:
            return shaped(yp)
        active = (active - wrong) | bad
    # dependent active rows (every bound active at the minimum time) make the multipliers
    # non-unique and their signs meaningless: hold the bounds the solver's point holds tightly,
    # and if that is feasible let the KKT gate of the verification (nonnegative multipliers by
    # bounded least squares) decide
    tight = [bounds[k] for k, (i, b, _) in enumerate(bounds) if abs(y[i] - b) <= 1e-7 * max(1.0, abs(b))]
    solved = _equality_qp(rows, rhs, tight, nz, iW, n)
    if solved is not None and not violated(solved[0]):
        return shaped(solved[0])
    return None


def _equality_qp(rows: list[list[tuple[int, float]]], rhs: list[float], active: list[tuple[int, float, float]],
                 nz: int, iW: np.ndarray, n: int) -> tuple[Array, Array] | None:
    """min N³‖W‖² subject to the equality rows and the active bounds held as equalities:
    (y, the active bounds' multipliers scaled by the largest equality multiplier), or None."""
    rows = rows + [[(i, 1.0)] for i, _, _ in active]
    rhs = rhs + [b for _, b, _ in active]
    r_idx = [r for r, row in enumerate(rows) for _ in row]
    c_idx = [col for row in rows for col, _ in row]
    vals = [val for row in rows for _, val in row]
    M = sp.csr_matrix((vals, (r_idx, c_idx)), shape=(len(rows), nz))
    p_diag = np.zeros(nz)
    p_diag[iW.ravel()] = 2.0 * float(n) ** 3
    K = sp.bmat([[sp.diags(p_diag), M.T], [M, None]], format="csc")
    # regularised for dependent active rows (a move at its minimum time: every bound active)
    K_reg = sp.bmat([[sp.diags(p_diag + 1e-12), M.T], [M, -1e-12 * sp.identity(len(rows))]], format="csc")
    b_kkt = np.concatenate([np.zeros(nz), rhs])
    try:
        lu = spla.splu(K_reg)
    except RuntimeError:  # pragma: no cover - the regularised system is nonsingular
        return None
    sol = lu.solve(b_kkt)
    for _ in range(5):  # iterative refinement on the exact system (ill-conditioned: ≈ N⁴)
        sol = sol + lu.solve(b_kkt - K @ sol)
    if not np.all(np.isfinite(sol)):
        return None
    lam = sol[nz:]
    n_eq = len(rows) - len(active)
    scale = max(1.0, float(np.max(np.abs(lam[:n_eq])))) if n_eq else 1.0
    return sol[:nz], lam[n_eq:] / scale  # P y + Mᵀλ = 0: an active upper bound needs λ ≥ 0, a lower one λ ≤ 0


def _solver_time(p: cp.Problem) -> float:
    """The QP solver's own time [s] as CVXPY reports it (NaN when it does not)."""
    stats = p.solver_stats
    return math.nan if stats is None or stats.solve_time is None else float(stats.solve_time)
