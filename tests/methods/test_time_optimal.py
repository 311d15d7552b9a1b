"""Free final time: the report's Q3 and a torque-limited variant, with certificates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scp_arm import Constraints, ControlMode, Status, preset, solve, solve_time
from scp_arm.methods.time_optimal import relaxation_optimum, time_lower_bound
from scp_arm.problem.definition import JointBC

T_STAR = 2.0 * math.sqrt(1.4 / 10.0)  # max_i 2√(|Δθ_i|/a_max) = 0.748331477354788 s


def test_lower_bound_is_the_closed_form():
    lb, why = time_lower_bound(preset("time"))
    assert lb == pytest.approx(0.748331477354788, rel=1e-15) and "bang-bang" in why
    # the binding joint changes with the limits: joint 1 alone at amax = (1, 10)
    lb1, _ = time_lower_bound(preset("time", constraints=Constraints(amax=(1.0, 10.0))))
    assert lb1 == pytest.approx(2.0 * math.sqrt(0.9 / 1.0), rel=1e-15)


@pytest.mark.parametrize("n", [50, 100])
def test_q3_is_solved_exactly_on_an_even_grid_with_certificate(n):
    r = solve_time(N=n)
    assert r.status is Status.OPTIMAL, r.message
    assert abs(r.T - T_STAR) <= 1e-7
    assert r.objective == r.T
    cert = r.certificate
    assert cert.lower_bound_s == pytest.approx(T_STAR, rel=1e-15)
    assert 0.0 <= cert.gap_s + 1e-12 and cert.gap_s <= 1e-7
    assert cert.globally_optimal is True
    v = r.verification
    assert v.max_dynamics_defect <= 1e-8 and v.max_constraint_violation <= 1e-8
    # acceleration control is exact: the flow from every node lands on the next node
    assert v.max_flow_defect <= 1e-8
    # the critical joint is bang-bang ±10 with the switch at T/2
    np.testing.assert_allclose(r.u[: n // 2, 1], 10.0, atol=1e-6)
    np.testing.assert_allclose(r.u[n // 2:, 1], -10.0, atol=1e-6)
    # ground constraints hold at every node (inactive on this move)
    assert r.verification.violations["ground_elbow"] == 0.0 and r.verification.violations["ground_ee"] == 0.0


def test_relaxation_optimum_is_the_synchronised_bang_bang_on_the_grid():
    n = 40
    x, u, T = relaxation_optimum(preset("time", N=n))
    assert T == T_STAR
    # joint 2 (Δ = 1.4) binds: ±10 exactly; joint 1 (Δ = 0.9) scaled to 10·0.9/1.4
    np.testing.assert_array_equal(u[:, 1], np.where(np.arange(n) < n // 2, 10.0, -10.0))
    np.testing.assert_allclose(np.abs(u[:, 0]), 10.0 * 0.9 / 1.4, rtol=1e-14)
    # exact ZOH rollout of the double integrator, independently: v += h u, θ += h v + h²/2 u
    h, th, v = T / n, np.array([0.1, 0.5]), np.zeros(2)
    for k in range(n):
        th, v = th + h * v + 0.5 * h * h * u[k], v + h * u[k]
        np.testing.assert_allclose(x[k + 1], np.concatenate([th, v]), atol=1e-13)
    np.testing.assert_allclose(th, [1.0, 1.9], atol=1e-13)
    np.testing.assert_allclose(v, 0.0, atol=1e-13)
    assert relaxation_optimum(preset("time", N=41)) is None  # odd grid: the bound is not attained
    assert relaxation_optimum(preset("time", N=40, control=ControlMode.TORQUE,
                                     constraints=Constraints(tau_max=30.0))) is None


def test_q3_shortcut_and_scp_agree():
    fast = solve_time(N=100)
    assert fast.status is Status.OPTIMAL and fast.iterations == 0 and fast.solver == "relaxation"
    assert fast.T == T_STAR and fast.certificate.globally_optimal is True and fast.optimality.startswith("global")
    assert fast.verification.max_dynamics_defect <= 1e-13
    scp = solve(preset("time", N=100), relaxation_first=False, starts=1)
    assert scp.status is Status.OPTIMAL and scp.method == "scp in dilated time" and scp.iterations > 0
    assert abs(scp.T - fast.T) <= 1e-9


def test_shortcut_declined_when_the_straight_line_hits_the_ground():
    # from the folded-out pose on the ground, the joint-space straight line of the synchronised
    # bang-bang dips the end effector below y = 0: the relaxation's optimum is infeasible,
    # SCP runs — and finds another trajectory at the same bound (joint 1 has slack)
    p = preset("time", N=30, start=JointBC((0.0, 0.0), label="theta0"), goal=JointBC((0.7, -2.0), label="thetaf"))
    x, _u, _ = relaxation_optimum(p)
    assert min(p.arm.ee_position(x[:, :2])[:, 1]) < -1e-3
    r = solve(p, starts=1)
    assert r.status is Status.OPTIMAL and r.method == "scp in dilated time", r.message
    assert r.verification.violations["ground_ee"] <= 1e-8
    lb = time_lower_bound(p)[0]
    assert lb is not None and abs(r.T - lb) <= 1e-9 and r.certificate.globally_optimal is True


def test_odd_grid_cannot_reach_the_bound_and_says_so():
    r = solve_time(N=51)
    assert r.status is Status.OPTIMAL
    cert = r.certificate
    assert cert.gap_s > 1e-6 and cert.globally_optimal is False
    assert r.T > T_STAR






def test_time_optimal_mixed_limits_accel_control():
    # acceleration control with a torque limit (nonconvex stage constraint) and the amax box
    r = solve(preset("time", N=30, constraints=Constraints(theta2_margin=0.01, ground=True, amax=10.0,
                                                          tau_max=25.0)))
    assert r.status is Status.OPTIMAL, r.message
    assert r.verification.violations["tau_max"] <= 1e-8
    assert r.T >= T_STAR - 1e-9
    assert r.certificate.lower_bound_s == pytest.approx(T_STAR)
