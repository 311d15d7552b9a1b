"""The time–energy trade-off of one move: minimum energy J(T) from the minimum time T* to T_max.

T* is the optimum of the same problem with the time objective (certified global where the
relaxation certifies it, see :mod:`scp_arm.methods.time_optimal`). The front is J at ``points``
horizons spaced geometrically from T* to T_max (the energy falls roughly like T⁻³ for a double
integrator, so the interesting part is near T*). Under acceleration control every point is one
convex QP (global); under torque control each point is a local solve warm-started from the
previous point's solution (continuation along T: the same nodes, the same controls), so the
front follows one family of motions, or the default global search per point with ``starts``.
A horizon below T* is infeasible, which is why the front starts there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidParameterError
from ..problem.definition import ControlMode, Objective, Problem
from ..results.result import Result, Status

__all__ = ["ParetoFront", "ParetoPoint", "pareto_front"]


@dataclass(frozen=True)
class ParetoPoint:
    """One horizon of the front: T [s], the minimum energy J found there, and what J is."""

    T: float
    objective: float  # J (mean squared control: [rad²/s⁴] or [N²·m²]); NaN unless optimal
    status: Status
    optimality: str
    iterations: int
    verified: bool


@dataclass(frozen=True)
class ParetoFront:
    """The front and the solves behind it: ``time`` is the minimum-time solve, ``results`` one
    energy solve per point."""

    problem: Problem  # the energy problem (its T is replaced along the front)
    t_min: float  # T* [s]
    t_min_certified: bool  # T* is certified globally minimal
    time: Result
    points: tuple[ParetoPoint, ...]
    results: tuple[Result, ...]

    def table(self) -> str:
        """A Markdown table of the front."""
        unit = "N²·m²" if self.problem.control is ControlMode.TORQUE else "rad²/s⁴"
        lines = [f"| T [s] | T / T* | J [{unit}] | status | optimality | convex solves | verified |",
                 "|---|---|---|---|---|---|---|"]
        for p in self.points:
            j = "—" if math.isnan(p.objective) else f"{p.objective:.8g}"
            lines.append(f"| {p.T:.6g} | {p.T / self.t_min:.4f} | {j} | {p.status.value} | {p.optimality} | "
                         f"{p.iterations} | {'yes' if p.verified else 'no'} |")
        return "\n".join(lines)


#: the most horizons a front takes (each is a solve; a front of 1e8 points ran for ever)
MAX_POINTS = 10_000


def _horizons(t_min: float, t_max: float, points: int) -> list[float]:
    if points == 1:
        return [t_min]
    return [float(t_min * (t_max / t_min) ** (i / (points - 1))) for i in range(points)]


def pareto_front(problem: Problem, *, points: int = 10, T_max: float | None = None, starts: int | None = 1,
                 jobs: int | None = None, verify_continuous: bool = True) -> ParetoFront:
    """The front of an energy problem with its limits (see the module docstring).

    ``T_max`` [s] defaults to the problem's T when that exceeds T*, else 3 T*. ``starts`` as in
    :func:`~scp_arm.solve.solve` for each torque point (1: continuation from the previous point).
    Raises :class:`~scp_arm.errors.InvalidParameterError` when the problem has no finite minimum
    time (no acceleration or torque limit), when T* cannot be found, or when T_max ≤ T*.
    """
    from ..solve import solve

    if problem.objective is not Objective.ENERGY:
        raise InvalidParameterError("problem", problem.name, "the front needs the energy objective")
    if isinstance(points, bool) or not isinstance(points, int) or not 1 <= points <= MAX_POINTS:
        raise InvalidParameterError("--points", points, f"must be an integer in [1, {MAX_POINTS}] (one solve each)")
    c = problem.constraints
    limit = c.amax if problem.control is ControlMode.ACCEL else c.tau_max
    if limit is None and c.vmax is None:
        flag = "--amax" if problem.control is ControlMode.ACCEL else "--tau-max"
        raise InvalidParameterError(flag, None, "the front needs a limit (without one the move can be made "
                                    "arbitrarily fast: no minimum time)")
    time_result = solve(problem.replace(objective=Objective.TIME), jobs=jobs, verify_continuous=verify_continuous)
    if time_result.status is not Status.OPTIMAL:
        raise InvalidParameterError("problem", problem.name,
                                    f"no minimum time: the time-optimal solve ended {time_result.status.value} "
                                    f"({time_result.message})")
    t_min = float(time_result.T)
    t_max = T_max if T_max is not None else (problem.T if problem.T > t_min else 3.0 * t_min)
    if not (isinstance(t_max, (int, float)) and math.isfinite(t_max)) or t_max <= t_min:
        raise InvalidParameterError("--T-max", t_max, f"must be a finite horizon above the minimum time {t_min:.6g} s")
    results: list[Result] = []
    torque = problem.control is ControlMode.TORQUE
    guess: tuple[np.ndarray, np.ndarray] | None = (time_result.x, time_result.u) if torque else None
    for T in _horizons(t_min, float(t_max), points):
        r = solve(problem.replace(T=T), starts=starts, jobs=jobs, guess=guess if torque and starts == 1 else None,
                  verify_continuous=verify_continuous)
        results.append(r)
        if torque and r.status is Status.OPTIMAL:
            guess = (r.x, r.u)
    pts = tuple(ParetoPoint(r.T, float(r.objective) if r.status is Status.OPTIMAL else math.nan, r.status,
                            r.optimality, r.iterations, bool(r.verification is not None and r.verification.passed))
                for r in results)
    cert = time_result.certificate
    return ParetoFront(problem, t_min, bool(cert is not None and cert.globally_optimal), time_result, pts,
                       tuple(results))
