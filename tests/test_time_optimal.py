"""Free final time: the report's Q3 and a torque-limited variant, with certificates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scp_arm import Constraints, ControlMode, Status, preset, solve, solve_time
from scp_arm.cli import main
from scp_arm.peers import solve_ipopt
from scp_arm.solve import time_lower_bound

T_STAR = 2.0 * math.sqrt(1.4 / 10.0)  # max_i 2√(|Δθ_i|/a_max) = 0.748331477354788 s


def test_closed_form_value():
    assert T_STAR == pytest.approx(0.748331477, abs=1e-9)
    lb, why = time_lower_bound(preset("time"))
    assert lb == pytest.approx(T_STAR, rel=1e-15) and "bang-bang" in why


@pytest.mark.parametrize("n", [50, 100])
def test_q3_is_solved_exactly_on_an_even_grid_with_certificate(n):
    r = solve_time(N=n)
    assert r.status is Status.OPTIMAL, r.message
    assert abs(r.T - T_STAR) <= 1e-7
    assert r.objective == r.T
    cert = r.extra["certificate"]
    assert cert["lower_bound_s"] == pytest.approx(T_STAR, rel=1e-15)
    assert 0.0 <= cert["gap_s"] + 1e-12 and cert["gap_s"] <= 1e-7
    assert cert["globally_optimal"] is True
    v = r.verification
    assert v.max_dynamics_defect <= 1e-8 and v.max_constraint_violation <= 1e-8
    # acceleration control is exact: the flow from every node lands on the next node
    assert v.max_flow_defect <= 1e-8
    # the critical joint is bang-bang ±10 with the switch at T/2
    np.testing.assert_allclose(r.u[: n // 2, 1], 10.0, atol=1e-6)
    np.testing.assert_allclose(r.u[n // 2:, 1], -10.0, atol=1e-6)
    # ground constraints hold at every node (inactive on this move)
    assert r.verification.violations["ground_elbow"] == 0.0 and r.verification.violations["ground_ee"] == 0.0


def test_odd_grid_cannot_reach_the_bound_and_says_so():
    r = solve_time(N=51)
    assert r.status is Status.OPTIMAL
    cert = r.extra["certificate"]
    assert cert["gap_s"] > 1e-6 and cert["globally_optimal"] is False
    assert r.T > T_STAR


def test_time_optimal_with_torque_limits_against_ipopt():
    problem = preset("time", N=50, control=ControlMode.TORQUE,
                     constraints=Constraints(theta2_margin=0.01, ground=True, tau_max=30.0))
    r = solve(problem)
    assert r.status is Status.OPTIMAL, r.message
    assert np.abs(r.u).max() <= 30.0 + 1e-9
    assert r.verification.max_dynamics_defect <= 1e-8
    # verified in continuous time: the exact flow from every node stays close to the next node,
    # and the constraints hold between the nodes up to the discretisation
    assert r.verification.max_flow_defect < 1e-3 and r.verification.max_refined_violation < 1e-2
    assert r.extra["certificate"]["lower_bound_s"] is None  # no bound is claimed for torque limits
    peer = solve_ipopt(problem, r.x, r.u, T_guess=r.T)
    assert peer.success
    # singular arcs make the optimum flat: SCP stops within a few 1e-6 (relative) of IPOPT's
    assert abs(peer.objective - r.T) <= 1e-5 * r.T
    # and IPOPT's point is a fixed point of SCP to 1e-7
    back = solve(problem.replace(T=peer.objective), guess=(peer.x, peer.u))
    assert back.status is Status.OPTIMAL
    assert abs(back.T - peer.objective) <= 1e-7 * peer.objective


def test_torque_time_preset_needs_a_limit_on_the_cli(capsys):
    assert main(["solve", "time", "--control", "torque"]) == 2
    assert "tau_max" in capsys.readouterr().err


def test_time_optimal_mixed_limits_accel_control():
    # acceleration control with a torque limit (nonconvex stage constraint) and the amax box
    r = solve(preset("time", N=30, constraints=Constraints(theta2_margin=0.01, ground=True, amax=10.0,
                                                          tau_max=25.0)))
    assert r.status is Status.OPTIMAL, r.message
    assert r.verification.violations["tau_max"] <= 1e-8
    assert r.T >= T_STAR - 1e-9
    assert r.extra["certificate"]["lower_bound_s"] == pytest.approx(T_STAR)
