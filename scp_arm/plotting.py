"""Figures from results. Functions take results and return ``matplotlib.figure.Figure``;
nothing here touches pyplot's global state, and the solvers never import this module. Every
``plot_*`` takes ``ax=``: an Axes to draw into (the three-panel ``plot_trajectory`` and
``plot_convergence`` a sequence of three), and then returns that Axes' Figure."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ._io import atomic_write
from .model import Arm, Array
from .problem import ControlMode, Problem
from .result import Result

__all__ = ["plot_convergence", "plot_feasible_region", "plot_pareto", "plot_pose_analysis", "plot_snapshots",
           "plot_sweep", "plot_trajectory", "save_animation", "save_figure"]

_JOINT_COLOURS = ("tab:blue", "tab:orange")


def _panel(ax: Any, size: tuple[float, float]) -> tuple[Figure, Any]:
    """The given Axes and its Figure, or a new Figure of ``size`` [in] with one Axes."""
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.add_subplot()


def _panels(ax: Any, n: int, size: tuple[float, float]) -> tuple[Figure, Any]:
    """``n`` stacked Axes: the given ones (a sequence of ``n``, e.g. from ``fig.subplots(n, 1)``), or
    a new Figure of ``size`` [in] with ``n`` Axes sharing x."""
    if ax is not None:
        axes = list(ax)
        if len(axes) != n:
            from .errors import InvalidParameterError

            raise InvalidParameterError("ax", f"{len(axes)} Axes", f"must be {n} Axes (stacked panels)")
        return axes[0].figure, axes
    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(n, 1, sharex=True)


def plot_trajectory(result: Result, problem: Problem | None = None, *, title: str | None = None,
                    ax: Any = None) -> Figure:
    """θ, θ̇ and the control (ZOH steps) against t.

    With ``problem`` the constraint limits (θ2 bounds, |θ̈| or |τ| limits) are drawn dashed.
    """
    fig, axes = _panels(ax, 3, (7.0, 7.5))
    t, x, u = result.t, result.x, result.u
    ctrl_name, ctrl_unit = (("θ̈", "rad/s²") if result.problem.control is ControlMode.ACCEL else ("τ", "N·m"))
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
        limit = c.amax if result.problem.control is ControlMode.ACCEL else c.tau_max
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
    obj = "T" if result.problem.free_time else "J"
    fig.suptitle(title or f"{result.name}: {obj} = {result.objective:.6g}, N = {result.N}, "
                 f"status {result.status.value}")
    return fig


def plot_convergence(result: Result, *, title: str | None = None, ax: Any = None) -> Figure:
    """SCP progress per convex solve: cost, dynamics defect and trust radius (log scales)."""
    fig, axes = _panels(ax, 3, (7.0, 6.5))
    hist = result.history
    it = np.array([h.iteration for h in hist])
    cost = np.array([h.cost for h in hist])
    defect = np.array([max(h.defect, 1e-17) for h in hist])
    radius = np.array([h.trust_radius for h in hist])
    acc = np.array([h.accepted for h in hist], dtype=bool)
    axes[0].plot(it, cost, "o-", ms=3)
    axes[0].plot(it[~acc], cost[~acc], "x", color="tab:red", label="rejected step")
    axes[0].set_ylabel("T [s]" if result.problem.free_time else "J")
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
    fig.suptitle(title or f"{result.name}: SCP convergence ({result.iterations} convex solves, "
                 f"{result.status.value})")
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 110) -> Path:
    """Write a figure atomically (temporary file in the same folder, then rename)."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt), suffix=f".{fmt}")


def plot_feasible_region(arm: Arm, theta2_bounds: tuple[float, float] | None, certificate: dict | None = None,
                         path: Array | None = None, margin: float = 0.0, resolution: int = 361,
                         ax: Any = None) -> Figure:
    """Feasible (θ1, θ2) under the ground and self-collision constraints, sampled on a grid,
    with the nonconvexity certificate (two feasible points, an infeasible midpoint) and a path.
    The figure of the ground certificate in the report."""
    from .convexity import ground_values

    fig, ax = _panel(ax, (7.0, 5.6))
    t1 = np.linspace(-np.pi, np.pi, resolution)
    t2 = np.linspace(-np.pi, np.pi, resolution)
    g1, g2 = np.meshgrid(t1, t2)
    feas = ground_values(arm, np.stack([g1, g2], axis=-1), margin) >= 0.0
    if theta2_bounds is not None:
        feas &= (g2 >= theta2_bounds[0]) & (g2 <= theta2_bounds[1])
    ax.contourf(g1, g2, feas.astype(float), levels=[-0.5, 0.5, 1.5], colors=["#f3d1d1", "#cfe8cf"])
    ax.contour(g1, g2, feas.astype(float), levels=[0.5], colors="k", linewidths=0.8)
    if certificate is not None:
        a, b, m = (np.asarray(certificate[k]) for k in ("a", "b", "midpoint"))
        ax.plot(*np.column_stack([a, b]), "k--", lw=1.0)
        ax.plot(*a, "o", color="tab:green", ms=8, label=f"feasible a, g = {certificate['g_a']:+.3f}")
        ax.plot(*b, "o", color="tab:green", ms=8, mfc="none", mew=2, label=f"feasible b, g = {certificate['g_b']:+.3f}")
        ax.plot(*m, "X", color="tab:red", ms=10, label=f"midpoint, g = {certificate['g_midpoint']:+.3f} < 0")
    if path is not None:
        ax.plot(path[:, 0], path[:, 1], "-", color="tab:blue", lw=2, label="time-optimal path")
        ax.plot(path[0, 0], path[0, 1], "s", color="tab:blue")
        ax.plot(path[-1, 0], path[-1, 1], "*", color="tab:blue", ms=12)
    ax.set_xlabel("θ1 [rad]")
    ax.set_ylabel("θ2 [rad]")
    ax.set_title("feasible region: elbow and end effector y ≥ 0, |θ2| ≤ π − margin (green)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower left")
    return fig


def _draw_arm(ax: Any, arm: Arm, theta: Array, **kw: Any) -> None:
    el = arm.elbow_position(theta)
    ee = arm.ee_position(theta)
    ax.plot([0.0, el[0], ee[0]], [0.0, el[1], ee[1]], "-o", **kw)


def plot_pose_analysis(arm: Arm, start: tuple[float, float, float | None],
                       goal: tuple[float, float, float | None], *, ax: Any = None) -> Figure:
    """Workspace annulus, both IK configurations of the goal position with their yaw, the
    requested yaw, and the start pose."""
    fig, ax = _panel(ax, (6.5, 6.5))
    phi = np.linspace(0.0, 2.0 * np.pi, 400)
    r_out, r_in = arm.l1 + arm.l2, abs(arm.l1 - arm.l2)
    ax.fill(r_out * np.cos(phi), r_out * np.sin(phi), color="#e8eef8", zorder=0)
    ax.fill(r_in * np.cos(phi), r_in * np.sin(phi), color="white", zorder=0)
    ax.plot(r_out * np.cos(phi), r_out * np.sin(phi), color="0.6", lw=0.8)
    ax.plot(r_in * np.cos(phi), r_in * np.sin(phi), color="0.6", lw=0.8)
    ax.axhline(0.0, color="saddlebrown", lw=2)
    ik0 = arm.ik(start[0], start[1])
    for s in ik0.solutions:
        _draw_arm(ax, arm, np.array(s.theta), color="tab:gray", lw=3, label=f"start θ = [{s.theta[0]:.3f}, "
                  f"{s.theta[1]:.3f}], yaw {s.yaw:.3f}")
    ik = arm.ik(goal[0], goal[1])
    colours = ("tab:blue", "tab:orange")
    for s, col in zip(ik.solutions, colours):
        th = np.array(s.theta)
        _draw_arm(ax, arm, th, color=col, lw=2.5, label=f"goal branch θ = [{th[0]:.4f}, {th[1]:.4f}], yaw {s.yaw:.4f}")
        ee = arm.ee_position(th)
        ax.annotate("", xy=(ee[0] + 0.12 * np.cos(s.yaw), ee[1] + 0.12 * np.sin(s.yaw)), xytext=tuple(ee),
                    arrowprops={"arrowstyle": "->", "color": col, "lw": 2})
    if goal[2] is not None:
        ax.annotate("", xy=(goal[0] + 0.15 * np.cos(goal[2]), goal[1] + 0.15 * np.sin(goal[2])),
                    xytext=(goal[0], goal[1]), arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 2, "ls": "--"})
        ax.plot([], [], "--", color="tab:red", label=f"requested yaw {goal[2]:g} rad")
    ax.plot(goal[0], goal[1], "k*", ms=12)
    ax.set_aspect("equal")
    ax.set_xlim(-0.9, 0.9)
    ax.set_ylim(-0.5, 0.9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("end-effector pose analysis")
    return fig


def plot_snapshots(result: Result, arm: Arm, *, frames: int = 12, title: str | None = None,
                   ax: Any = None) -> Figure:
    """A stroboscopic picture of the motion: the arm at evenly spaced nodes, darker with time."""
    fig, ax = _panel(ax, (6.0, 5.0))
    idx = np.linspace(0, result.N, frames).round().astype(int)
    for j, k in enumerate(idx):
        shade = 0.2 + 0.8 * j / max(len(idx) - 1, 1)
        _draw_arm(ax, arm, result.x[k, :2], color=(0.1, 0.3, 0.7, shade), lw=2, ms=4)
    ee = arm.ee_position(result.x[:, :2])
    ax.plot(ee[:, 0], ee[:, 1], ":", color="tab:orange", label="end-effector path")
    ax.axhline(0.0, color="saddlebrown", lw=2)
    ax.set_aspect("equal")
    ax.set_xlim(-0.9, 0.9)
    ax.set_ylim(-0.6, 0.9)
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title(title or f"{result.name}: {frames} snapshots over {result.T:.4g} s")
    return fig


def save_animation(result: Result, arm: Arm, path: str | os.PathLike[str], *, frames: int = 30,
                   dpi: int = 60) -> Path:
    """An animated GIF of the motion (Pillow writer), written atomically."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(4.0, 3.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_aspect("equal")
    ax.set_xlim(-0.9, 0.9)
    ax.set_ylim(-0.6, 0.9)
    ax.axhline(0.0, color="saddlebrown", lw=2)
    (line,) = ax.plot([], [], "-o", color="tab:blue", lw=3)
    (trail,) = ax.plot([], [], ":", color="tab:orange")
    label = ax.text(-0.85, 0.8, "", fontsize=8)
    idx = np.linspace(0, result.N, frames).round().astype(int)
    ee_all = arm.ee_position(result.x[:, :2])

    def draw(j: int) -> tuple[Any, ...]:
        k = idx[j]
        th = result.x[k, :2]
        el, ee = arm.elbow_position(th), arm.ee_position(th)
        line.set_data([0.0, el[0], ee[0]], [0.0, el[1], ee[1]])
        trail.set_data(ee_all[: k + 1, 0], ee_all[: k + 1, 1])
        label.set_text(f"{result.name}  t = {result.t[k]:.3f} s")
        return line, trail, label

    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    return atomic_write(path, lambda tmp: anim.save(tmp, writer=PillowWriter(fps=10), dpi=dpi), suffix=".gif")


def plot_sweep(rows: list[dict[str, Any]], names: list[str], *, title: str | None = None,
               ax: Any = None) -> Figure:
    """The objective of every row of a sweep against the first varied parameter (one line per
    combination of the others); rows that are not optimal are marked ×. ``rows`` as in
    ``results.parquet``, ``names`` the varied parameters (columns ``vary_NAME``)."""
    fig, ax = _panel(ax, (7.0, 4.2))
    first, rest = names[0], names[1:]
    rows = [{**r, **{n: r[f"vary_{n}"] for n in names}} for r in rows]

    def label(v: Any) -> str:
        return ", ".join(f"{x:g}" for x in v) if isinstance(v, (list, tuple)) else f"{v}"

    xs_all = [r[first] for r in rows]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs_all)
    ticks = {label(v): i for i, v in enumerate(dict.fromkeys(label(v) for v in xs_all))}
    series: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        series.setdefault(", ".join(f"{n} = {label(r[n])}" for n in rest), []).append(r)
    for name, group in series.items():
        xs = [r[first] if numeric else ticks[label(r[first])] for r in group]
        ys = [r["objective"] if r["status"] == "optimal" else np.nan for r in group]
        line = ax.plot(xs, ys, "o-", label=name or None)[0]
        bad = [(x, 0.0) for x, r in zip(xs, group) if r["status"] != "optimal"]
        if bad:
            ax.plot([b[0] for b in bad], [np.nanmin(ys) if np.any(np.isfinite(ys)) else 0.0] * len(bad), "x",
                    color=line.get_color(), ms=9, label=f"not optimal{' (' + name + ')' if name else ''}")
    if not numeric:
        ax.set_xticks(list(ticks.values()), list(ticks.keys()), rotation=30, ha="right")
    ax.set_xlabel(first)
    objective = "T [s]" if rows and json.loads(rows[0]["problem"])["objective"] == "time" else "J"
    ax.set_ylabel(objective)
    if any(r["status"] == "optimal" and r["objective"] > 0 for r in rows):
        vals = [r["objective"] for r in rows if r["status"] == "optimal" and r["objective"] > 0]
        if max(vals) / min(vals) > 100:
            ax.set_yscale("log")
    ax.grid(alpha=0.3)
    if len(series) > 1 or any(r["status"] != "optimal" for r in rows):
        ax.legend(fontsize=8)
    ok = sum(r["status"] == "optimal" for r in rows)
    ax.set_title(title or f"sweep: {len(rows)} problems, {ok} optimal")
    return fig


def plot_pareto(front: Any, *, title: str | None = None, ax: Any = None) -> Figure:
    """The time–energy front of a :class:`~scp_arm.pareto.ParetoFront`: J against T, the
    minimum time marked (certified or not)."""
    fig, ax = _panel(ax, (6.4, 4.2))
    T = np.array([p.T for p in front.points])
    J = np.array([p.objective for p in front.points])
    ax.plot(T, J, "o-", color="tab:blue", label="minimum energy J(T)")
    what = "certified minimum time" if front.t_min_certified else "minimum time found (local)"
    ax.axvline(front.t_min, color="tab:red", ls="--", label=f"{what} T* = {front.t_min:.4f} s")
    ax.axvspan(0.0, front.t_min, color="tab:red", alpha=0.08, label="T < T*: infeasible" if front.t_min_certified
               else "T < T*: no solution found")
    ax.set_xlim(0.9 * front.t_min, 1.02 * T.max())
    if np.all(np.isfinite(J)) and np.all(J > 0) and J.max() / J.min() > 20:
        ax.set_yscale("log")
    unit = "N²·m²" if front.problem.control is ControlMode.TORQUE else "rad²/s⁴"
    ax.set_xlabel("T [s]")
    ax.set_ylabel(f"J [{unit}]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title or f"time–energy front: {front.problem.name} ({front.problem.control.value} control)")
    return fig
