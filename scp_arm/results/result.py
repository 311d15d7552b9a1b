"""The one result type every solve returns, with typed parts (certificate, branches, local optima).

JSON (``Result.to_dict``): ``schema_version, problem`` (the preset's name), ``problem_definition``
(arm, control, objective, boundary conditions, constraints, N, T, substeps), ``status, message,
objective, T, N, control, solver,
iterations, solve_time_s, t, x, u, verification, history`` and, where they apply, ``method,
optimality, initial_guess, timings_s, nonconvex_parts, certificate, starts, branches,
infeasibility``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..model.arm import Array
from ..problem.definition import ControlMode, Problem
from ..status import IterationRecord, Status

__all__ = ["DEFECT_TOL", "KKT_TOL", "SCHEMA_VERSION", "VIOLATION_TOL", "Branch", "Certificate", "Infeasibility",
           "IterationRecord", "LocalOptimum", "Result", "StartRecord", "Status", "Verification", "jsonable",
           "optimality_tag", "start_record"]

#: an ``optimal`` result has a discrete dynamics defect at most this [state units]
DEFECT_TOL = 1e-8
#: an ``optimal`` result violates no constraint at the nodes by more than this
VIOLATION_TOL = 1e-8
#: an ``optimal`` joint-space result has a scaled first-order (KKT) residual at most this
KKT_TOL = 1e-5
#: the version of the JSON layout of :meth:`Result.to_dict` (raised when a key changes meaning)
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Verification:
    """Checks of a returned trajectory, computed from the model, not from the solver.

    Gated (must hold for ``optimal``):
      max_dynamics_defect — max_k ‖F(x_k, u_k) − x_{k+1}‖∞ with F the transcription's step;
      max_constraint_violation — largest violation of any constraint (boundary
        conditions and path constraints) at the nodes;
      kkt_residual — the first-order optimality residual of the transcribed problem at (x, u),
        multipliers recomputed by least squares, not taken from the solver (``kkt`` has its
        parts: stationarity, sign, complementarity, gap; see :mod:`scp_arm.scp.kkt`); for the
        convex QP a certificate of global optimality to the tolerance. NaN (not gated) for
        pose problems, whose joint problems carry their own.
    Reported (continuous time: the closed-form flow of θ̈ = u under acceleration control,
    RK4 with step doubling to 1e-10 relative under torque control, see :mod:`scp_arm.results.verify`):
      max_flow_defect — max_k ‖φ_h(x_k; u_k) − x_{k+1}‖∞, the exact flow from each node;
      max_refined_violation — path-constraint violation on ``refine`` points per interval
        of the flow from each node;
      open_loop_drift — max over nodes of ‖x(t_k) − x_k‖∞ for one simulation from x0
        under the ZOH controls; open_loop_final_error — the same at t = T.
    ``violations`` lists the node violation per constraint name.
    """

    max_dynamics_defect: float
    max_constraint_violation: float
    max_flow_defect: float = math.nan
    max_refined_violation: float = math.nan
    open_loop_drift: float = math.nan
    open_loop_final_error: float = math.nan
    violations: dict[str, float] = field(default_factory=dict)
    refine: int = 0
    time_s: float = 0.0
    kkt_residual: float = math.nan
    kkt: dict[str, float] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return self.max_dynamics_defect <= DEFECT_TOL and self.max_constraint_violation <= VIOLATION_TOL

    @property
    def first_order(self) -> bool:
        """The KKT gate: passed, or not computed (NaN)."""
        return math.isnan(self.kkt_residual) or self.kkt_residual <= KKT_TOL

    @property
    def passed(self) -> bool:
        return self.feasible and self.first_order


@dataclass(frozen=True)
class Certificate:
    """A lower bound on the optimal final time and the gap of the returned T to it [s]."""

    lower_bound_s: float | None  # None: no bound is claimed
    gap_s: float | None
    justification: str
    globally_optimal: bool


@dataclass(frozen=True)
class EnergyBound:
    """A lower bound on the optimal energy J of the problem (mechanics alone, no solve) and the ratio
    of the returned J to it: the answer is within that factor of the global optimum."""

    lower_bound: float
    ratio: float  # J / lower bound (≥ 1 for any feasible motion)
    justification: str


@dataclass(frozen=True)
class StartRecord:
    """One local solve of a multistart: the guess it started from and where it ended."""

    guess: str
    status: Status
    objective: float | None  # None unless optimal
    iterations: int  # convex solves (stage "scp") or Newton iterations of the screen (stage "screen")
    N: int = 0  # the grid it was solved on (the screen's: its spline intervals)
    stage: str = "scp"  # "screen": a screened start, objective the surrogate cost (see scp_arm.search.screen);
    # "resolve": a search's candidate solved again on the resolved problem from its explored answer


@dataclass(frozen=True)
class LocalOptimum:
    """One distinct local optimum found by a search, and the starts that reached it."""

    objective: float
    path_class: str
    starts: tuple[str, ...]
    iterations: int  # convex solves of those starts
    status: Status
    resolved: bool = True  # False: found by a search's exploration at a looser flow_tol, not resolved; its
    # objective is of that accuracy


@dataclass(frozen=True)
class Branch:
    """One IK combination (start configuration × goal configuration) of a pose problem."""

    start_branch: str
    goal_branch: str
    theta0: tuple[float, float]
    thetaf: tuple[float, float]
    goal_yaw: float
    status: Status
    objective: float | None = None
    starts: tuple[StartRecord, ...] = ()
    path_class: str = "n/a"
    reason: str = ""  # why it is not optimal
    optimality: str = ""  # what its optimum is: "global (...)" or "local (...)"

    @property
    def start_count(self) -> int:
        """The distinct initial guesses of this combination (each screened on every grid), as
        :attr:`Result.start_count` counts them."""
        return _start_count(self.starts)

    @property
    def solved_count(self) -> int:
        """Its SCP runs (the screen's records left out)."""
        return sum(s.stage != "screen" for s in self.starts)


@dataclass(frozen=True)
class Infeasibility:
    """Why a pose admits no joint configuration: the reason in words and its numbers."""

    end: str  # "start" or "goal"
    pose: tuple[float, float, float | None]
    reason: str
    distance_m: float | None = None  # outside the workspace by this much
    reachable_yaws: tuple[float, ...] = ()
    branches: tuple[tuple[float, float], ...] = ()  # the IK configurations at the position
    mismatch_rad: float | None = None  # |requested yaw − nearest reachable yaw|


def frozen_array(value: Any) -> Array:
    """A read-only float copy of ``value`` whose writeable flag cannot be set again (a view of a
    read-only base)."""
    base = np.array(value, dtype=float, copy=True)
    base.flags.writeable = False
    view = base.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True)
class Result:
    """Outcome of a solve.

    t ``(N+1,)`` [s], x ``(N+1, 4)`` [rad, rad/s], u ``(N, 2)`` (θ̈ [rad/s²] or τ [N·m]),
    objective (J or T), T [s], ``iterations`` convex solves, ``solve_time_s`` wall time
    of build + solve (imports and verification excluded). ``status`` is OPTIMAL only when the
    verification passed; INFEASIBLE only with a proof (``infeasibility``); MAX_ITERATIONS or
    SOLVER_ERROR with the reason in ``message``.
    """

    problem: Problem
    status: Status
    message: str
    t: Array
    x: Array
    u: Array
    objective: float
    T: float
    N: int
    solver: str
    iterations: int
    solve_time_s: float
    verification: Verification | None = None
    history: tuple[IterationRecord, ...] = ()
    method: str = ""
    optimality: str = ""  # "global (...)" or "local (...)" for optimal results
    initial_guess: str = ""
    timings: Mapping[str, float] = field(default_factory=dict)  # [s] per phase, and counts
    nonconvex_parts: tuple[str, ...] = ()
    certificate: Certificate | None = None  # free final time only
    energy_bound: EnergyBound | None = None  # damped rest-to-rest torque moves (scp_arm.problem.bounds)
    starts: tuple[StartRecord, ...] = ()  # the screened starts and local solves behind this result (multistart)
    local_optima: tuple[LocalOptimum, ...] = ()  # the distinct optima a search found, best first
    branches: tuple[Branch, ...] = ()  # pose problems: one per IK combination
    infeasibility: tuple[Infeasibility, ...] = ()  # the proof when status is INFEASIBLE

    def __post_init__(self) -> None:
        # the trajectory is the result's own, read-only: a caller cannot change what the status,
        # the objective and the verification were computed from (copies on the way in, views of a
        # read-only base, so that the flag cannot be set back)
        for name in ("t", "x", "u"):
            object.__setattr__(self, name, frozen_array(getattr(self, name)))

    @property
    def name(self) -> str:
        """The problem solved: its preset's name, with the control or objective its flags changed
        ("accel (torque control)")."""
        from ..problem.presets import title

        return title(self.problem)

    @property
    def local_solves(self) -> tuple[StartRecord, ...]:
        """The SCP runs among ``starts`` (the screen's records left out)."""
        return tuple(s for s in self.starts if s.stage == "scp")

    @property
    def start_count(self) -> int:
        """The distinct initial guesses behind this result (each screened on every grid)."""
        return _start_count(self.starts)

    def __repr__(self) -> str:
        what = f"T = {self.T:.6g} s" if self.problem.free_time else f"J = {self.objective:.6g}"
        return (f"Result({self.name}: {self.status.value}, {what}, N = {self.N}, {self.iterations} convex solves, "
                f"{self.optimality or self.message[:60]!r})")

    def sample(self, t: Any) -> Array:
        """The states at times ``t`` [s] (within [0, T]): ``(4,)`` for a scalar, ``(M, 4)`` for
        ``(M,)`` — the exact flow of the model from the node before each time under that interval's
        held control (closed form under acceleration control, an accurate ODE solve, DOP853 rtol
        1e-11, under torque control), not an interpolation of the nodes; at a node time the node
        itself (``sample(r.t) == r.x``)."""
        return self.interpolant()(t)

    def sample_controls(self, t: Any) -> Array:
        """The held controls at times ``t`` [s]: ``u_k`` on [t_k, t_{k+1}) (u_{N−1} at T); ``(2,)`` for
        a scalar, ``(M, 2)`` for ``(M,)`` (θ̈ [rad/s²] or τ [N·m])."""
        from .flow_interpolant import interval_of, times

        ts = times(t, self.T)
        k, _, _ = interval_of(ts, np.linspace(0.0, self.T, self.N + 1))
        out = np.asarray(self.u, dtype=float)[k]
        return out[0] if np.ndim(t) == 0 else out

    def interpolant(self) -> Any:
        """A callable ``x(t)`` as :meth:`sample`, with the flow of every interval computed once
        (dense output), for repeated use in a controller or a simulation."""
        from .flow_interpolant import interpolant

        if not (np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.u))):
            raise InvalidParameterError("result", self.status.value, "has no trajectory to sample")
        return interpolant(self.problem, self.x, self.u, self.T)

    def tracking(self, Q: Any = None, R: Any = None, Qf: Any = None) -> Any:
        """The time-varying LQR that makes the arm follow this motion
        (:class:`~scp_arm.results.tracking.TrackingController`: gains ``K`` ``(N, 2, 4)``, the control
        u_k − K_k (x − x_k) held over interval k), from the transcription's exact Jacobians on this
        result's grid. ``Q`` ``(4, 4)`` [1/rad², 1/(rad/s)²], ``R`` ``(2, 2)`` [1/(N·m)²] or
        [1/(rad/s²)²], ``Qf`` ``(4, 4)``: matrices, diagonals or scalars; None: Bryson's rule
        (:func:`~scp_arm.results.tracking.default_weights`). Only for an optimal joint-space
        result; raises :class:`~scp_arm.errors.InvalidParameterError` otherwise or for bad weights.
        Run it with :func:`scp_arm.simulate`."""
        from .tracking import tvlqr

        if self.status is not Status.OPTIMAL:
            raise InvalidParameterError("result", self.status.value, "must be optimal to be tracked (a motion "
                                        "that is not a verified optimum is not worth following)")
        if not self.problem.joint_space:
            raise InvalidParameterError("result", self.problem.name, "must be a joint-space problem's (a pose "
                                        "problem's answer: track the result of its best branch)")
        return tvlqr(self.problem, self.x, self.u, self.T, Q, R, Qf)

    def export(self, rate_hz: float, *, gains: bool = False, Q: Any = None, R: Any = None, Qf: Any = None) -> Any:
        """The motion at a controller's rate ``rate_hz`` [Hz] and at every node: t, q, q̇, q̈, τ on the exact
        flow, with the feedback gains K(t) when ``gains`` (:func:`~scp_arm.results.export.export_trajectory`;
        ``.csv()``, ``.to_dict()``, ``.joint_trajectory()``). Only for an optimal joint-space result."""
        from .export import export_trajectory

        return export_trajectory(self, rate_hz, gains=gains, Q=Q, R=R, Qf=Qf)

    def summary(self) -> str:
        """One line: status, objective, grid, effort, the verification's figures, the certificate."""
        if self.status is Status.INFEASIBLE and not np.all(np.isfinite(self.x)):
            return f"{self.name}: infeasible  N = {self.N}  ({self.solver}, {1e3 * self.solve_time_s:.1f} ms)"
        v = self.verification
        head = ([f"T = {self.T:.10g} s"] if self.problem.free_time
                else [f"J = {self.objective:.10g}", f"T = {self.T:.9g} s"])
        status = self.status.value
        if self.status is Status.OPTIMAL and self.optimality:
            status += f" ({optimality_tag(self.optimality)})"
        parts = [f"{self.name}: {status}", *head, f"N = {self.N}"]
        p = self.problem
        if isinstance(p.substeps, tuple):
            parts.append(f"substeps {min(p.substeps)}–{max(p.substeps)} ({sum(p.substeps)} in all)")
        elif p.substeps > 1 and p.control is ControlMode.TORQUE:
            parts.append(f"substeps {p.substeps}")
        if p.control is ControlMode.TORQUE and p.flow_tol is None:
            parts.append("raw grid")
        parts += [f"iterations {self.iterations}", f"solve {1e3 * self.solve_time_s:.1f} ms"]
        if v is not None:
            parts += [f"defect {v.max_dynamics_defect:.2e}", f"violation {v.max_constraint_violation:.2e}"]
            if not math.isnan(v.max_refined_violation):  # the path constraints between the nodes, on the exact flow
                parts[-1] += f" (between nodes {v.max_refined_violation:.2e})"
            if not math.isnan(v.kkt_residual):
                parts.append(f"kkt {v.kkt_residual:.1e}")
            if not math.isnan(v.max_flow_defect):
                parts += [f"flow defect {v.max_flow_defect:.2e}", f"open-loop drift {v.open_loop_drift:.2e}"]
        cert = self.certificate
        if cert is not None:
            if cert.lower_bound_s is None:
                parts.append("no lower bound")
            else:
                parts.append(f"lower bound {cert.lower_bound_s:.10g} s, gap {cert.gap_s:.2e} s"
                             + (" (globally optimal)" if cert.globally_optimal else ""))
        eb = self.energy_bound
        if eb is not None:
            parts.append(f"energy bound J >= {eb.lower_bound:.6g} (J/bound {eb.ratio:.3g})")
        return "  ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (NaN becomes null); see the module docstring for the keys."""
        d: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION, "problem": self.problem.name,
            "problem_definition": self.problem.to_dict(), "status": self.status, "message": self.message,
            "objective": self.objective, "T": self.T, "N": self.N, "control": self.problem.control,
            "solver": self.solver, "iterations": self.iterations, "solve_time_s": self.solve_time_s,
            "t": self.t, "x": self.x, "u": self.u,
            "verification": asdict(self.verification) if self.verification is not None else None,
            "history": [asdict(h) for h in self.history],
            "method": self.method, "optimality": self.optimality, "timings_s": dict(self.timings),
            "nonconvex_parts": list(self.nonconvex_parts),
        }
        if self.initial_guess:
            d["initial_guess"] = self.initial_guess
        if self.certificate is not None:
            d["certificate"] = asdict(self.certificate)
        if self.energy_bound is not None:
            d["energy_bound"] = asdict(self.energy_bound)
        if self.starts:
            d["starts"] = [asdict(s) for s in self.starts]
        if self.local_optima:
            d["local_optima"] = [asdict(o) for o in self.local_optima]
        if self.branches or not self.problem.joint_space:
            d["branches"] = [asdict(b) for b in self.branches]
        if self.infeasibility:
            inf = [asdict(i) for i in self.infeasibility]
            d["infeasibility"] = inf[0] if len(inf) == 1 else inf
        return jsonable(d)

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)


def start_record(name: str, r: Result, stage: str = "scp") -> StartRecord:
    """The record of one local solve from the guess ``name`` that ended in ``r`` (``stage`` "scp",
    or "resolve": a search's candidate solved again to the problem's own accuracy)."""
    return StartRecord(name, r.status, r.objective if r.status is Status.OPTIMAL else None, r.iterations, r.N,
                       stage=stage)


def jsonable(obj: Any) -> Any:
    """``obj`` with arrays, tuples, enums and numpy scalars made JSON types; NaN/inf → None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _start_count(starts: tuple[StartRecord, ...]) -> int:
    """Distinct initial guesses: the screened ones when there was a screen, else the runs."""
    return len({s.guess for s in starts if s.stage == "screen"}) or len(starts)


def optimality_tag(optimality: str) -> str:
    """The summary line's short form of ``Result.optimality``: "local (best of 121 starts)" →
    "local: best of 121 starts", "global (certified: …)" → "global: certified", "global (convex QP)"
    → "global: convex QP"."""
    kind, _, detail = optimality.partition(" (")
    detail = detail[:-1] if detail.endswith(")") else detail
    for stop in (":", ",", ";"):
        detail = detail.split(stop, 1)[0]
    return f"{kind}: {detail.strip()}" if detail else kind
