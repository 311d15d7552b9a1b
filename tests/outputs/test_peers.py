"""SCP against CasADi/IPOPT on the same transcription (multiple shooting, one RK4 step per
interval, ZOH torques, same objective and bounds: the raw grid, ``flow_tol=None``). CasADi is a
test peer only."""

from __future__ import annotations

import numpy as np
import pytest

from scp_arm import Constraints, ControlMode, JointBC, Status, preset, solve
from scp_arm.methods.guesses import initial_guess

pytest.importorskip("casadi")
from scp_arm.outputs.peers import solve_ipopt

pytestmark = pytest.mark.peer

OBJ_TOL, TRAJ_TOL = 1e-6, 1e-4
MOVES = [
    ((0.0, 0.0), (0.5, -0.5), 0.1),
    ((-0.5, 1.0), (0.8, 0.2), 0.1),
    ((1.2, -1.0), (0.3, 0.9), 0.1),
    ((0.2, 2.5), (1.0, 2.7), 0.3),  # θ2 near the limit π − 0.3 and pushed onto it
]


def assert_same_optimum(ours, x, u, objective):
    assert abs(ours.objective - objective) <= OBJ_TOL * abs(objective)
    assert np.max(np.abs(ours.x - x)) <= TRAJ_TOL
    assert np.max(np.abs(ours.u - u)) <= TRAJ_TOL * max(1.0, np.abs(u).max())


def test_default_problem_n100_same_optimum_from_the_same_guess():
    problem = preset("torque", N=100).replace(flow_tol=None)
    g = initial_guess(problem)
    x0, u0 = g.x, g.u
    ours = solve(problem, starts=1)
    peer = solve_ipopt(problem, x0, u0)
    assert ours.status is Status.OPTIMAL and peer.success
    assert_same_optimum(ours, peer.x, peer.u, peer.objective)
    assert ours.objective == pytest.approx(146.86692917, rel=1e-8)


@pytest.mark.parametrize("n", [50, 100])
def test_default_problem_each_solver_confirms_the_other(n):
    """IPOPT started at our optimum stays there; SCP started at IPOPT's optimum stays there.
    (At N = 50 the two, started cold from the same guess, find different local optima.)"""
    problem = preset("torque", N=n).replace(flow_tol=None)
    ours = solve(problem, starts=1)
    assert ours.status is Status.OPTIMAL
    peer_at_ours = solve_ipopt(problem, ours.x, ours.u)
    assert peer_at_ours.success
    assert_same_optimum(ours, peer_at_ours.x, peer_at_ours.u, peer_at_ours.objective)
    g = initial_guess(problem)
    x0, u0 = g.x, g.u
    peer = solve_ipopt(problem, x0, u0)
    ours_at_peer = solve(problem, guess=(peer.x, peer.u))
    assert ours_at_peer.status is Status.OPTIMAL
    assert_same_optimum(ours_at_peer, peer.x, peer.u, peer.objective)


@pytest.mark.parametrize("a,b,margin", MOVES)
def test_other_moves_agree_with_ipopt(a, b, margin):
    problem = preset("torque", N=50, start=JointBC(a, label="theta0"), goal=JointBC(b, label="thetaf"),
                     constraints=Constraints(theta2_margin=margin)).replace(flow_tol=None)
    ours = solve(problem, starts=1)
    assert ours.status is Status.OPTIMAL, ours.message
    peer = solve_ipopt(problem, ours.x, ours.u)
    assert peer.success
    assert_same_optimum(ours, peer.x, peer.u, peer.objective)


def test_a_move_with_the_theta2_bound_active():
    problem = preset("torque", N=50, start=JointBC((0.2, 2.5), label="theta0"),
                     goal=JointBC((1.0, 2.7), label="thetaf"),
                     constraints=Constraints(theta2_margin=0.3)).replace(flow_tol=None)
    ours = solve(problem, starts=1)
    hi = np.pi - 0.3
    assert ours.x[:, 1].max() == pytest.approx(hi, abs=1e-10)



def test_time_optimal_with_torque_limits_against_ipopt():
    problem = preset("time", N=50, control=ControlMode.TORQUE,
                     constraints=Constraints(theta2_margin=0.01, ground=True, tau_max=30.0)).replace(flow_tol=None)
    r = solve(problem, starts=1)
    assert r.status is Status.OPTIMAL, r.message
    assert np.abs(r.u).max() <= 30.0 + 1e-9
    assert r.verification.max_dynamics_defect <= 1e-8
    # verified in continuous time: the exact flow from every node stays close to the next node,
    # and the constraints hold between the nodes up to the discretisation
    assert r.verification.max_flow_defect < 1e-3 and r.verification.max_refined_violation < 1e-2
    assert r.certificate.lower_bound_s is None  # no bound is claimed for torque limits
    # IPOPT warm-started at our point (small bound push and barrier: the point is kept, not pushed inside)
    peer = solve_ipopt(problem, r.x, r.u, T_guess=r.T, options={"bound_push": 1e-9, "bound_frac": 1e-9,
                                                                 "mu_init": 1e-6})
    assert peer.success
    # singular arcs make the optimum flat: SCP stops within a few 1e-6 (relative) of IPOPT's
    assert abs(peer.objective - r.T) <= 1e-5 * r.T
    # and IPOPT's point is a fixed point of SCP to 1e-7
    back = solve(problem.replace(T=peer.objective), guess=(peer.x, peer.u))
    assert back.status is Status.OPTIMAL
    assert abs(back.T - peer.objective) <= 1e-7 * peer.objective



def test_the_sqp_peer_reaches_our_optimum_from_the_same_guess():
    """CasADi's sqpmethod + qrqp (the bench peer of issue 11) on the seed move at N = 50 from our
    default guess ends where our local solve ends (IPOPT, from the same guess, goes elsewhere)."""
    from scp_arm.outputs.peers import IpoptPeer

    problem = preset("torque", N=50).replace(flow_tol=None)
    g = initial_guess(problem)
    ours = solve(problem, starts=1)
    sqp = IpoptPeer(problem, method="sqpmethod").solve(g.x, g.u)
    assert ours.status is Status.OPTIMAL and sqp.success
    assert_same_optimum(ours, sqp.x, sqp.u, sqp.objective)
    with pytest.raises(ValueError, match="method"):
        IpoptPeer(problem, method="snopt")


@pytest.mark.parametrize("n", [50, 100])
def test_the_fatrop_peer_reaches_our_optimum_from_the_same_guess(n):
    """FATROP on the stage-wise form (variables [x0, u0, x1, …], the boundary conditions as bounds)
    solves the same transcription: from our default guess it ends at our local optimum, with the
    boundary conditions met exactly and the dynamics to its tolerance; it refuses what its form
    does not hold (ground, mixed limits, free final time)."""
    from scp_arm.outputs.peers import IpoptPeer
    from scp_arm.problem.transcription import RK4

    problem = preset("torque", N=n).replace(flow_tol=None)
    g = initial_guess(problem)
    ours = solve(problem, starts=1, verify_continuous=False)
    fat = IpoptPeer(problem, method="fatrop").solve(g.x, g.u)
    assert ours.status is Status.OPTIMAL and fat.success
    assert_same_optimum(ours, fat.x, fat.u, fat.objective)
    np.testing.assert_allclose(fat.x[0], problem.start.state, atol=1e-7)  # bounds, met to the
    np.testing.assert_allclose(fat.x[-1], problem.goal.state, atol=1e-7)  # interior point's relaxation
    step = RK4(problem.model, problem.h)
    assert np.abs(step(fat.x[:-1], fat.u) - fat.x[1:]).max() < 1e-8
    assert fat.objective == pytest.approx(np.sum(fat.u**2) / n, rel=1e-12)
    for bad in (problem.replace(constraints=Constraints(ground=True)), preset("time")):
        with pytest.raises(ValueError, match="FATROP"):
            IpoptPeer(bad, method="fatrop")
