"""The one result type every solve returns (SPEC §4 and the JSON contract of §7)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from .model import Array

__all__ = ["DEFECT_TOL", "VIOLATION_TOL", "IterationRecord", "Result", "Status", "Verification"]

#: an ``optimal`` result has a discrete dynamics defect at most this [state units]
DEFECT_TOL = 1e-8
#: an ``optimal`` result violates no constraint at the nodes by more than this
VIOLATION_TOL = 1e-8


class Status(str, Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    MAX_ITERATIONS = "max_iterations"
    SOLVER_ERROR = "solver_error"


@dataclass(frozen=True)
class Verification:
    """Checks of a returned trajectory, computed from the model, not from the solver.

    Gated (must hold for ``optimal``):
      max_dynamics_defect — max_k ‖F(x_k, u_k) − x_{k+1}‖∞ with F the transcription's step;
      max_constraint_violation — largest violation of any constraint (boundary
        conditions and path constraints) at the nodes.
    Reported (continuous time, scipy ``solve_ivp``, rtol 1e-10):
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

    @property
    def passed(self) -> bool:
        return (self.max_dynamics_defect <= DEFECT_TOL and self.max_constraint_violation <= VIOLATION_TOL)


@dataclass(frozen=True)
class IterationRecord:
    """One SCP iteration (SCvx-style engines); empty for single convex solves."""

    iteration: int
    cost: float
    penalty: float
    defect: float
    trust_radius: float
    rho: float
    accepted: bool
    solve_time_s: float


@dataclass(frozen=True)
class Result:
    """Outcome of a solve.

    t ``(N+1,)`` [s], x ``(N+1, 4)`` [rad, rad/s], u ``(N, 2)`` (θ̈ [rad/s²] or τ [N·m]),
    objective (J or T), T [s], ``iterations`` convex solves, ``solve_time_s`` wall time
    of build + solve (imports and verification excluded).
    """

    problem: str
    status: Status
    message: str
    t: Array
    x: Array
    u: Array
    objective: float
    T: float
    N: int
    control: str
    solver: str
    iterations: int
    solve_time_s: float
    verification: Verification | None = None
    history: tuple[IterationRecord, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is Status.OPTIMAL

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with the keys of SPEC §7 (NaN becomes null)."""
        d: dict[str, Any] = {
            "problem": self.problem,
            "status": self.status.value,
            "message": self.message,
            "objective": self.objective,
            "T": self.T,
            "N": self.N,
            "control": self.control,
            "solver": self.solver,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time_s,
            "t": self.t,
            "x": self.x,
            "u": self.u,
            "verification": asdict(self.verification) if self.verification is not None else None,
            "history": [asdict(h) for h in self.history],
        }
        d.update(self.extra)
        return _jsonable(d)

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
