"""Distinct local optima: the search's optimal runs clustered by objective and path, and the
path class that names each."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..model.arm import Array
from ..problem.units import cost_unit
from ..results.result import LocalOptimum, Result, Status
from .settings import SearchSettings

__all__ = ["clusters", "distinct_optima", "path_description"]


def path_description(x: Array) -> str:
    """The path class of a trajectory ``(N+1, ≥2)``: where the upper arm goes relative to hanging
    (θ1 = −π/2 mod 2π) and upright (π/2 mod 2π), and what the elbow does."""
    th1, th2 = x[:, 0], x[:, 1]
    lo, hi = float(np.min(th1)), float(np.max(th1))
    hanging = [-math.pi / 2 + 2 * math.pi * k for k in range(-3, 4)]
    upright = [h + math.pi for h in hanging]
    parts = []
    if any(lo < h < hi for h in hanging):
        parts.append(f"upper arm swings past hanging (θ1 from {lo:.2f} to {hi:.2f})")
    elif any(lo < u < hi for u in upright):
        parts.append(f"upper arm passes upright (θ1 from {lo:.2f} to {hi:.2f})")
    else:
        parts.append(f"upper arm within θ1 ∈ [{lo:.2f}, {hi:.2f}]")
    if np.min(th2) < -0.1 and np.max(th2) > 0.1:
        parts.append("elbow flips")
    else:
        parts.append("elbow " + ("+" if np.mean(th2) >= 0 else "−"))
    return ", ".join(parts)


def distinct_optima(results: Sequence[tuple[str, Result]], st: SearchSettings) -> list[LocalOptimum]:
    """The distinct optimal results, best first: one entry per (objective, path) cluster, naming
    the starts that reached it and their convex solves."""
    return [LocalOptimum(rep.objective, path_description(rep.x), tuple(names), its, rep.status)
            for rep, names, its in clusters(results, st)]


def clusters(results: Sequence[tuple[str, Result]], st: SearchSettings) -> list[tuple[Result, list[str], int]]:
    """The optimal results clustered by objective (``same_objective``) and path (``same_path``),
    best first: (the cheapest run, the names of its cluster, their convex solves)."""
    groups: list[tuple[Result, list[str], int]] = []
    for name, r in sorted((nr for nr in results if nr[1].status is Status.OPTIMAL), key=lambda nr: nr[1].objective):
        for i, (rep, names, its) in enumerate(groups):
            same_j = abs(r.objective - rep.objective) <= st.same_objective * (cost_unit(rep.problem)
                                                                             + abs(rep.objective))
            if same_j and r.N == rep.N and float(np.max(np.abs(r.x[:, :2] - rep.x[:, :2]))) <= st.same_path:
                groups[i] = (rep, [*names, name], its + r.iterations)
                break
        else:
            groups.append((r, [name], r.iterations))
    return groups
