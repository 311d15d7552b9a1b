"""A solver's answer made a :class:`~scp_arm.results.result.Result`: verified on the model, its
objective recomputed from (x, u), a failed ``optimal`` demoted to ``solver_error`` with the
measured numbers (the verification itself: :mod:`~scp_arm.results.verify`)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..model.arm import Array
from ..problem.bounds import energy_lower_bound
from ..problem.definition import Problem
from ..scp import NLP
from .result import DEFECT_TOL, KKT_TOL, VIOLATION_TOL, Certificate, EnergyBound, IterationRecord, Result, Status
from .verify import energy_objective, verify

__all__ = ["finalize"]


def finalize(problem: Problem, *, status: Status, message: str, x: Array, u: Array, T: float,
             solver: str, iterations: int, solve_time_s: float, history: tuple[IterationRecord, ...] = (),
             method: str = "", optimality: str = "", initial_guess: str = "",
             timings: Mapping[str, float] | None = None, certificate: Certificate | None = None,
             verify_continuous: bool = True, nlp: NLP | None = None) -> Result:
    """Verify (x, u), compute the objective from them, and demote a failed ``optimal``.

    A solver's ``optimal`` whose defect or node violation exceeds 1e-8 becomes
    ``solver_error`` with the measured numbers in the message; ``optimality`` is kept only for
    an ``optimal`` result. ``nlp``: the transcription the run solved (for the KKT check; None:
    built again).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    n = u.shape[0]
    ver = (verify(problem, x, u, T, continuous=verify_continuous, kkt=status is Status.OPTIMAL, nlp=nlp)
           if np.all(np.isfinite(x)) else None)
    objective = float(T) if problem.free_time else energy_objective(u)
    if status is Status.OPTIMAL and ver is not None and ver.feasible and not ver.first_order:
        status = Status.SOLVER_ERROR
        what = ", ".join(f"{k} {v:.2g}" for k, v in ver.kkt.items() if k != "active")
        message = (f"solver reported optimal but the KKT residual is {ver.kkt_residual:.3g} (tol {KKT_TOL:g}; "
                   f"{what}): not a first-order point of the transcribed problem")
    if status is Status.OPTIMAL and (ver is None or not ver.passed):
        worst = "none" if ver is None else max(ver.violations, key=ver.violations.__getitem__, default="none")
        status = Status.SOLVER_ERROR
        message = (f"solver reported optimal but verification failed: dynamics defect "
                   f"{ver.max_dynamics_defect if ver else math.nan:.3g} (tol {DEFECT_TOL:g}), "
                   f"constraint violation {ver.max_constraint_violation if ver else math.nan:.3g} "
                   f"(tol {VIOLATION_TOL:g}, worst: {worst})")
    return Result(problem=problem, status=status, message=message, t=np.linspace(0.0, T, n + 1), x=x, u=u,
                  objective=objective, T=float(T), N=n, solver=solver, iterations=iterations,
                  solve_time_s=solve_time_s, verification=ver, history=history, method=method,
                  optimality=optimality if status is Status.OPTIMAL else "", initial_guess=initial_guess,
                  timings=dict(timings or {}), nonconvex_parts=tuple(problem.nonconvex_parts()),
                  certificate=certificate, energy_bound=_energy_bound(problem, objective))


def _energy_bound(problem: Problem, objective: float) -> EnergyBound | None:
    """The mechanics' lower bound on J where one applies (:func:`~scp_arm.problem.bounds.energy_lower_bound`)."""
    bound = energy_lower_bound(problem)
    if bound is None:
        return None
    return EnergyBound(bound.value, objective / bound.value, bound.justification)
