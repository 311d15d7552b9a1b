"""Every figure function draws (smoke), from small results."""

from __future__ import annotations

import pytest

from scp_arm import Arm, preset, solve
from scp_arm.outputs.convexity_verdicts import analyse
from scp_arm.outputs.plotting import plot_convergence, plot_trajectory, save_figure
from scp_arm.outputs.workspace_plots import plot_feasible_region, plot_pose_analysis, plot_snapshots, save_animation

ARM = Arm()


def part(verdict, name):
    return next(p for p in verdict.parts if p.part.startswith(name))


@pytest.fixture(scope="module")
def small_results():
    return {"time": solve(preset("time", N=20)), "torque": solve(preset("torque", N=20), starts=1)}


def test_every_figure_function_smoke(tmp_path, small_results):
    r, rt = small_results["time"], small_results["torque"]
    cert = part(analyse(preset("time")), "y_elbow").certificate
    figs = {
        "traj.png": plot_trajectory(r, preset("time", N=20)),
        "conv.png": plot_convergence(rt),
        "region.png": plot_feasible_region(ARM, (-3.13, 3.13), cert, r.x, resolution=61),
        "pose.png": plot_pose_analysis(ARM, (0.8, 0.0, 0.0), (0.4, 0.4, 1.8)),
        "snap.png": plot_snapshots(rt, ARM, frames=5),
    }
    for name, fig in figs.items():
        path = save_figure(fig, tmp_path / name)
        assert path.read_bytes()[:4] == b"\x89PNG"
    gif = save_animation(rt, ARM, tmp_path / "a.gif", fps=2.0)  # 2 s motion: 4 frames
    assert gif.read_bytes()[:3] == b"GIF"



def test_every_plot_function_draws_into_given_axes():
    import inspect
    import math

    from matplotlib.figure import Figure

    import scp_arm.outputs.plotting as pl
    import scp_arm.outputs.workspace_plots as ws
    from scp_arm import Arm, preset, simulate, solve
    from scp_arm.outputs.bench import BenchRow
    from scp_arm.outputs.pareto import pareto_front
    from scp_arm.problem.definition import Constraints

    r = solve(preset("torque", N=20), starts=1)
    off = r.x[0] + [0.01, 0, 0, 0]
    sim_open, sim_closed = simulate(r, x0=off), simulate(r, r.tracking(), x0=off)
    front = pareto_front(preset("accel", N=20, constraints=Constraints(amax=(10.0, 10.0))), points=3)
    rows = [{"vary_T": 2.0, "status": "optimal", "objective": r.objective,
             "problem": '{"objective": "energy"}'}]
    bench = [BenchRow(k, n, 0.1, math.nan, 0.2, 0.2, 5, 1.0, 1.0, 3) for k in ("accel", "torque") for n in (50, 100)]
    calls = {
        "plot_trajectory": (lambda ax: pl.plot_trajectory(r, ax=ax), 3),
        "plot_convergence": (lambda ax: pl.plot_convergence(r, ax=ax), 3),
        "plot_feasible_region": (lambda ax: ws.plot_feasible_region(Arm(), (-3.0, 3.0), resolution=41, ax=ax), 1),
        "plot_pose_analysis": (lambda ax: ws.plot_pose_analysis(Arm(), (0.8, 0.0, 0.0), (0.4, 0.4, 1.8), ax=ax), 1),
        "plot_snapshots": (lambda ax: ws.plot_snapshots(r, Arm(), ax=ax), 1),
        "plot_sweep": (lambda ax: pl.plot_sweep(rows, ["T"], ax=ax), 1),
        "plot_pareto": (lambda ax: pl.plot_pareto(front, ax=ax), 1),
        "plot_bench": (lambda ax: pl.plot_bench(bench, ax=ax), 2),
            "plot_tracking": (lambda ax: pl.plot_tracking(r, sim_open, sim_closed, ax=ax), 2),
    }
    public = {n for m in (pl, ws) for n, f in inspect.getmembers(m, inspect.isfunction)
              if n.startswith("plot_") and f.__module__ == m.__name__}
    assert public == set(calls)  # a new plot_* must be added here
    for name, (call, n) in calls.items():
        fig = Figure()
        axes = fig.subplots(n, 1) if n > 1 else fig.subplots()
        out = call(axes)
        assert out is fig, name
        drawn = [axes] if n == 1 else list(axes)
        assert all(a.lines or a.collections or a.images or a.patches for a in drawn), name
