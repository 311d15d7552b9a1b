"""End-effector pose problems: IK compilation, the infeasibility proof, the relaxed problem."""

from __future__ import annotations

import numpy as np
import pytest

from scp_arm import Arm, Constraints, ControlMode, JointBC, PoseBC, Status, preset, solve, solve_ee_pose
from scp_arm.methods.poses import compile_pose

ARM = Arm()


def test_q5_is_infeasible_by_ik_with_the_numbers():
    r = solve_ee_pose()
    assert r.status is Status.INFEASIBLE
    (inf,) = r.infeasibility
    assert inf.end == "goal" and inf.pose == (0.4, 0.4, 1.8)
    np.testing.assert_allclose(sorted(inf.reachable_yaws), [-0.2945, 1.8653], atol=5e-5)
    assert inf.mismatch_rad == pytest.approx(1.8653 - 1.8, abs=5e-5)
    assert r.optimality == "" and r.method == "ik"
    assert "1.8653" in r.message and "-0.2945" in r.message


def test_start_pose_has_exactly_one_branch_on_the_ground():
    opts = compile_pose(ARM, PoseBC(0.8, 0.0, 0.0), "start")
    assert opts.infeasibility is None and len(opts.solutions) == 1
    np.testing.assert_allclose(opts.solutions[0].theta, [0.0, 0.0], atol=1e-7)


def test_unreachable_position_reports_the_distance():
    r = solve(preset("ee-pose", goal=PoseBC(1.0, 0.6, None, label="posef")))
    assert r.status is Status.INFEASIBLE
    assert r.infeasibility[0].distance_m == pytest.approx(np.hypot(1.0, 0.6) - 0.8, rel=1e-12)




@pytest.fixture(scope="module")
def relaxed():
    return solve(preset("ee-pose", N=40, goal=PoseBC(0.4, 0.4, None, label="posef")), starts=3)


def test_relaxed_problem_solves_every_branch_and_returns_the_best(relaxed):
    r = relaxed
    assert r.status is Status.OPTIMAL, r.message
    branches = r.branches
    assert {(b.start_branch, b.goal_branch) for b in branches} == {("straight", "up"), ("straight", "down")}
    objs = [b.objective for b in branches]
    assert all(b.status is Status.OPTIMAL for b in branches)
    assert r.objective == pytest.approx(min(objs), rel=1e-12)
    for b in branches:  # each combination screens its 3 starts on both grids, then solves the best and the direct
        assert {s.guess for s in b.starts if s.stage == "screen"} == {"direct", "folded", "raised"}
        solved = [s for s in b.starts if s.stage == "scp"]  # explored at the search's looser flow_tol ...
        resolved = [s for s in b.starts if s.stage == "resolve"]  # ... and its best resolved to 1e-6
        assert solved[0].guess == "direct" and resolved
        assert b.objective == min(s.objective for s in resolved if s.objective)
        assert b.objective == pytest.approx(min(s.objective for s in solved if s.objective), rel=1e-3)
    assert r.optimality.startswith("local") and r.problem.name == "ee-pose" and not r.problem.joint_space
    # the end effector reaches (0.4, 0.4) and the start is the stretched arm on the ground
    np.testing.assert_allclose(ARM.ee_position(r.x[-1, :2]), [0.4, 0.4], atol=1e-9)
    np.testing.assert_allclose(r.x[0, :2], [0.0, 0.0], atol=1e-9)
    assert r.verification.violations["ground_ee"] <= 1e-8 and r.verification.violations["ground_elbow"] <= 1e-8
    assert r.verification.max_dynamics_defect <= 1e-8
    assert {b.goal_branch: b.path_class for b in branches} == {
        "up": "forearm folded against the θ2 limit, end effector on the ground",
        "down": "forearm folded against the θ2 limit, end effector on the ground"}
    # the three starts alone (every one solved by SCP) end at 249.92 on the "up" branch; the screen
    # ranks a path from "raised" on the finer grid that the SCP refines to a better optimum
    up = next(b for b in branches if b.goal_branch == "up")
    assert up.objective < 240.0
    # the continuous-time figures are computed for the returned trajectory (only for it)
    assert 0.0 < r.verification.max_flow_defect < 1e-2 and np.isfinite(r.verification.open_loop_drift)


def test_single_start_tries_one_guess_per_branch_and_finds_the_same_optimum(relaxed):
    one = solve(preset("ee-pose", N=40, goal=PoseBC(0.4, 0.4, None, label="posef")), starts=1)
    assert one.status is Status.OPTIMAL
    assert all([s.guess for s in b.starts] == ["direct"] for b in one.branches)
    assert one.objective == pytest.approx(relaxed.objective, rel=1e-7)  # each resolved on a grid of its own


def test_single_start_branches_side_by_side_give_the_serial_answer():
    # one local solve per IK combination: the combinations run on worker processes (jobs 2)
    # or one after the other (jobs 1), with the same branches, objectives and trajectory
    problem = preset("ee-pose", N=30, goal=PoseBC(0.4, 0.4, None, label="posef"))
    serial = solve(problem, starts=1, jobs=1, verify_continuous=False)
    side = solve(problem, starts=1, jobs=2, verify_continuous=False)
    assert serial.status is Status.OPTIMAL and side.status is Status.OPTIMAL
    assert [(b.goal_branch, b.objective) for b in side.branches] == [(b.goal_branch, b.objective)
                                                                      for b in serial.branches]
    assert len(side.branches) == 2 and side.branches[0].objective != side.branches[1].objective
    np.testing.assert_array_equal(side.x, serial.x)


def test_accel_min_energy_between_two_poses_is_a_qp_per_branch():
    r = solve(preset("accel", N=30, start=PoseBC(0.5, 0.3, None, label="pose0"),
                     goal=PoseBC(-0.2, 0.5, None, label="posef")))
    assert r.status is Status.OPTIMAL
    assert len(r.branches) == 4
    assert all([s.guess for s in b.starts] == ["qp"] for b in r.branches)  # convex: one QP is global
    assert r.optimality.startswith("global")
    np.testing.assert_allclose(ARM.ee_position(r.x[0, :2]), [0.5, 0.3], atol=1e-9)
    np.testing.assert_allclose(ARM.ee_position(r.x[-1, :2]), [-0.2, 0.5], atol=1e-9)


def test_pose_with_yaw_picks_the_matching_branch():
    down = compile_pose(ARM, PoseBC(0.4, 0.4, None), "goal").solutions[1]
    r = solve(preset("accel", N=20, start=PoseBC(0.5, 0.3, None, label="pose0"),
                     goal=PoseBC(0.4, 0.4, down.yaw, label="posef")))
    assert r.status is Status.OPTIMAL
    assert {b.goal_branch for b in r.branches} == {down.elbow}
    assert ARM.fk(r.x[-1, :2])[2] == pytest.approx(down.yaw, abs=1e-9)


def test_branch_violating_a_bound_is_reported_not_solved():
    # a goal below the ground in one branch: that IK combination is infeasible at its end
    r = solve(preset("accel", N=20, control=ControlMode.ACCEL, start=PoseBC(0.6, 0.2, None, label="pose0"),
                     goal=PoseBC(0.55, 0.05, None, label="posef"), constraints=Constraints(ground=True)))
    statuses = {b.goal_branch: b.status for b in r.branches}
    assert Status.INFEASIBLE in statuses.values() and r.status is Status.OPTIMAL
    assert any("violates a constraint" in b.reason for b in r.branches)


def test_up_branch_on_a_long_grid_converges_in_few_convex_solves():
    # The up branch's optimum rides the θ2 limit over an arc, touching it at some nodes and staying
    # 1e-5…1e-4 below at others; the set of touching nodes changes from one QP to the next. With the
    # held bounds augmented in the convexified Hessian (or the cost Hessian) the SCP took 46 convex
    # solves at N = 800, converging linearly (ratio ≈ 0.7); with only the active ground rows
    # augmented at a larger ρ (Finsler's threshold grows with N), 8.
    problem = preset("ee-pose", N=800, goal=PoseBC(0.4, 0.4, None, label="posef"))
    start, goal = compile_pose(ARM, problem.start, "start"), compile_pose(ARM, problem.goal, "goal")
    (s,) = start.solutions
    up = next(g for g in goal.solutions if g.elbow == "up")
    sub = problem.replace(start=JointBC(s.theta, label="theta0"), goal=JointBC(up.theta, label="thetaf"))
    r = solve(sub, starts=1, verify_continuous=False)
    assert r.status is Status.OPTIMAL
    assert r.iterations <= 10
    assert r.objective == pytest.approx(249.2286517, rel=1e-8)
    # the forearm against its limit (π − 0.1) over an arc, the elbow touching the ground
    assert np.max(r.x[:, 1]) == pytest.approx(np.pi - 0.1, abs=1e-9)
    assert np.sum(np.pi - 0.1 - r.x[:, 1] < 1e-3) > 200


def test_single_start_branches_run_serially_on_short_grids_unless_jobs_are_given(monkeypatch):
    # below POSE_SIDE_BY_SIDE_MIN_N forking workers costs more than it saves: no pool is made by
    # default; jobs = 2 still runs the combinations side by side, with the same answer
    import scp_arm.executors as ex
    from scp_arm.solve import POSE_SIDE_BY_SIDE_MIN_N

    problem = preset("ee-pose", N=30, goal=PoseBC(0.4, 0.4, None, label="posef"))
    assert problem.N < POSE_SIDE_BY_SIDE_MIN_N
    made = []
    real_pool = ex._pool
    monkeypatch.setattr(ex, "_pool", lambda *a: made.append(a) or real_pool(*a))
    default = solve(problem, starts=1, verify_continuous=False)
    assert made == [] and default.status is Status.OPTIMAL
    side = solve(problem, starts=1, jobs=2, verify_continuous=False)
    assert len(made) == 1
    np.testing.assert_array_equal(side.x, default.x)
