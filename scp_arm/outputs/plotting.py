"""Figures from results (the arm drawn in its workspace: :mod:`~scp_arm.outputs.workspace_plots`).
Functions take results and return ``matplotlib.figure.Figure``; nothing here touches pyplot's
global state, and the solvers never import this module. Every ``plot_*`` takes ``ax=``: an Axes to
draw into (the three-panel ``plot_trajectory`` and ``plot_convergence`` a sequence of three), and
then returns that Axes' Figure."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .._io import atomic_write
from ..model.arm import Array
from ..problem.definition import ControlMode, Problem
from ..results.result import Result

__all__ = [
    "plot_bench",
    "plot_convergence",
    "plot_pareto",
    "plot_sweep",
    "plot_tracking",
    "plot_trajectory",
    "save_figure",
    "trajectory_panels",
]

_JOINT_COLOURS = ("tab:blue", "tab:orange")


def panel(ax: Any, size: tuple[float, float]) -> tuple[Figure, Any]:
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
            from ..errors import InvalidParameterError

            raise InvalidParameterError("ax", f"{len(axes)} Axes", f"must be {n} Axes (stacked panels)")
        return axes[0].figure, axes
    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(n, 1, sharex=True)


def _plain_log_ticks(ax: Any) -> None:
    """Decades only on a log axis (no "2×10⁰, 3×10⁰" minor labels when it spans less than one)."""
    from matplotlib.ticker import LogLocator, NullFormatter

    ax.yaxis.set_minor_formatter(NullFormatter())
    lo, hi = ax.get_ylim()
    if hi / lo < 10:  # less than a decade: widen to the enclosing decades, so a labelled tick shows
        ax.set_ylim(10 ** np.floor(np.log10(lo)), 10 ** np.ceil(np.log10(hi)))
    ax.yaxis.set_major_locator(LogLocator(base=10))


def _title(fig: Figure, first: Any, given: Any, text: str, fontsize: float = 11) -> None:
    """The figure's title on its own figure; on a caller's Axes the first panel's title instead
    (the caller's figure keeps its suptitle)."""
    if given is None:
        fig.suptitle(text, fontsize=fontsize)
    else:
        first.set_title(text, fontsize=min(fontsize, 9))


def _sym(name: str, i: int | None = None) -> str:
    """The mathtext label of a quantity (``theta``, ``dtheta``, ``ddtheta``, ``tau``), joint ``i``."""
    base = {"theta": r"\theta", "dtheta": r"\dot{\theta}", "ddtheta": r"\ddot{\theta}", "tau": r"\tau"}[name]
    return f"${base}_{i}$" if i is not None else f"${base}$"


_UNITS = {"theta": "rad", "dtheta": "rad/s", "ddtheta": r"rad/s$^2$", "tau": r"N$\cdot$m"}


def _attained(values: Array, limit: float) -> bool:
    """Does a trajectory reach its bound (to 1e-6 relative)?"""
    return bool(np.max(np.abs(values), initial=0.0) >= limit * (1.0 - 1e-6))


def _limit_lines(ax: Any, values: Array, limit: tuple[float, float], sym: str, unit: str) -> None:
    """Dashed ±limit_i per joint, each with a legend entry that says whether it is attained; one
    line for both joints when their limits are equal (two would draw over each other)."""
    if limit[0] == limit[1]:
        active = [i + 1 for i in range(2) if _attained(values[:, i], limit[0])]
        tag = f" (active: joint {' and '.join(map(str, active))})" if active else ""
        for sgn in (-1, 1):
            ax.axhline(sgn * limit[0], color="0.35", ls="--", lw=0.9,
                       label=f"$|{sym}_i| \\leq$ {limit[0]:g} {unit}, both joints{tag}" if sgn > 0 else None)
        return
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
        heights = {"elbow": arm.elbow_position(x[:, :2])[:, 1], "end effector": arm.ee_position(x[:, :2])[:, 1]}
        axes[k].plot(t, heights["elbow"], color="tab:green", label="elbow height")
        axes[k].plot(t, heights["end effector"], color="tab:red", label="end-effector height")
        on = [name for name, y in heights.items() if np.min(y) <= c.ground_margin + 1e-6]
        tag = f" (active: {' and '.join(on)})" if on else ""
        axes[k].axhline(c.ground_margin, color="saddlebrown", lw=1.5,
                        label=f"ground: y $\\geq$ {c.ground_margin:g} m{tag}")
        axes[k].set_ylabel("y [m]")
    axes[0].set_ylabel(f"{_sym('theta')} [rad]")
    axes[1].set_ylabel(f"{_sym('dtheta')} [rad/s]")
    axes[2].set_ylabel(f"{_sym(ctrl)} [{_UNITS[ctrl]}]")
    axes[-1].set_xlabel("t [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=7)
    obj = f"T = {result.T:.6g} s" if problem.free_time else f"J = {result.objective:.6g}"
    _title(fig, axes[0], ax, title or f"{result.name}: {obj}, N = {result.N}, status {result.status.value}")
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
    if result.problem.free_time and "dilated" in result.method:  # the dilated NLP's cost is σ = T²
        axes[0].set_ylabel(r"$\sigma = T^2$ [s$^2$]")
    elif result.problem.free_time:
        axes[0].set_ylabel("T [s]")
    else:
        unit = _UNITS["tau"] if result.problem.control is ControlMode.TORQUE else _UNITS["ddtheta"]
        axes[0].set_ylabel(f"J [({unit})$^2$]")
    axes[1].semilogy(it, defect, "o-", ms=3, color="tab:purple", label="dynamics defect")
    axes[1].axhline(1e-8, color="k", ls="--", lw=0.8, label="tolerance 1e-8")
    axes[1].set_ylabel(r"max $|F(x_k,u_k) - x_{k+1}|$")
    axes[2].semilogy(it, radius, "o-", ms=3, color="tab:green", label="trust radius")
    axes[2].set_ylabel("trust radius (scaled)")
    _plain_log_ticks(axes[1])
    _plain_log_ticks(axes[2])
    from matplotlib.ticker import MaxNLocator

    axes[2].xaxis.set_major_locator(MaxNLocator(integer=True))  # convex solves are counted
    axes[2].set_xlabel("convex solves of the returned run")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    n_run = int(it[-1]) if len(hist) else 0
    what = "local solves" if result.starts else "IK combinations"
    runs = len(result.local_solves) or len(result.branches)
    total = f"\nthe whole solve made {result.iterations} over {runs} {what}" if result.iterations > n_run else ""
    _title(fig, axes[0], ax, title or f"{result.name}: the returned run, {n_run} convex solves in {len(hist)} SCP "
           f"iterations ({result.status.value}){total}\n{_run_label(result)}", fontsize=9)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 110) -> Path:
    """Write a figure atomically (temporary file in the same folder, then rename)."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt), suffix=f".{fmt}")


#: the unit of each problem flag a sweep may vary (its axis label); flags without one: none
SWEEP_UNITS = {"T": "s", "N": "intervals", "theta0": "rad", "thetaf": "rad", "pose0": "m, m, rad", "posef": "m, m, rad",
               "amax": "rad/s²", "tau_max": "N·m", "vmax": "rad/s", "ground_margin": "m", "theta2_margin": "rad",
               "m1": "kg", "m2": "kg", "l1": "m", "l2": "m", "g": "m/s²", "substeps": "RK4 steps per interval",
               "flow_tol": "rad, rad/s"}


def plot_sweep(rows: list[dict[str, Any]], names: list[str], *, title: str | None = None,
               ax: Any = None) -> Figure:
    """The objective of every row of a sweep against the first varied parameter (one line per
    combination of the others); rows that are not optimal are marked ×. ``rows`` as in
    ``results.parquet``, ``names`` the varied parameters (columns ``vary_NAME``)."""
    fig, ax = panel(ax, (7.0, 4.2))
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
    ax.set_xlabel(f"{first} [{SWEEP_UNITS[first]}]" if SWEEP_UNITS.get(first) else first)
    definition = json.loads(rows[0]["problem"]) if rows else {}
    if definition.get("objective") == "time":
        ax.set_ylabel("minimum time T [s]")
    else:
        unit = "N·m" if definition.get("control") == "torque" else "rad/s²"
        ax.set_ylabel(f"J = (1/N) Σ‖u_k‖² [({unit})²]")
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
    """The time–energy front of a :class:`~scp_arm.outputs.pareto.ParetoFront`: J against T, the
    minimum time marked (certified or not)."""
    fig, ax = panel(ax, (6.4, 4.2))
    T = np.array([p.T for p in front.points])
    J = np.array([p.objective for p in front.points])
    torque = front.problem.control is ControlMode.TORQUE
    ax.plot(T, J, "o-", color="tab:blue", label="lowest J(T) found (local optima)" if torque
            else "minimum energy J(T) (global: one convex QP each)")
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
    ``rows``: :class:`~scp_arm.outputs.bench.BenchRow`; ``ax``: one Axes per kind, in sorted order."""
    from matplotlib.ticker import NullFormatter

    from .peers import PEER_NAMES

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
        raw = [getattr(r, "raw_solver_s", math.nan) for r in sel]
        if any(math.isfinite(t) for t in raw):  # the accel rows: the raw QP solver on our canonical QP
            a.loglog(n, raw, "^:", color="0.4", label="raw QP solver (setup + solve)")
        a.set_title(f"{name}\n{peer}/ours at N = {n[-1]}: {sel[-1].ratio_own:.2g}", fontsize=8)
        a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("N (intervals)", fontsize=8)
        a.set_ylabel("time [s]", fontsize=8)
        a.set_xticks(n, [str(v) for v in n])
        a.xaxis.set_minor_formatter(NullFormatter())
        _plain_log_ticks(a)  # labelled decades on every panel, also one that spans less than a decade
        a.tick_params(labelsize=7)
    axes[0].legend(fontsize=7, loc="upper left")
    if ax is None:  # (a caller's Axes keep their own titles: each panel has its own)
        fig.suptitle("solve time against N (medians; > 1 in a title: we are faster)", fontsize=10)
    return fig


def plot_tracking(result: Result, open_loop: Any, closed_loop: Any, *, title: str | None = None,
                  ax: Any = None) -> Figure:
    """The motion run on the arm (:class:`~scp_arm.results.closed_loop.Simulation`\\ s): the joint
    angles of the nominal motion (solid), open loop (dotted) and closed loop with the tracking
    controller (dashed) [rad] against t [s], and the controls held over each interval, nominal
    and closed loop (N·m or rad/s²). ``ax``: two stacked Axes."""
    fig, (a_th, a_u) = _panels(ax, 2, (7.0, 5.2))
    t = result.t
    unit = _UNITS["tau"] if result.problem.control is ControlMode.TORQUE else _UNITS["ddtheta"]
    usym = "tau" if result.problem.control is ControlMode.TORQUE else "ddtheta"
    for i, col in enumerate(_JOINT_COLOURS):
        a_th.plot(t, result.x[:, i], color=col, lw=1.6, label=f"{_sym('theta', i + 1)} nominal")
        a_th.plot(t, open_loop.x[:, i], color=col, lw=1.0, ls=":", label=f"{_sym('theta', i + 1)} open loop")
        a_th.plot(t, closed_loop.x[:, i], color=col, lw=1.2, ls="--", label=f"{_sym('theta', i + 1)} closed loop")
        held = [np.append(u[:, i], u[-1, i]) for u in (result.u, closed_loop.u)]  # the last step to T
        a_u.step(t, held[0], where="post", color=col, lw=1.6, label=f"{_sym(usym, i + 1)} nominal")
        a_u.step(t, held[1], where="post", color=col, lw=1.0, ls="--", label=f"{_sym(usym, i + 1)} closed loop")
    lo = min(float(np.min(result.x[:, :2])), float(np.min(closed_loop.x[:, :2])))
    hi = max(float(np.max(result.x[:, :2])), float(np.max(closed_loop.x[:, :2])))
    pad = 0.5 + 0.1 * (hi - lo)
    a_th.set_ylim(lo - pad, hi + pad)  # the open loop leaves the plot: its final error is in the title
    a_th.set_ylabel("joint angle [rad]")
    a_th.legend(fontsize=7, ncol=2, loc="best")
    a_th.grid(True, alpha=0.3)
    a_u.set_ylabel(f"control [{unit}]")
    a_u.set_xlabel("t [s]")
    a_u.legend(fontsize=7, ncol=2, loc="best")
    a_u.grid(True, alpha=0.3)
    a_th.set_title(title or f"{result.name}: final error open loop {open_loop.final_error:.2g},\nclosed loop "
                   f"{closed_loop.final_error:.2g} [rad, rad/s]", fontsize=9)
    return fig
