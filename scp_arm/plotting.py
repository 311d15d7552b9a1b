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

__all__ = [
    "gif_frame_durations",
    "plot_bench",
    "plot_convergence",
    "plot_feasible_region",
    "plot_pareto",
    "plot_pose_analysis",
    "plot_snapshots",
    "plot_sweep",
    "plot_trajectory",
    "save_animation",
    "save_figure",
    "trajectory_panels",
]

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


def _sym(name: str, i: int | None = None) -> str:
    """The mathtext label of a quantity (``theta``, ``dtheta``, ``ddtheta``, ``tau``), joint ``i``."""
    base = {"theta": r"\theta", "dtheta": r"\dot{\theta}", "ddtheta": r"\ddot{\theta}", "tau": r"\tau"}[name]
    return f"${base}_{i}$" if i is not None else f"${base}$"


_UNITS = {"theta": "rad", "dtheta": "rad/s", "ddtheta": r"rad/s$^2$", "tau": r"N$\cdot$m"}


def _attained(values: Array, limit: float) -> bool:
    """Does a trajectory reach its bound (to 1e-6 relative)?"""
    return bool(np.max(np.abs(values), initial=0.0) >= limit * (1.0 - 1e-6))


def _limit_lines(ax: Any, values: Array, limit: tuple[float, float], sym: str, unit: str) -> None:
    """Dashed ±limit_i per joint, each with a legend entry that says whether it is attained."""
    for i, lim in enumerate(limit):
        tag = " (active)" if _attained(values[:, i], lim) else ""
        for sgn in (-1, 1):
            ax.axhline(sgn * lim, color=_JOINT_COLOURS[i], ls="--", lw=0.9,
                       label=f"$|{sym}_{i + 1}| \\leq$ {lim:g} {unit}{tag}" if sgn > 0 else None)


def trajectory_panels(problem: Problem) -> int:
    """How many stacked Axes :func:`plot_trajectory` draws for ``problem``: θ, θ̇ and the control,
    one more when the problem bounds the other control quantity (τ under acceleration control,
    θ̈ under torque control), one more with the ground constraint (the heights)."""
    c = problem.constraints
    other = c.tau_max if problem.control is ControlMode.ACCEL else c.amax
    return 3 + (other is not None) + bool(c.ground)


def plot_trajectory(result: Result, problem: Problem | None = None, *, title: str | None = None,
                    ax: Any = None) -> Figure:
    """θ, θ̇ and the control (ZOH steps) against t, with every limit the problem imposes drawn
    dashed and named in the legend ("active" where the trajectory reaches it): the θ2 bounds,
    |θ̇| ≤ vmax, the control's bound; a panel for the other control quantity when it is bounded
    (τ under acceleration control, θ̈ under torque control) and one for the elbow and end-effector
    heights against the ground when the problem has it. ``problem`` defaults to ``result.problem``;
    ``ax``: a sequence of :func:`trajectory_panels` Axes."""
    problem = problem if problem is not None else result.problem
    c = problem.constraints
    accel = problem.control is ControlMode.ACCEL
    n = trajectory_panels(problem)
    fig, axes = _panels(ax, n, (7.0, 2.5 * n))
    t, x, u = result.t, result.x, result.u
    model = problem.model
    u_ext = np.concatenate([u, u[-1:]], axis=0)  # the held control, drawn to t = T
    ctrl = "ddtheta" if accel else "tau"
    for i, colour in enumerate(_JOINT_COLOURS):
        axes[0].plot(t, x[:, i], color=colour, label=_sym("theta", i + 1))
        axes[1].plot(t, x[:, 2 + i], color=colour, label=_sym("dtheta", i + 1))
        axes[2].step(t, u_ext[:, i], where="post", color=colour, label=_sym(ctrl, i + 1))
    if c.theta2_bounds is not None:
        lo, hi = c.theta2_bounds
        tag = " (active)" if np.min(x[:, 1]) <= lo + 1e-6 or np.max(x[:, 1]) >= hi - 1e-6 else ""
        for b in (lo, hi):
            axes[0].axhline(b, color=_JOINT_COLOURS[1], ls="--", lw=0.9,
                            label=f"$\\theta_2$ bounds $\\pm${hi:.4g} rad{tag}" if b == hi else None)
    if c.vmax is not None:
        _limit_lines(axes[1], x[:, 2:], c.vmax, r"\dot{\theta}", "rad/s")
    own = c.amax if accel else c.tau_max
    if own is not None:
        _limit_lines(axes[2], u, own, r"\ddot{\theta}" if accel else r"\tau", _UNITS[ctrl])
    k = 3
    other = c.tau_max if accel else c.amax
    if other is not None:
        oname = "tau" if accel else "ddtheta"
        values = model.torques(x, u_ext) if accel else model.accelerations(x, u_ext)
        for i, colour in enumerate(_JOINT_COLOURS):
            axes[k].step(t, values[:, i], where="post", color=colour, label=_sym(oname, i + 1) + " (at the nodes)")
        _limit_lines(axes[k], values, other, r"\tau" if accel else r"\ddot{\theta}", _UNITS[oname])
        axes[k].set_ylabel(f"{_sym(oname)} [{_UNITS[oname]}]")
        k += 1
    if c.ground:
        arm = problem.arm
        axes[k].plot(t, arm.elbow_position(x[:, :2])[:, 1], color="tab:green", label="elbow height")
        axes[k].plot(t, arm.ee_position(x[:, :2])[:, 1], color="tab:red", label="end-effector height")
        axes[k].axhline(c.ground_margin, color="saddlebrown", lw=1.5, label=f"ground: y $\\geq$ {c.ground_margin:g} m")
        axes[k].set_ylabel("y [m]")
    axes[0].set_ylabel(f"{_sym('theta')} [rad]")
    axes[1].set_ylabel(f"{_sym('dtheta')} [rad/s]")
    axes[2].set_ylabel(f"{_sym(ctrl)} [{_UNITS[ctrl]}]")
    axes[-1].set_xlabel("t [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=7)
    obj = f"T = {result.T:.6g} s" if problem.free_time else f"J = {result.objective:.6g}"
    fig.suptitle(title or f"{result.name}: {obj}, N = {result.N}, status {result.status.value}")
    return fig


def _run_label(result: Result) -> str:
    """Which local run a result's history is: its start, and the IK combination of a pose problem."""
    where = ""
    if result.branches:
        for b in result.branches:
            if b.objective is not None and b.objective == result.objective:
                where = f"IK combination {b.start_branch} → {b.goal_branch}, "
                break
    start = result.initial_guess or "default guess"
    return f"{where}start: {start}"


def plot_convergence(result: Result, *, title: str | None = None, ax: Any = None) -> Figure:
    """SCP progress of the returned run (the start, and for a pose problem the IK combination, that
    gave the answer) against its convex solves: cost, dynamics defect and trust radius (log
    scales), one point per SCP iteration, the rejected steps marked. Solves between two points are
    second-order corrections or smaller QPs handed over to a fuller form. The title says how many
    convex solves the whole search made."""
    fig, axes = _panels(ax, 3, (7.0, 6.5))
    hist = result.history
    solves = np.array([h.solves for h in hist])
    it = solves if len(hist) and solves.min() > 0 else np.array([h.iteration for h in hist])
    cost = np.array([h.cost for h in hist])
    defect = np.array([max(h.defect, 1e-17) for h in hist])
    radius = np.array([h.trust_radius for h in hist])
    acc = np.array([h.accepted for h in hist], dtype=bool)
    axes[0].plot(it, cost, "o-", ms=3, label="iterate")
    if (~acc).any():
        axes[0].plot(it[~acc], cost[~acc], "x", color="tab:red", ms=8, label="rejected step")
    axes[0].set_ylabel("T [s]" if result.problem.free_time else "J")
    axes[1].semilogy(it, defect, "o-", ms=3, color="tab:purple", label="dynamics defect")
    axes[1].axhline(1e-8, color="k", ls="--", lw=0.8, label="tolerance 1e-8")
    axes[1].set_ylabel(r"max $|F(x_k,u_k) - x_{k+1}|$")
    axes[2].semilogy(it, radius, "o-", ms=3, color="tab:green", label="trust radius")
    axes[2].set_ylabel("trust radius (scaled)")
    axes[2].set_xlabel("convex solves of the returned run")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    n_run = int(it[-1]) if len(hist) else 0
    what = "local solves" if result.starts else "IK combinations"
    runs = len(result.local_solves) or len(result.branches)
    total = f"\nthe whole solve made {result.iterations} over {runs} {what}" if result.iterations > n_run else ""
    fig.suptitle(title or f"{result.name}: the returned run, {n_run} convex solves in {len(hist)} SCP iterations "
                 f"({result.status.value}){total}\n{_run_label(result)}", fontsize=9)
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
    ax.set_xlabel(r"$\theta_1$ [rad]")
    ax.set_ylabel(r"$\theta_2$ [rad]")
    ax.set_title(f"feasible region (green): elbow and end effector y $\\geq$ {margin:g} m, "
                 r"$|\theta_2| \leq \pi$ − margin")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower left")
    return fig


def _draw_arm(ax: Any, arm: Arm, theta: Array, **kw: Any) -> None:
    el = arm.elbow_position(theta)
    ee = arm.ee_position(theta)
    ax.plot([0.0, el[0], ee[0]], [0.0, el[1], ee[1]], "-o", **kw)


def _workspace_view(ax: Any, arm: Arm, theta: Array | None = None) -> None:
    """Equal axes sized from the reach l1 + l2 [m]: x over the whole reach, y down to the lowest
    point of the drawn configurations ``theta`` ``(K, 2)`` (or the whole reach without them)."""
    r = arm.l1 + arm.l2
    low = -r
    if theta is not None and len(theta):
        ys = np.concatenate([arm.elbow_position(theta)[:, 1], arm.ee_position(theta)[:, 1], [0.0]])
        low = float(np.min(ys))
    ax.set_aspect("equal")
    ax.set_xlim(-1.1 * r, 1.1 * r)
    ax.set_ylim(min(-0.15 * r, low - 0.1 * r), 1.1 * r)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _ground(ax: Any, height: float | None) -> None:
    """The ground line at ``height`` [m] and the forbidden half-plane below it; None: no ground."""
    if height is not None:
        ax.axhspan(-1e3, height, color="saddlebrown", alpha=0.12, lw=0)
        ax.axhline(height, color="saddlebrown", lw=2, label=f"ground: y $\\geq$ {height:g} m")



def _yaw_gap_inset(ax: Any, yaws: list[float], colours: tuple[str, ...], requested: float) -> None:
    """A zoomed number line of the yaw [rad]: the reachable yaws at the goal position, the
    requested one and the gap between the nearest and it."""
    from .model import wrap_angle

    d = [float(wrap_angle(y - requested)) for y in yaws]
    j = int(np.argmin(np.abs(d)))
    gap = abs(d[j])
    half = max(2.5 * gap, 0.02)
    ins = ax.inset_axes((0.04, 0.71, 0.41, 0.24))
    ins.set_xlim(requested - half, requested + half)
    ins.set_ylim(-1.0, 1.0)
    ins.set_yticks([])
    ins.axvline(requested, color="tab:red", ls="--", lw=1.5)
    ins.text(requested, 0.55, " requested", color="tab:red", fontsize=7, ha="left")
    for dd, col in zip(d, colours):
        if abs(dd) <= half:
            ins.plot([requested + dd], [0.0], "o", color=col, ms=7)
            ins.text(requested + dd, -0.75, f"reachable {requested + dd:.4f}", color=col, fontsize=7, ha="center")
    ins.annotate("", xy=(requested + d[j], 0.0), xytext=(requested, 0.0),
                 arrowprops={"arrowstyle": "<->", "color": "k", "lw": 1.2})
    ins.text(requested + d[j] / 2, 0.2, f"gap {gap:.4f} rad", fontsize=8, ha="center")
    ins.set_title("yaw [rad], zoomed", fontsize=7)
    ins.tick_params(labelsize=6)


def plot_pose_analysis(arm: Arm, start: tuple[float, float, float | None],
                       goal: tuple[float, float, float | None], *, ground: float | None = None,
                       ax: Any = None) -> Figure:
    """The proof of a pose problem's (in)feasibility by inverse kinematics: the workspace annulus,
    the ground (``ground``: its height [m], None: none), both IK configurations of the goal
    position with the yaw each gives, the requested yaw, and an inset zoomed on the yaw axis with
    the reachable yaws, the requested one and the gap between them; the start pose in grey."""
    fig, ax = _panel(ax, (6.5, 6.5))
    phi = np.linspace(0.0, 2.0 * np.pi, 400)
    r_out, r_in = arm.l1 + arm.l2, abs(arm.l1 - arm.l2)
    ax.fill(r_out * np.cos(phi), r_out * np.sin(phi), color="#e8eef8", zorder=0, label="workspace")
    ax.fill(r_in * np.cos(phi), r_in * np.sin(phi), color="white", zorder=0)
    ax.plot(r_out * np.cos(phi), r_out * np.sin(phi), color="0.6", lw=0.8)
    ax.plot(r_in * np.cos(phi), r_in * np.sin(phi), color="0.6", lw=0.8)
    _ground(ax, ground)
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
        if ik.solutions:
            _yaw_gap_inset(ax, [s.yaw for s in ik.solutions], colours, goal[2])
    ax.plot(goal[0], goal[1], "k*", ms=12)
    _workspace_view(ax, arm)
    ax.set_ylim(-0.6 * r_out, 1.1 * r_out)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("end-effector pose analysis: which yaws the goal position allows")
    return fig


def plot_snapshots(result: Result, arm: Arm | None = None, *, frames: int = 12, title: str | None = None,
                   ax: Any = None) -> Figure:
    """A stroboscopic picture of the motion: the arm at evenly spaced nodes, darker with time, the
    end-effector path, the ground only when the problem has it; axes sized from l1 + l2.
    ``arm`` defaults to ``result.problem.arm``."""
    arm = arm if arm is not None else result.problem.arm
    fig, ax = _panel(ax, (6.0, 5.0))
    idx = np.linspace(0, result.N, frames).round().astype(int)
    for j, k in enumerate(idx):
        shade = 0.2 + 0.8 * j / max(len(idx) - 1, 1)
        _draw_arm(ax, arm, result.x[k, :2], color=(0.1, 0.3, 0.7, shade), lw=2, ms=4)
    ee = arm.ee_position(result.x[:, :2])
    ax.plot(ee[:, 0], ee[:, 1], ":", color="tab:orange", label="end-effector path")
    _ground(ax, result.problem.constraints.ground_height)
    _workspace_view(ax, arm, result.x[:, :2])
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title(title or f"{result.name}: {frames} snapshots over {result.T:.4g} s")
    return fig


#: frame rate of the animations [1/s]; their duration is the motion's T (real time)
GIF_FPS = 20.0
#: the shortest frame a GIF viewer honours [cs] (browsers show shorter delays as 10 cs)
_MIN_FRAME_CS = 2


def gif_frame_durations(T: float, fps: float = GIF_FPS, max_frames: int = 400) -> list[int]:
    """The frame durations [ms] of an animation of a T-second motion: ``round(T·fps)`` frames (at
    least 2, at most ``max_frames``, none shorter than 20 ms) whose durations, in the GIF's
    10-ms units, sum to T rounded to 10 ms — or, for T < 40 ms, the shortest frames a viewer
    shows (a slowed-down motion)."""
    total_cs = max(round(100.0 * T), 2 * _MIN_FRAME_CS)
    n = int(min(max(round(T * fps), 2), max_frames, total_cs // _MIN_FRAME_CS))
    edges = [round(j * total_cs / n) for j in range(n + 1)]
    return [10 * (edges[j + 1] - edges[j]) for j in range(n)]


def save_animation(result: Result, arm: Arm | None, path: str | os.PathLike[str], *,
                   fps: float = GIF_FPS, max_frames: int = 400, dpi: int = 60) -> Path:
    """An animated GIF of the motion in real time: it lasts T seconds (to 10 ms; see
    :func:`gif_frame_durations`), frame j showing the arm at t = j·T/n by the exact flow between the
    nodes (:meth:`~scp_arm.result.Result.sample`); the ground only when the problem has it; axes
    sized from l1 + l2. Written atomically. ``arm`` None: the problem's."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    arm = arm if arm is not None else result.problem.arm
    durations = gif_frame_durations(result.T, fps, max_frames)
    n = len(durations)
    times = np.linspace(0.0, result.T, n)
    theta = result.sample(times)[:, :2]
    slowed = sum(durations) / (1e3 * result.T)
    fig = Figure(figsize=(4.0, 3.4))
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    _ground(ax, result.problem.constraints.ground_height)
    _workspace_view(ax, arm, theta)
    (line,) = ax.plot([], [], "-o", color="tab:blue", lw=3)
    (trail,) = ax.plot([], [], ":", color="tab:orange")
    label = ax.text(0.02, 0.95, "", fontsize=8, transform=ax.transAxes, va="top")
    ee_all = arm.ee_position(theta)
    speed = "" if slowed < 1.05 else f" (slowed {slowed:.3g}×)"
    frames: list[Any] = []
    fig.set_dpi(dpi)
    for j in range(n):
        th = theta[j]
        el, ee = arm.elbow_position(th), arm.ee_position(th)
        line.set_data([0.0, el[0], ee[0]], [0.0, el[1], ee[1]])
        trail.set_data(ee_all[: j + 1, 0], ee_all[: j + 1, 1])
        label.set_text(f"{result.name}  t = {times[j]:.3f} s{speed}")
        canvas.draw()
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])
        frames.append(rgb.quantize(colors=64) if not frames else rgb.quantize(palette=frames[0]))

    def write(tmp: str) -> None:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=durations, loop=0,
                       disposal=1, optimize=False)

    return atomic_write(path, write, suffix=".gif")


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


def plot_bench(rows: list[Any], *, ax: Any = None) -> Figure:
    """The benchmark's scaling: one panel per benchmark row, our cold solve and the peer's own
    solver time [s] against N (log-log), the ratio peer/ours at the largest N in each title.
    ``rows``: :class:`~scp_arm.bench.BenchRow`; ``ax``: one Axes per kind, in sorted order."""
    from matplotlib.ticker import NullFormatter

    from .bench import PEER_NAMES

    kinds = sorted({r.preset for r in rows})
    if ax is not None:
        fig, axes = _panels(ax, len(kinds), (0.0, 0.0))
    else:
        cols = min(3, len(kinds))
        nrows = -(-len(kinds) // cols)
        fig = Figure(figsize=(3.4 * cols, 2.9 * nrows), layout="constrained")
        axes = list(np.atleast_1d(fig.subplots(nrows, cols, squeeze=False).ravel()))
        for extra in axes[len(kinds):]:
            extra.set_visible(False)
    for a, name in zip(axes, kinds):
        sel = sorted((r for r in rows if r.preset == name), key=lambda r: r.N)
        n = [r.N for r in sel]
        a.loglog(n, [r.ours_cold_s for r in sel], "o-", color="tab:blue", label="ours (build + solve)")
        peer = PEER_NAMES.get(sel[-1].peer, sel[-1].peer)
        a.loglog(n, [r.peer_own_s for r in sel], "s--", color="tab:red", label="the peer's own time")
        a.set_title(f"{name}: {peer}/ours at N = {n[-1]}: {sel[-1].ratio_own:.2g}", fontsize=9)
        a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("N (intervals)", fontsize=8)
        a.set_ylabel("time [s]", fontsize=8)
        a.set_xticks(n, [str(v) for v in n])
        a.xaxis.set_minor_formatter(NullFormatter())
        a.yaxis.set_minor_formatter(NullFormatter())
        a.tick_params(labelsize=7)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle("solve time against N (medians; > 1 in a title: we are faster)", fontsize=10)
    return fig
