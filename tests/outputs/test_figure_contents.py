"""What each figure claims, checked on the figure (issue 34): labels and units from the data's
meaning, a legend entry for each active constraint, nothing clipped."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scp_arm import Arm, Constraints, preset, solve
from scp_arm.outputs import plotting as pl
from scp_arm.outputs import workspace_plots as ws


def _labels(ax) -> list[str]:
    return ax.get_legend_handles_labels()[1]


def _inside(ax, x, y) -> bool:
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    return bool(np.all((x0 < np.asarray(x)) & (np.asarray(x) < x1) & (y0 < np.asarray(y)) & (np.asarray(y) < y1)))


def test_convergence_axes_say_what_the_cost_is():
    dilated = solve(preset("time", N=20), relaxation_first=False)
    assert "dilated" in dilated.method
    assert pl.plot_convergence(dilated).axes[0].get_ylabel() == r"$\sigma = T^2$ [s$^2$]"
    torque = solve(preset("torque", N=20), starts=1)
    fig = pl.plot_convergence(torque)
    assert fig.axes[0].get_ylabel() == r"J [(N$\cdot$m)$^2$]"
    for a in fig.axes[1:]:  # log axes: decades labelled, no "2×10⁰" minor labels
        ticks = [t for t in a.get_yticks() if a.get_ylim()[0] <= t <= a.get_ylim()[1]]
        assert ticks and all(math.isclose(math.log10(t), round(math.log10(t))) for t in ticks)


def test_equal_limits_of_both_joints_are_one_line_saying_which_joint_is_on_it():
    r = solve(preset("time", N=20))
    fig = pl.plot_trajectory(r)
    acc = [lab for lab in _labels(fig.axes[2]) if "leq" in lab]
    assert acc == [r"$|\ddot{\theta}_i| \leq$ 10 rad/s$^2$, both joints (active: joint 2)"]
    ground = [lab for lab in _labels(fig.axes[-1]) if lab.startswith("ground")]
    assert ground == [r"ground: y $\geq$ 0 m"]  # inactive on this move: no "(active)"


@pytest.mark.slow  # (a time-optimal torque solve along the ground: 9.5 s)
def test_an_active_ground_is_said_in_the_legend():
    r = solve(preset("time", N=20, control="torque", constraints=Constraints(theta2_margin=0.01, ground=True,
                                                                              tau_max=30.0)), starts=1)
    y_elbow = r.problem.arm.elbow_position(r.x[:, :2])[:, 1]
    assert np.min(y_elbow) <= 1e-6  # the elbow rides the ground
    ground = [lab for lab in _labels(pl.plot_trajectory(r).axes[-1]) if lab.startswith("ground")]
    assert ground and "(active: elbow" in ground[0]


def test_the_feasible_regions_certificate_points_are_inside_the_axes():
    from scp_arm.outputs.convexity_verdicts import analyse

    problem = preset("time")
    verdict = analyse(problem)
    cert = next(p.certificate for p in verdict.parts if p.certificate and "a" in p.certificate)
    fig = ws.plot_feasible_region(problem.arm, problem.constraints.theta2_bounds, cert, resolution=61)
    ax = fig.axes[0]
    pts = np.array([cert[k] for k in ("a", "b", "midpoint")])
    assert _inside(ax, pts[:, 0], pts[:, 1])


def test_the_pose_analysis_labels_both_yaws_apart_and_names_the_one_off_the_zoom():
    fig = ws.plot_pose_analysis(Arm(), (0.8, 0.0, 0.0), (0.4, 0.4, 1.8), ground=0.0)
    main = fig.axes[0]
    inset = main.child_axes[0]  # (an inset_axes is a child of the main Axes)
    texts = [t.get_text() for t in main.texts]
    assert "1.8 requested" in texts and "1.8653" in texts and "-0.2945" in texts
    inset_texts = [t.get_text() for t in inset.texts]
    assert any("-0.2945 (off)" in t for t in inset_texts) and "reachable 1.8653" in inset_texts
    for t in inset.texts:  # every label within the inset's x range
        assert inset.get_xlim()[0] <= t.get_position()[0] <= inset.get_xlim()[1]


def test_snapshots_have_a_time_cue_and_the_goal():
    r = solve(preset("accel", N=20))
    fig = ws.plot_snapshots(r, frames=5)
    ax = fig.axes[0]
    assert [t.get_text().strip() for t in ax.texts] == [f"{v:.2g} s" for v in np.linspace(0, r.T, 5)]
    assert any(lab.startswith("goal (t = 2 s") for lab in _labels(ax))
    goal = r.problem.arm.ee_position(np.array(r.problem.goal.theta))
    assert _inside(ax, [goal[0]], [goal[1]])


def test_the_sweep_summary_axes_carry_units():
    r = solve(preset("torque", N=20), starts=1)
    rows = [{"vary_T": 2.0, "status": "optimal", "objective": r.objective,
             "problem": json.dumps({"objective": "energy", "control": "torque"})}]
    ax = pl.plot_sweep(rows, ["T"]).axes[0]
    assert ax.get_xlabel() == "T [s]" and ax.get_ylabel() == "J = (1/N) Σ‖u_k‖² [(N·m)²]"


@pytest.mark.parametrize("span", [(0.5, 0.9), (0.02, 3.0)])
def test_bench_panels_label_a_decade_even_within_one(span):
    from scp_arm.outputs.bench import BenchRow

    rows = [BenchRow("torque", n, t, math.nan, 2 * t, 2 * t, 5, 1.0, 1.0, 3) for n, t in zip((50, 100), span)]
    ax = pl.plot_bench(rows).axes[0]
    lo, hi = ax.get_ylim()
    assert any(lo <= t <= hi for t in ax.get_yticks())
    assert "\n" in ax.get_title()  # two lines: the row, then the ratio (no overlap with the next panel)


@pytest.mark.slow
def test_the_front_says_whether_its_points_are_global():
    from scp_arm import pareto_front

    front = pareto_front(preset("accel", N=20, constraints=Constraints(amax=10.0)), points=3)
    assert _labels(pl.plot_pareto(front).axes[0])[0] == "minimum energy J(T) (global: one convex QP each)"
    torque = pareto_front(preset("torque", N=16, constraints=Constraints(tau_max=40.0)), points=2, starts=1)
    assert _labels(pl.plot_pareto(torque).axes[0])[0] == "lowest J(T) found (local optima)"
