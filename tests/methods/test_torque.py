"""The torque-controlled minimum-energy move: SCP on RK4 multiple shooting, verified."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scp_arm import Constraints, JointBC, Status, preset, solve, solve_torque


@pytest.fixture(scope="module")
def torque100():
    return solve_torque(starts=1, N=100)


def test_default_torque_problem_is_optimal_and_verified(torque100):
    r = torque100
    assert r.status is Status.OPTIMAL, r.message
    v = r.verification
    assert v.max_dynamics_defect <= 1e-8  # the RK4 transcription is satisfied
    assert v.max_constraint_violation <= 1e-8
    assert v.violations["theta2"] <= 1e-8
    # the θ2 self-collision bound is active on this move (the forearm folds to π − 0.1)
    assert r.x[:, 1].max() == pytest.approx(math.pi - 0.1, abs=1e-9)
    # resolved (the default flow_tol 1e-6): the exact flow from every node lands within 1e-6 of the
    # next; the open-loop simulation of these torques drifts by ~1e-4 rad (the arm is unstable; one
    # RK4 step per interval drifted ~0.3 rad)
    assert v.max_flow_defect <= 1e-6 and r.problem.resolved
    assert v.open_loop_drift < 1e-2
    assert r.iterations <= 30 and len(r.history) >= 1


def test_flow_defect_falls_at_rk4_order_with_substeps():
    flows, drifts = [], []
    for s in (1, 2, 4):
        r = solve_torque(starts=1, N=50, substeps=s, flow_tol=None)  # fixed grids
        assert r.status is Status.OPTIMAL, r.message
        flows.append(r.verification.max_flow_defect)
        drifts.append(r.verification.open_loop_drift)
    ratios = np.array(flows[:-1]) / np.array(flows[1:])
    # per interval the error of s RK4 steps is ~ h^5 / s^4: a factor 16 per doubling
    assert np.all(ratios > 10) and np.all(ratios < 25), ratios
    assert drifts[0] > drifts[1] > drifts[2]


def test_torque_limits_are_respected_when_active():
    r = solve_torque(starts=1, N=50, constraints=Constraints(tau_max=(28.0, 15.0)))
    assert r.status is Status.OPTIMAL, r.message
    assert np.abs(r.u[:, 0]).max() == pytest.approx(28.0, abs=1e-8)
    assert r.verification.violations["tau_max"] <= 1e-8


def test_caller_guess_is_used_and_checked():
    problem = preset("torque", N=20)
    with pytest.raises(Exception, match="guess"):
        solve(problem, guess=(np.zeros((3, 4)), np.zeros((20, 2))))
    r = solve(problem, starts=1)
    again = solve(r.problem, guess=(r.x, r.u))  # on the grid r was resolved on
    assert again.status is Status.OPTIMAL and again.iterations <= 2
    assert again.objective == pytest.approx(r.objective, rel=1e-10)
    also = solve(r.problem, guess=r)  # a Result is a guess too
    assert also.objective == pytest.approx(r.objective, rel=1e-10) and also.initial_guess.startswith("warm")


def test_other_moves_converge_and_verify():
    moves = [((0.0, 0.0), (0.5, -0.5)), ((-0.5, 1.0), (0.8, 0.2)), ((1.2, -1.0), (0.3, 0.9))]
    for a, b in moves:
        r = solve(preset("torque", N=40, start=JointBC(a, label="theta0"), goal=JointBC(b, label="thetaf")), starts=1)
        assert r.status is Status.OPTIMAL, (a, b, r.message)
        assert r.verification.max_dynamics_defect <= 1e-8



def test_torque_limit_the_straight_line_cannot_meet_is_reported_not_hidden():
    # 5 N·m cannot hold the arm against gravity (≈ 20 N·m at the start): from the straight-line
    # guess SCP finds no feasible motion and says so (the search finds a swing that needs no holding)
    r = solve_torque(starts=1, N=40, constraints=Constraints(tau_max=5.0))
    assert r.status in (Status.MAX_ITERATIONS, Status.SOLVER_ERROR)
    assert r.message and r.optimality == ""
