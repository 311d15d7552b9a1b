"""What the figures show, checked against numbers known independently of the plotting code:
the limits a problem imposes (and only those), the ground only where it applies, axes from the
arm's reach, a GIF that lasts T, the yaw gap of the IK proof, the run a convergence plot is of."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure
from PIL import Image

from scp_arm import Arm, Constraints, ControlMode, InvalidParameterError, preset, solve, solve_torque
from scp_arm.model.arm import wrap_angle
from scp_arm.outputs.bench import BenchRow, write
from scp_arm.outputs.plotting import plot_bench, plot_convergence, plot_trajectory, trajectory_panels
from scp_arm.outputs.report_figures import pose_analysis_figure
from scp_arm.outputs.workspace_plots import gif_frame_durations, plot_snapshots, save_animation
from scp_arm.progress import interactive, progress_bar


def _labels(fig: Figure) -> list[str]:
    return [t for a in fig.axes for t in a.get_legend_handles_labels()[1]]


def _texts(fig: Figure) -> list[str]:
    axes = [*fig.axes, *(c for a in fig.axes for c in a.child_axes)]  # the insets too
    return [t.get_text() for a in axes for t in a.texts] + [a.get_title() for a in axes]


@pytest.fixture(scope="module")
def results():
    mixed = preset("accel", N=20, constraints=Constraints(theta2_margin=0.1, tau_max=(25.0, 10.0)))
    return {"time": solve(preset("time", N=20)), "torque": solve(preset("torque", N=20), starts=1),
            "mixed": solve(mixed, starts=1)}


def test_trajectory_draws_the_problems_limits_and_only_those(results):
    r = results["time"]  # |θ̈| ≤ 10 (bang-bang: active), θ2 bounds, ground
    assert trajectory_panels(r.problem) == 4
    labels = _labels(plot_trajectory(r))
    # the longer joint (Δθ2 = 1.4 rad) is bang-bang at T* = 2√(1.4/10): its bound is attained
    # both joints share the limit: one line, saying which joint is on it (two would draw over each other)
    u1_active = bool(np.max(np.abs(r.u[:, 0])) >= 10 * (1 - 1e-6))
    on = "joint 1 and 2" if u1_active else "joint 2"
    assert any("\\ddot{\\theta}_i|" in s and "10" in s and f"both joints (active: {on})" in s for s in labels)
    assert any(s.startswith("ground") for s in labels)
    assert any("elbow height" in s for s in labels)
    torque = plot_trajectory(results["torque"])  # no ground, no torque limit, no vmax
    assert len(torque.axes) == 3
    assert not any("ground" in s or "\\leq" in s for s in _labels(torque))


def test_a_torque_limit_under_acceleration_control_gets_its_own_panel(results):
    r = results["mixed"]
    fig = plot_trajectory(r)
    assert len(fig.axes) == trajectory_panels(r.problem) == 4
    tau = r.problem.model.torques(r.x[:-1], r.u)
    attained = np.max(np.abs(tau), axis=0) >= np.array([25.0, 10.0]) * (1 - 1e-6)
    labels = _labels(fig)
    for i, lim in enumerate((25, 10)):
        entry = next(s for s in labels if f"|\\tau_{i + 1}|" in s)
        assert f"{lim} N" in entry and (("(active)" in entry) == bool(attained[i]))
    with pytest.raises(InvalidParameterError, match="4 Axes"):
        plot_trajectory(r, ax=Figure().subplots(3, 1))


def test_snapshots_show_the_ground_only_when_the_problem_has_it(results):
    assert any(s.startswith("ground") for s in _labels(plot_snapshots(results["time"])))
    assert not any("ground" in s for s in _labels(plot_snapshots(results["torque"])))


def test_snapshot_axes_follow_the_arms_reach():
    arm = Arm(l1=1.0, l2=0.8)
    r = solve(preset("accel", arm, N=10))
    ax = plot_snapshots(r).axes[0]
    assert ax.get_xlim() == pytest.approx((-1.1 * 1.8, 1.1 * 1.8))
    assert ax.get_ylim()[1] == pytest.approx(1.1 * 1.8)


def _gif_durations(path) -> list[int]:
    im = Image.open(path)
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(im.info["duration"])
    return out


@pytest.mark.parametrize("name", ["time", "torque"])
def test_the_animation_lasts_the_motions_duration(results, name, tmp_path):
    r = results[name]
    d = _gif_durations(save_animation(r, None, tmp_path / "a.gif"))
    assert sum(d) == 10 * round(100 * r.T)  # T to the GIF's 10-ms resolution
    assert min(d) >= 20


@settings(max_examples=200, deadline=None)
@given(T=st.floats(1e-4, 1e4), fps=st.floats(1.0, 60.0))
def test_frame_durations_sum_to_the_duration_in_centiseconds(T, fps):
    d = gif_frame_durations(T, fps)
    assert sum(d) == 10 * max(round(100 * T), 4)
    assert min(d) >= 20 and all(x % 10 == 0 for x in d) and 2 <= len(d) <= 400


def test_the_ik_proof_shows_the_yaw_gap():
    problem = preset("ee-pose")
    arm, goal = problem.arm, problem.goal
    yaws = [s.yaw for s in arm.ik(goal.x, goal.y).solutions]
    gap = min(abs(float(wrap_angle(y - goal.yaw))) for y in yaws)  # ≈ 0.0653 rad
    texts = _texts(pose_analysis_figure(problem))
    assert f"gap {gap:.4f} rad" in texts
    r = solve(problem)
    assert r.infeasibility[0].mismatch_rad == pytest.approx(gap, abs=1e-12)
    assert any("ground" in s for s in _labels(pose_analysis_figure(problem)))


def test_convergence_plot_is_of_the_returned_run_and_counts_every_solve(results):
    r = results["torque"]
    solves = [h.solves for h in r.history]
    assert solves == sorted(solves) and solves[-1] == r.iterations  # every convex solve accounted for
    fig = plot_convergence(r)
    line = fig.axes[0].lines[0]
    assert list(line.get_xdata()) == solves
    title = fig.get_suptitle()
    assert f"{r.iterations} convex solves in {len(r.history)} SCP iterations" in title
    assert r.initial_guess in title
    s = solve(preset("torque", N=20), starts=3)
    total = f"\nthe whole solve made {s.iterations} over {len(s.local_solves)} local solves"
    assert total in plot_convergence(s).get_suptitle()


def test_bench_figure_has_one_panel_per_row_kind(tmp_path):
    rows = [BenchRow(k, n, 0.01 * n, math.nan, 0.0, 0.02 * n, 5, 1.0, 1.0, 3) for k in ("accel", "torque", "time")
            for n in (50, 100)]
    rows += [BenchRow("torque-fatrop", n, 0.01 * n, math.nan, 0.0, 0.005 * n, 5, 1.0, 1.0, 3, "fatrop")
             for n in (50, 100)]
    fig = plot_bench(rows)
    shown = [a for a in fig.axes if a.get_visible()]
    assert len(shown) == 4
    assert sum("IPOPT/ours at N = 100: 2" in a.get_title() for a in shown) == 3
    assert any(a.get_title() == "torque-fatrop\nFATROP/ours at N = 100: 0.5" for a in shown)
    files = write(rows, tmp_path)
    import json

    back = [BenchRow(**d) for d in json.loads((tmp_path / "bench.json").read_text())]
    key = [(b.preset, b.N, b.peer, b.ours_cold_s, b.peer_own_s, b.peer_iterations) for b in back]
    assert key == [(r.preset, r.N, r.peer, r.ours_cold_s, r.peer_own_s, r.peer_iterations) for r in rows]
    assert len(files) == 3
    assert "| torque-fatrop | 100 | 1000.0 | — | — | FATROP |" in files[0].read_text()


def test_solver_is_refused_where_no_convex_qp_is_solved():
    with pytest.raises(InvalidParameterError, match="solver"):
        solve(preset("torque", N=10), solver="osqp", starts=1)
    with pytest.raises(InvalidParameterError, match="must be one of"):
        solve(preset("accel", N=10), solver="gurobi")
    assert solve(preset("accel", N=10), solver="osqp").status.value == "optimal"
    p = subprocess.run([sys.executable, "-m", "scp_arm.cli", "solve", "ee-pose", "--solver", "osqp"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "solver = 'osqp'" in p.stderr and "Traceback" not in p.stderr


def test_typed_shortcuts_take_limits_as_one_number_and_a_guess(results):
    assert Constraints(amax=5.0).amax == (5.0, 5.0)
    assert preset("torque", N=20, control=ControlMode.TORQUE).N == 20
    first = results["torque"]
    again = solve_torque(N=20, guess=(first.x, first.u))
    assert again.objective == pytest.approx(first.objective, rel=1e-9)
    assert again.iterations <= 3 and again.initial_guess == "given by the caller"


def test_progress_is_quiet_outside_a_terminal(monkeypatch):
    monkeypatch.setenv("CI", "true")
    assert not interactive()
    bar = progress_bar(3, "x")
    bar.update(1)
    bar.close()
    assert type(bar).__name__ == "_Null"


def test_a_closed_stdout_pipe_exits_quietly():
    p = subprocess.Popen([sys.executable, "-m", "scp_arm.cli", "solve", "accel", "--N", "2000", "--json", "-"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.read(10)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait() in (0, 141) and "Traceback" not in err
