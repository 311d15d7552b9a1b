"""What every solver layer reports in: the status of a solve and one record per SCP iteration.

Kept apart from :mod:`scp_arm.results.result` so that the engine (``scp_arm.scp``), which knows no arm
and no problem, can use them.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

__all__ = ["IterationRecord", "Status"]


class Status(str, Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    MAX_ITERATIONS = "max_iterations"
    SOLVER_ERROR = "solver_error"


@dataclass(frozen=True)
class IterationRecord:
    """One SCP iteration (SCvx-style engines); empty for single convex solves."""

    iteration: int
    cost: float
    penalty: float  # θ, the scaled ℓ1 infeasibility
    defect: float  # max |F(x_k, u_k) − x_{k+1}|
    trust_radius: float
    rho: float  # actual / predicted decrease (NaN on the converged record)
    accepted: bool
    solve_time_s: float
    solves: int = 0  # convex solves so far in this run, this iteration's included (second-order
    # corrections and smaller QPs handed over to the next form are solves without an iteration of their own)
