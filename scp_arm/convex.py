"""The acceleration-controlled minimum-energy problem as one convex QP (CVXPY).

Decision variables X ``(N+1, 4)`` and U ``(N, 2)``; constraints vectorised over k:

    X[1:] = X[:-1] Adᵀ + U Bdᵀ           (exact ZOH of the double integrator)
    X[0] = x0,  X[N] = xf                (Parameters: re-solves reuse the compiled problem)
    θ2 bounds, |θ̈| ≤ amax, |θ̇| ≤ vmax   (affine, when the problem has them)
    minimise (1/T) Σ h‖U_k‖²

The problem is checked with ``is_dcp()``, ``is_qp()`` and ``is_dpp()`` when built.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from importlib.metadata import version as _osqp_version
from typing import Any

import cvxpy as cp
import numpy as np

from .errors import InvalidParameterError, UnsupportedProblemError
from .problem import ControlMode, JointBC, Objective, Problem
from .result import Result, Status
from .transcription import LinearStep
from .verify import finalize

__all__ = ["SOLVERS", "AccelQP", "QPSettings"]

SOLVERS = ("clarabel", "osqp")
# OSQP 1.0 renamed the setting "polish" to "polishing"
_OSQP_POLISH = "polishing" if int(_osqp_version("osqp").split(".")[0]) >= 1 else "polish"


@dataclass(frozen=True)
class QPSettings:
    """Tolerances of the QP solvers (CVXPY passes them through)."""

    clarabel_tol: float = 1e-10  # gap and feasibility tolerance of Clarabel, range (1e-12, 1e-6)
    osqp_eps: float = 1e-8  # eps_abs = eps_rel of OSQP, range (1e-10, 1e-3); polishing refines it
    osqp_max_iter: int = 20_000  # OSQP iteration cap, range (4e3, 1e6)
    clarabel_refinement: bool = False  # Clarabel's iterative refinement (not needed for this QP's digits)

    def options(self, solver: str) -> dict[str, Any]:
        if solver == "clarabel":
            t = self.clarabel_tol
            return {"solver": cp.CLARABEL, "tol_gap_abs": t, "tol_gap_rel": t, "tol_feas": t,
                    "tol_ktratio": 1e-8, "iterative_refinement_enable": self.clarabel_refinement}
        return {"solver": cp.OSQP, "eps_abs": self.osqp_eps, "eps_rel": self.osqp_eps, _OSQP_POLISH: True,
                "max_iter": self.osqp_max_iter, "eps_prim_inf": 1e-9, "eps_dual_inf": 1e-9}


_CVXPY_STATUS = {
    cp.OPTIMAL: Status.OPTIMAL,
    cp.INFEASIBLE: Status.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: Status.INFEASIBLE,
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
        check_convex_qp(problem)
        t0 = time.perf_counter()
        self.problem = problem
        self.settings = settings or QPSettings()
        n, h = problem.N, problem.h
        step = LinearStep.of(problem.model, h)
        self.X = cp.Variable((n + 1, 4), name="X")
        self.U = cp.Variable((n, 2), name="U")
        self.x0 = cp.Parameter(4, name="x0")
        self.xf = cp.Parameter(4, name="xf")
        X, U = self.X, self.U
        cons = [X[1:] == X[:-1] @ step.ad.T + U @ step.bd.T, X[0] == self.x0, X[n] == self.xf]
        c = problem.constraints
        if c.theta2_bounds is not None:
            lo, hi = c.theta2_bounds
            cons += [X[:, 1] >= lo, X[:, 1] <= hi]
        if c.amax is not None:
            a = np.asarray(c.amax)
            cons += [U <= a[None, :], U >= -a[None, :]]
        if c.vmax is not None:
            v = np.asarray(c.vmax)
            cons += [X[:, 2:] <= v[None, :], X[:, 2:] >= -v[None, :]]
        self.cvx = cp.Problem(cp.Minimize((h / problem.T) * cp.sum_squares(U)), cons)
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
        if solver not in SOLVERS:
            raise InvalidParameterError("solver", solver, f"must be one of {', '.join(SOLVERS)}")
        prob = self.problem
        if start is not None or goal is not None:
            prob = prob.replace(start=start or prob.start, goal=goal or prob.goal)
        assert isinstance(prob.start, JointBC) and isinstance(prob.goal, JointBC)
        t0 = time.perf_counter()
        self.x0.value = prob.start.state
        self.xf.value = prob.goal.state
        message = ""
        try:
            with warnings.catch_warnings():  # an inaccurate solve is reported as a status instead
                warnings.simplefilter("ignore", UserWarning)
                self.cvx.solve(**self.settings.options(solver))
            status = _CVXPY_STATUS.get(self.cvx.status, Status.SOLVER_ERROR)
            message = f"{solver}: {self.cvx.status}"
        except cp.error.SolverError as exc:
            status, message = Status.SOLVER_ERROR, f"{solver} failed: {exc}"
        elapsed = time.perf_counter() - t0
        if not self._solved_once:
            elapsed += self.build_time_s
        self._solved_once.add(solver)
        n = prob.N
        if self.U.value is not None and status is Status.OPTIMAL:
            x, u = np.asarray(self.X.value), np.asarray(self.U.value)
        else:
            x, u = np.full((n + 1, 4), np.nan), np.full((n, 2), np.nan)
            if status is Status.INFEASIBLE:
                message = (f"{solver}: the QP is infeasible (the constraints admit no trajectory "
                           f"between the boundary conditions on this grid)")
        return finalize(prob, status=status, message=message, x=x, u=u, T=prob.T, solver=solver,
                        iterations=1, solve_time_s=elapsed, verify_continuous=verify_continuous,
                        method="convex QP", optimality="global (convex QP)",
                        timings={"solver": _solver_time(self.cvx)})


def _solver_time(p: cp.Problem) -> float:
    """The QP solver's own time [s] as CVXPY reports it (NaN when it does not)."""
    stats = p.solver_stats
    return math.nan if stats is None or stats.solve_time is None else float(stats.solve_time)
