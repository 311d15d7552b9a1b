"""The time–energy trade-off of one move: minimum energy J(T) from the minimum time T* to T_max.

T* is the optimum of the same problem with the time objective (certified global where the
relaxation certifies it, see :mod:`scp_arm.methods.time_optimal`). The front is J at ``points``
horizons spaced geometrically from T* to T_max (the energy falls roughly like T⁻³ for a double
integrator, so the interesting part is near T*). Under acceleration control every point is one
convex QP (global). Under torque control the problem is not convex and the front is the lowest
local optimum found: the global search at the anchor horizon (T_max, by default the problem's own
T — so J there is ``solve(problem)``'s), then towards T* at each horizon the lower of continuation
(a local solve warm-started from its neighbour's answer: the same nodes, the same controls) and
the search (continuation alone loses the motion: at N = 50, |τ| ≤ 30 N·m, T = 0.94 s it stays
at J = 278.7 where the search finds 253.4); each point says which it is. ``starts=1``
makes every point one local solve by continuation from T* upwards. A horizon below T* is
infeasible, which is why the front starts there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from ..errors import InvalidParameterError, is_integer
from ..problem.definition import ControlMode, Objective, Problem
from ..progress import progress_bar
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


def _accel_front(problem: Problem, horizons: Sequence[float], verify_continuous: bool, bar: Any) -> list[Result]:
    """The acceleration front: ``solve`` at each horizon — convex ones through
    :func:`~scp_arm.solve.solve_convex_many` (one canonical QP for the whole front, updated in place)."""
    from ..solve import convex_batch, solve, solve_convex_many

    problems = [problem.replace(T=T) for T in horizons]
    if convex_batch(problem) is None:
        out = []
        for p in problems:
            out.append(solve(p, verify_continuous=verify_continuous))
            bar.update(1)
        return out
    out = solve_convex_many(problems, verify_continuous=verify_continuous)
    bar.update(len(out))
    return out


def _horizons(t_min: float, t_max: float, points: int) -> list[float]:
    """``points`` horizons from T* to T_max [s], geometric, the ends exact."""
    if points == 1:
        return [t_min]
    inner = [float(t_min * (t_max / t_min) ** (i / (points - 1))) for i in range(1, points - 1)]
    return [t_min, *inner, t_max]


def _torque_front(problem: Problem, horizons: list[float], time_result: Result, starts: int | None,
                  jobs: int | None, verify_continuous: bool, bar: Any) -> list[Result]:
    """The torque points (module docstring), in the order of ``horizons``."""
    from ..solve import solve

    def search(T: float) -> Result:
        r = solve(problem.replace(T=T), starts=starts, jobs=jobs, verify_continuous=verify_continuous)
        return replace(r, optimality=r.optimality and f"{r.optimality}, search at this T")

    def continued(T: float, prev: Result, T_prev: float) -> Result:
        r = solve(problem.replace(T=T), starts=1, jobs=jobs, guess=(prev.x, prev.u),
                  verify_continuous=verify_continuous)
        return replace(r, optimality=r.optimality and f"local (continuation from T = {T_prev:.6g} s)")

    out: dict[int, Result] = {}
    if starts == 1:  # one local solve per point, from the minimum-time motion upwards
        prev, t_prev = time_result, horizons[0]
        for i, T in enumerate(horizons):
            out[i] = continued(T, prev, t_prev)
            bar.update(1)
            if out[i].status is Status.OPTIMAL:
                prev, t_prev = out[i], T
        return [out[i] for i in range(len(horizons))]
    anchor = len(horizons) - 1  # T_max: the problem's own T by default
    out[anchor] = search(horizons[anchor])
    bar.update(1)
    prev, t_prev = out[anchor], horizons[anchor]
    for i in range(anchor - 1, -1, -1):  # towards T*: continuation and the search, the lower kept
        T = horizons[i]
        found = [search(T)]
        if prev.status is Status.OPTIMAL:
            found.insert(0, continued(T, prev, t_prev))
        optimal = [r for r in found if r.status is Status.OPTIMAL]
        out[i] = min(optimal, key=lambda r: r.objective) if optimal else found[-1]
        bar.update(1)
        if out[i].status is Status.OPTIMAL:
            prev, t_prev = out[i], T
    return [out[i] for i in range(len(horizons))]


def pareto_front(problem: Problem, *, points: int = 10, T_max: float | None = None, starts: int | None = None,
                 jobs: int | None = None, verify_continuous: bool = True,
                 progress: bool | None = False) -> ParetoFront:
    """The front of an energy problem with its limits (see the module docstring).

    ``T_max`` [s] defaults to the problem's T when that exceeds T*, else 3 T*. ``starts``: None
    (torque: the search at the anchor and where continuation loses the motion), 1 (every torque
    point one local solve, continuation from T* upwards) or K starts per search. ``progress``: a bar
    over the points on stderr (None: when stderr is a terminal).
    Raises :class:`~scp_arm.errors.InvalidParameterError` when the problem has no finite minimum
    time (no acceleration or torque limit), when T* cannot be found, or when T_max ≤ T*.
    """
    from ..solve import solve

    if problem.objective is not Objective.ENERGY:
        raise InvalidParameterError("problem", problem.name, "the front needs the energy objective")
    if not is_integer(points) or not 1 <= points <= MAX_POINTS:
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
    horizons = _horizons(t_min, float(t_max), points)
    bar = progress_bar(points, "pareto", "point", enabled=progress)
    try:
        if problem.control is ControlMode.TORQUE:
            results = _torque_front(problem, horizons, time_result, starts, jobs, verify_continuous, bar)
        else:
            results = _accel_front(problem, horizons, verify_continuous, bar)
    finally:
        bar.close()
    pts = tuple(ParetoPoint(r.T, float(r.objective) if r.status is Status.OPTIMAL else math.nan, r.status,
                            r.optimality, r.iterations, bool(r.verification is not None and r.verification.passed))
                for r in results)
    cert = time_result.certificate
    return ParetoFront(problem, t_min, bool(cert is not None and cert.globally_optimal), time_result, pts,
                       tuple(results))
