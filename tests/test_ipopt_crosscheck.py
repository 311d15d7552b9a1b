"""SCP against CasADi/IPOPT on the same transcription (multiple shooting, one RK4 step per
interval, ZOH torques, same objective and bounds). CasADi is a test peer only."""

from __future__ import annotations

import numpy as np
import pytest

from scp_arm import JointBC, Status, preset, solve
from scp_arm.peers import solve_ipopt
from scp_arm.solve import initial_guess

OBJ_TOL, TRAJ_TOL = 1e-6, 1e-4


def assert_same_optimum(ours, x, u, objective):
    assert abs(ours.objective - objective) <= OBJ_TOL * abs(objective)
    assert np.max(np.abs(ours.x - x)) <= TRAJ_TOL
    assert np.max(np.abs(ours.u - u)) <= TRAJ_TOL * max(1.0, np.abs(u).max())


def test_default_problem_n100_same_optimum_from_the_same_guess():
    problem = preset("torque", N=100)
    x0, u0, _ = initial_guess(problem)
    ours = solve(problem)
    peer = solve_ipopt(problem, x0, u0)
    assert ours.status is Status.OPTIMAL and peer.success
    assert_same_optimum(ours, peer.x, peer.u, peer.objective)
    assert ours.objective == pytest.approx(146.86692917, rel=1e-8)


@pytest.mark.parametrize("n", [50, 100])
def test_default_problem_each_solver_confirms_the_other(n):
    """IPOPT started at our optimum stays there; SCP started at IPOPT's optimum stays there.
    (At N = 50 the two, started cold from the same guess, find different local optima.)"""
    problem = preset("torque", N=n)
    ours = solve(problem)
    assert ours.status is Status.OPTIMAL
    peer_at_ours = solve_ipopt(problem, ours.x, ours.u)
    assert peer_at_ours.success
    assert_same_optimum(ours, peer_at_ours.x, peer_at_ours.u, peer_at_ours.objective)
    x0, u0, _ = initial_guess(problem)
    peer = solve_ipopt(problem, x0, u0)
    ours_at_peer = solve(problem, guess=(peer.x, peer.u))
    assert ours_at_peer.status is Status.OPTIMAL
    assert_same_optimum(ours_at_peer, peer.x, peer.u, peer.objective)


MOVES = [
    ((0.0, 0.0), (0.5, -0.5), 0.1),
    ((-0.5, 1.0), (0.8, 0.2), 0.1),
    ((1.2, -1.0), (0.3, 0.9), 0.1),
    ((0.2, 2.5), (1.0, 2.7), 0.3),  # θ2 near the limit π − 0.3 and pushed onto it
]


@pytest.mark.parametrize("a,b,margin", MOVES)
def test_other_moves_agree_with_ipopt(a, b, margin):
    from scp_arm import Constraints

    problem = preset("torque", N=50, start=JointBC(a, label="theta0"), goal=JointBC(b, label="thetaf"),
                     constraints=Constraints(theta2_margin=margin))
    ours = solve(problem)
    assert ours.status is Status.OPTIMAL, ours.message
    peer = solve_ipopt(problem, ours.x, ours.u)
    assert peer.success
    assert_same_optimum(ours, peer.x, peer.u, peer.objective)
    x0, u0, _ = initial_guess(problem)
    cold = solve_ipopt(problem, x0, u0)
    # report, not gate: which local optimum a cold IPOPT run finds
    print(f"{a}->{b}: SCP {ours.objective:.10g}, IPOPT cold {cold.objective:.10g} ({cold.iterations} it)")


def test_a_move_with_the_theta2_bound_active():
    from scp_arm import Constraints

    problem = preset("torque", N=50, start=JointBC((0.2, 2.5), label="theta0"),
                     goal=JointBC((1.0, 2.7), label="thetaf"), constraints=Constraints(theta2_margin=0.3))
    ours = solve(problem)
    hi = np.pi - 0.3
    assert ours.x[:, 1].max() == pytest.approx(hi, abs=1e-10)
