"""A newcomer's first hour (issue 34): answers that say what they are, a Python API that round
trips and samples exactly, warnings a user can filter, help that states defaults, documents
reachable from the installed package."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from matplotlib.figure import Figure

from scp_arm import AccuracyWarning, preset, solve
from scp_arm.cli import main
from scp_arm.results.result import optimality_tag


@pytest.mark.parametrize(("optimality", "tag"), [
    ("local (best of 121 starts)", "local: best of 121 starts"), ("local (one start)", "local: one start"),
    ("global (convex QP)", "global: convex QP"),
    ("global (certified: T attains the lower bound)", "global: certified"),
    ("local (best over 2 IK combinations; per combination local (best of 84 starts))",
     "local: best over 2 IK combinations"),
])
def test_the_summary_line_says_what_an_optimum_is(optimality, tag):
    assert optimality_tag(optimality) == tag


def test_summary_lines_name_the_problem_solved_and_its_optimality():
    one = solve(preset("torque", N=20), starts=1)
    assert one.summary().startswith("torque: optimal (local: one start)  J = ")
    accel = solve(preset("accel", N=20))
    assert accel.summary().startswith("accel: optimal (global: convex QP)  J = ")
    flipped = solve(preset("accel", N=20, control="torque"), starts=1)
    assert flipped.name == "accel (torque control)" and flipped.summary().startswith("accel (torque control): ")
    energy = solve(preset("time", N=20, objective="energy"))
    assert energy.name == "time (minimum energy)"


def test_sample_is_the_node_at_a_node_and_a_scalar_gives_one_state():
    for name in ("torque", "accel"):
        r = solve(preset(name, N=37, T=2.3), starts=1)  # h = T/N is not a binary fraction
        assert np.array_equal(r.sample(r.t), r.x)
        assert r.sample(float(r.t[5])).shape == (4,) and np.array_equal(r.sample(float(r.t[5])), r.x[5])
        assert np.array_equal(r.sample_controls(r.t[:-1]), r.u) and np.array_equal(r.sample_controls(r.T), r.u[-1])
        mid = 0.5 * (r.t[3] + r.t[4])
        assert np.array_equal(r.sample_controls(mid), r.u[3]) and r.sample_controls([mid, mid]).shape == (2, 2)


def test_a_raw_grid_optimum_that_is_not_the_arms_motion_warns_with_a_category():
    raw = preset("torque", N=40).replace(flow_tol=None)
    with pytest.warns(AccuracyWarning, match="the integrator's motion, not the arm's"):
        solve(raw, starts=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the default (resolved) problem does not warn
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        solve(preset("torque", N=20), starts=1)


def test_plot_helpers_leave_the_callers_figure_title_alone():
    from scp_arm.outputs.plotting import plot_convergence, plot_trajectory, trajectory_panels

    r = solve(preset("torque", N=20), starts=1)
    fig = Figure()
    fig.suptitle("mine")
    plot_trajectory(r, ax=fig.subplots(trajectory_panels(r.problem), 1))
    assert fig.get_suptitle() == "mine"
    fig2 = Figure()
    fig2.suptitle("mine too")
    plot_convergence(r, ax=fig2.subplots(3, 1))
    assert fig2.get_suptitle() == "mine too"


def test_help_states_the_defaults_and_every_flag_has_help(capsys):
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    text = capsys.readouterr().out
    assert "(default: clarabel)" in text and "defaults to the preset's value" in text
    assert "joint accelerations θ̈ or the" in text and "minimum energy" in text
    from scp_arm.cli.parser import build_parser

    for sub in build_parser()._subparsers._group_actions[0].choices.values():  # type: ignore[union-attr]
        for action in sub._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"{sub.prog} {action.option_strings}"


def test_the_documents_come_with_the_package(capsys):
    for topic, head in (("problem", "# The problem, in our own words"), ("search", "# The global search"),
                        ("tracking", "# Following a motion")):
        assert main(["docs", topic]) == 0
        assert capsys.readouterr().out.startswith(head)


@pytest.mark.parametrize(("args", "match"), [
    (["solve", "torque", "--single-start", "--starts", "3"], "is --starts 1: give one of the two"),
    (["solve", "accel", "--convergence-plot", "c.png"], "applies to problems solved by SCP"),
])
def test_flags_that_cannot_both_hold_are_refused(tmp_path, monkeypatch, capsys, args, match):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    assert match in capsys.readouterr().err and not (tmp_path / "c.png").exists()


def test_a_missing_optional_dependency_names_the_package_to_install():
    from scp_arm import MissingDependencyError

    e = MissingDependencyError("scp-arm bench", "CasADi", "bench")
    assert str(e) == "scp-arm bench needs CasADi: pip install 'scp_arm[bench]'" and isinstance(e, ImportError)
