"""Every figure function draws (smoke), from small results."""

from __future__ import annotations

import pytest

from scp_arm import Arm, preset, solve
from scp_arm.convexity import analyse
from scp_arm.plotting import (
    plot_convergence,
    plot_feasible_region,
    plot_pose_analysis,
    plot_snapshots,
    plot_trajectory,
    save_animation,
    save_figure,
)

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
    gif = save_animation(rt, ARM, tmp_path / "a.gif", frames=4)
    assert gif.read_bytes()[:3] == b"GIF"

