"""The convexity figures, drawn from a problem by the same functions for the report and for
``analysis/convexity_figures.py``: the feasible (θ1, θ2) region with its nonconvexity
certificate, and the end-effector pose analysis that proves the ee-pose problem infeasible."""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib.figure import Figure

from ..model.arm import Array
from ..problem.definition import JointBC, PoseBC, Problem
from .convexity_verdicts import ground_certificate
from .plotting import save_figure
from .workspace_plots import plot_feasible_region, plot_pose_analysis

__all__ = ["FEASIBLE_REGION", "POSE_ANALYSIS", "feasible_region_figure", "pose_analysis_figure",
           "write_convexity_figures"]

FEASIBLE_REGION = "fig_feasible_region.png"
POSE_ANALYSIS = "fig_pose_analysis.png"


def feasible_region_figure(problem: Problem, path: Array | None = None) -> Figure:
    """The (θ1, θ2) region the ground and θ2 constraints of ``problem`` allow, the certificate
    (two feasible points, an infeasible midpoint) and optionally a path ``(K, ≥2)``."""
    c = problem.constraints
    cert = ground_certificate(problem.arm, c.theta2_bounds, c.ground_margin)
    return plot_feasible_region(problem.arm, c.theta2_bounds, cert, path, margin=c.ground_margin)


def _pose(problem: Problem, bc: JointBC | PoseBC) -> tuple[float, float, float | None]:
    if isinstance(bc, PoseBC):
        return bc.x, bc.y, bc.yaw
    x, y, yaw = problem.arm.fk(bc.theta)
    return float(x), float(y), float(yaw)


def pose_analysis_figure(problem: Problem) -> Figure:
    """Workspace, ground, the IK branches of the goal position with their yaws, the requested yaw and
    the gap to it (zoomed inset), the start."""
    return plot_pose_analysis(problem.arm, _pose(problem, problem.start), _pose(problem, problem.goal),
                              ground=problem.constraints.ground_height)


def write_convexity_figures(out: str | os.PathLike[str], region: Problem, pose: Problem,
                            path: Array | None = None) -> list[Path]:
    """Both figures into the folder ``out`` (created); returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return [save_figure(feasible_region_figure(region, path), out / FEASIBLE_REGION),
            save_figure(pose_analysis_figure(pose), out / POSE_ANALYSIS)]
