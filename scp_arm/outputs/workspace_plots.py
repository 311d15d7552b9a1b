"""Figures of the arm in its workspace: the feasible region of the joint angles, the pose
analysis, snapshots and animations of a motion. Like :mod:`~scp_arm.outputs.plotting`, every
function returns a ``matplotlib.figure.Figure`` and draws only into the Axes it is given."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .._io import atomic_write
from ..model.arm import Array
from ..model.base import Manipulator
from ..problem.definition import PoseBC
from ..results.result import Result
from .plotting import panel

__all__ = ["GIF_FPS", "gif_frame_durations", "plot_feasible_region", "plot_pose_analysis", "plot_snapshots",
           "save_animation"]


def plot_feasible_region(arm: Manipulator, theta2_bounds: tuple[float, float] | None, certificate: dict | None = None,
                         path: Array | None = None, margin: float = 0.0, resolution: int = 361,
                         ax: Any = None) -> Figure:
    """Feasible (θ1, θ2) under the ground and self-collision constraints, sampled on a grid,
    with the nonconvexity certificate (two feasible points, an infeasible midpoint) and a path.
    The figure of the ground certificate in the report."""
    from .convexity_verdicts import ground_values

    fig, ax = panel(ax, (7.0, 5.6))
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
    shown = [np.array([[-np.pi, -np.pi], [np.pi, np.pi]])]
    if certificate is not None:
        shown.append(np.array([certificate[k] for k in ("a", "b", "midpoint")], dtype=float))
    if path is not None:
        shown.append(np.asarray(path, dtype=float)[:, :2])
    pts = np.vstack(shown)
    pad = 0.12  # [rad]: a marker on the square's edge is drawn whole
    ax.set_xlim(pts[:, 0].min() - pad, pts[:, 0].max() + pad)
    ax.set_ylim(pts[:, 1].min() - pad, pts[:, 1].max() + pad)
    ax.set_xlabel(r"$\theta_1$ [rad]")
    ax.set_ylabel(r"$\theta_2$ [rad]")
    ax.set_title(f"feasible region (green): elbow and end effector y $\\geq$ {margin:g} m, "
                 r"$|\theta_2| \leq \pi$ − margin")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower left")
    return fig


def _draw_arm(ax: Any, arm: Manipulator, theta: Array, **kw: Any) -> None:
    el = arm.elbow_position(theta)
    ee = arm.ee_position(theta)
    ax.plot([0.0, el[0], ee[0]], [0.0, el[1], ee[1]], "-o", **kw)


def _workspace_view(ax: Any, arm: Manipulator, theta: Array | None = None) -> None:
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
    from ..model.arm import wrap_angle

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
    for dd, col, y in zip(d, colours, yaws):
        if abs(dd) <= half:
            ins.plot([requested + dd], [0.0], "o", color=col, ms=7)
            ins.text(requested + dd, -0.75, f"reachable {requested + dd:.4f}", color=col, fontsize=7, ha="center")
        else:  # off the zoom: its value at the edge on its side, pointing out
            left = dd < 0
            text = f"← {float(wrap_angle(y)):.4f} (off)" if left else f"(off) {float(wrap_angle(y)):.4f} →"
            ins.text(requested + (-0.96 if left else 0.96) * half, -0.4, text, color=col, fontsize=6,
                     ha="left" if left else "right", va="center")
    ins.annotate("", xy=(requested + d[j], 0.0), xytext=(requested, 0.0),
                 arrowprops={"arrowstyle": "<->", "color": "k", "lw": 1.2})
    ins.text(requested + d[j] / 2, 0.2, f"gap {gap:.4f} rad", fontsize=8, ha="center")
    ins.set_title("yaw [rad], zoomed", fontsize=7)
    ins.tick_params(labelsize=6)


def plot_pose_analysis(arm: Manipulator, start: tuple[float, float, float | None],
                       goal: tuple[float, float, float | None], *, ground: float | None = None,
                       ax: Any = None) -> Figure:
    """The proof of a pose problem's (in)feasibility by inverse kinematics: the workspace annulus,
    the ground (``ground``: its height [m], None: none), both IK configurations of the goal
    position with the yaw each gives, the requested yaw, and an inset zoomed on the yaw axis with
    the reachable yaws, the requested one and the gap between them; the start pose in grey."""
    fig, ax = panel(ax, (6.5, 6.5))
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
        # the branch's yaw: a short arrow, its value at the tip (the requested one is drawn longer:
        # 0.065 rad apart, two arrows of one length lie on top of each other)
        tip = (ee[0] + 0.10 * np.cos(s.yaw), ee[1] + 0.10 * np.sin(s.yaw))
        ax.annotate("", xy=tip, xytext=tuple(ee), arrowprops={"arrowstyle": "->", "color": col, "lw": 2})
        ax.text(tip[0] + 0.02, tip[1] - 0.03, f"{s.yaw:.4f}", color=col, fontsize=7, ha="left", va="top")
    if goal[2] is not None:
        tip = (goal[0] + 0.22 * np.cos(goal[2]), goal[1] + 0.22 * np.sin(goal[2]))
        ax.annotate("", xy=tip, xytext=(goal[0], goal[1]),
                    arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 2, "ls": "--"})
        ax.text(tip[0] - 0.02, tip[1], f"{goal[2]:g} requested", color="tab:red", fontsize=7, ha="right", va="bottom")
        ax.plot([], [], "--", color="tab:red", label=f"requested yaw {goal[2]:g} rad")
        if ik.solutions:
            _yaw_gap_inset(ax, [s.yaw for s in ik.solutions], colours, goal[2])
    ax.plot(goal[0], goal[1], "k*", ms=12)
    _workspace_view(ax, arm)
    ax.set_ylim(-0.6 * r_out, 1.1 * r_out)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("end-effector pose analysis: which yaws the goal position allows")
    return fig


def plot_snapshots(result: Result, arm: Manipulator | None = None, *, frames: int = 12, title: str | None = None,
                   ax: Any = None) -> Figure:
    """A stroboscopic picture of the motion: the arm at evenly spaced nodes, darker with time, the
    end-effector path, the ground only when the problem has it; axes sized from l1 + l2.
    ``arm`` defaults to ``result.problem.arm``."""
    arm = arm if arm is not None else result.problem.arm
    fig, ax = panel(ax, (6.0, 5.0))
    idx = np.linspace(0, result.N, frames).round().astype(int)
    for j, k in enumerate(idx):
        shade = 0.2 + 0.8 * j / max(len(idx) - 1, 1)
        _draw_arm(ax, arm, result.x[k, :2], color=(0.1, 0.3, 0.7, shade), lw=2, ms=4)
        tip = arm.ee_position(result.x[k, :2])
        ax.text(tip[0], tip[1], f" {result.t[k]:.2g} s", fontsize=6, color=(0.1, 0.3, 0.7, max(shade, 0.5)),
                ha="left", va="bottom")  # the time cue: each snapshot's t
    ee = arm.ee_position(result.x[:, :2])
    ax.plot(ee[:, 0], ee[:, 1], ":", color="tab:orange", label="end-effector path")
    ax.plot(*ee[0], "s", color="tab:gray", ms=7, label="start (t = 0, light)")
    g = result.problem.goal
    goal = (g.x, g.y) if isinstance(g, PoseBC) else tuple(arm.ee_position(np.asarray(g.theta, dtype=float)))
    ax.plot(*goal, "*", color="tab:red", ms=13, label=f"goal (t = {result.T:.3g} s, dark)")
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


def save_animation(result: Result, arm: Manipulator | None, path: str | os.PathLike[str], *,
                   fps: float = GIF_FPS, max_frames: int = 400, dpi: int = 60) -> Path:
    """An animated GIF of the motion in real time: it lasts T seconds (to 10 ms; see
    :func:`gif_frame_durations`), frame j showing the arm at t = j·T/n by the exact flow between the
    nodes (:meth:`~scp_arm.results.result.Result.sample`); the ground only when the problem has it; axes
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
