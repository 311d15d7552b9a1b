"""Figures from results. Functions take results and return ``matplotlib.figure.Figure``;
nothing here touches pyplot's global state, and the solvers never import this module."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ._io import atomic_write
from .problem import ControlMode, Problem
from .result import Result

__all__ = ["plot_convergence", "plot_trajectory", "save_figure"]

_JOINT_COLOURS = ("tab:blue", "tab:orange")


def plot_trajectory(result: Result, problem: Problem | None = None, *, title: str | None = None) -> Figure:
    """θ, θ̇ and the control (ZOH steps) against t — the layout of the report's Figures 1.2–1.4.

    With ``problem`` the constraint limits (θ2 bounds, |θ̈| or |τ| limits) are drawn dashed.
    """
    fig = Figure(figsize=(7.0, 7.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    t, x, u = result.t, result.x, result.u
    ctrl_name, ctrl_unit = (("θ̈", "rad/s²") if result.control == ControlMode.ACCEL.value else ("τ", "N·m"))
    for i, colour in enumerate(_JOINT_COLOURS):
        axes[0].plot(t, x[:, i], color=colour, label=f"θ{i + 1}")
        axes[1].plot(t, x[:, 2 + i], color=colour, label=f"θ̇{i + 1}")
        axes[2].step(t, np.append(u[:, i], u[-1, i]), where="post", color=colour,
                     label=f"{ctrl_name}{i + 1}")
    if problem is not None:
        c = problem.constraints
        if c.theta2_bounds is not None:
            for b in c.theta2_bounds:
                axes[0].axhline(b, color=_JOINT_COLOURS[1], ls="--", lw=0.8)
        limit = c.amax if result.control == ControlMode.ACCEL.value else c.tau_max
        if limit is not None:
            for i, lim in enumerate(limit):
                for sgn in (-1, 1):
                    axes[2].axhline(sgn * lim, color=_JOINT_COLOURS[i], ls="--", lw=0.8)
    axes[0].set_ylabel("θ [rad]")
    axes[1].set_ylabel("θ̇ [rad/s]")
    axes[2].set_ylabel(f"{ctrl_name} [{ctrl_unit}]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    obj = "T" if result.problem == "time" else "J"
    fig.suptitle(title or f"{result.problem}: {obj} = {result.objective:.6g}, N = {result.N}, "
                 f"status {result.status.value}")
    return fig


def plot_convergence(result: Result, *, title: str | None = None) -> Figure:
    """SCP progress per convex solve: cost, dynamics defect and trust radius (log scales)."""
    fig = Figure(figsize=(7.0, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    hist = result.history
    it = np.array([h.iteration for h in hist])
    cost = np.array([h.cost for h in hist])
    defect = np.array([max(h.defect, 1e-17) for h in hist])
    radius = np.array([h.trust_radius for h in hist])
    acc = np.array([h.accepted for h in hist], dtype=bool)
    axes[0].plot(it, cost, "o-", ms=3)
    axes[0].plot(it[~acc], cost[~acc], "x", color="tab:red", label="rejected step")
    axes[0].set_ylabel("J" if result.problem != "time" else "T [s]")
    axes[1].semilogy(it, defect, "o-", ms=3, color="tab:purple")
    axes[1].axhline(1e-8, color="k", ls="--", lw=0.8, label="tolerance 1e-8")
    axes[1].set_ylabel("max |F(x_k,u_k) − x_{k+1}|")
    axes[2].semilogy(it, radius, "o-", ms=3, color="tab:green")
    axes[2].set_ylabel("trust radius (scaled)")
    axes[2].set_xlabel("SCP iteration")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    if (~acc).any():
        axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    fig.suptitle(title or f"{result.problem}: SCP convergence ({result.iterations} convex solves, "
                 f"{result.status.value})")
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 110) -> Path:
    """Write a figure atomically (temporary file in the same folder, then rename)."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt), suffix=f".{fmt}")
