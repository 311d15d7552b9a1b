"""The acceleration-controlled minimum-energy QP against its closed form (scp_arm/docs/problem.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scp_arm import Constraints, JointBC, Status, preset, solve, solve_accel
from scp_arm.methods.accel_qp import AccelQP, QPSettings

DELTA = np.array([0.9, 1.4])  # θf − θ0 of the preset
T = 2.0


def closed_form(n: int, delta: np.ndarray = DELTA, horizon: float = T) -> tuple[np.ndarray, float]:
    """u_k = 6Δ(N − 1 − 2k)/(h² N (N² − 1)),  J*_N = 12‖Δ‖²/T⁴ · N²/(N² − 1)."""
    h = horizon / n
    k = np.arange(n)
    u = 6.0 * delta[None, :] * (n - 1 - 2 * k)[:, None] / (h * h * n * (n * n - 1))
    return u, 12.0 * float(delta @ delta) / horizon**4 * n * n / (n * n - 1)


def test_continuous_limit_value():
    assert 12.0 * float(DELTA @ DELTA) / T**4 == pytest.approx(2.0775, abs=1e-15)
    assert closed_form(100)[1] == pytest.approx(2.0777077707770777, rel=1e-15)


@pytest.mark.parametrize("solver,tol", [("clarabel", 1e-8), ("osqp", 1e-6)])
@pytest.mark.parametrize("n", [2, 3, 10, 50, 100, 200])
def test_qp_equals_closed_form(n, solver, tol):
    r = solve_accel(N=n, solver=solver)
    u_star, j_star = closed_form(n)
    assert r.status is Status.OPTIMAL, r.message
    assert r.objective == pytest.approx(j_star, rel=tol)
    np.testing.assert_allclose(r.u, u_star, rtol=0, atol=tol * np.abs(u_star).max())
    assert r.verification.max_dynamics_defect <= 1e-8
    assert r.verification.max_constraint_violation <= 1e-8


def test_objective_approaches_the_continuous_limit():
    j = [solve_accel(N=n).objective for n in (10, 100, 1000)]
    gaps = np.array(j) - 2.0775
    np.testing.assert_allclose(gaps, [2.0775 / (n * n - 1) for n in (10, 100, 1000)], rtol=1e-6)


def test_qp_is_checked_convex_when_built():
    qp = AccelQP(preset("accel", N=20))
    assert qp.cvx.is_dcp() and qp.cvx.is_qp() and qp.cvx.is_dpp()


def test_verification_simulates_the_controls_in_continuous_time():
    r = solve_accel(N=40)
    v = r.verification
    # the ZOH discretisation of the double integrator is exact: the flow agrees to round-off
    assert v.max_flow_defect < 1e-10
    assert v.open_loop_drift < 1e-9 and v.open_loop_final_error < 1e-9
    assert v.max_refined_violation == 0.0
    assert set(v.violations) == {"theta2", "start", "goal"}


def test_resolve_with_new_boundary_conditions_reuses_the_problem():
    qp = AccelQP(preset("accel", N=60))
    first = qp.solve()
    start, goal = JointBC((-0.3, 0.2), label="theta0"), JointBC((0.4, -1.0), label="thetaf")
    second = qp.solve(start=start, goal=goal)
    u_star, j_star = closed_form(60, np.array([0.7, -1.2]))
    assert second.objective == pytest.approx(j_star, rel=1e-8)
    np.testing.assert_allclose(second.u, u_star, atol=1e-8 * np.abs(u_star).max())
    np.testing.assert_allclose(second.x[0], start.state, atol=1e-9)
    assert 0.0 < second.solve_time_s and math.isfinite(first.solve_time_s)  # measured, both ways
    assert first.objective == pytest.approx(closed_form(60)[1], rel=1e-8)


def test_active_theta2_bound_is_respected():
    # start at θ2 = 2.9 moving up at 2 rad/s: the unconstrained optimum would overshoot π − 0.1
    bc0 = JointBC((0.0, 2.9), (0.0, 2.0), label="theta0")
    bcf = JointBC((0.0, 2.5), label="thetaf")
    free = solve(preset("accel", N=80, start=bc0, goal=bcf, constraints=Constraints(theta2_margin=None)))
    r = solve(preset("accel", N=80, start=bc0, goal=bcf))
    hi = math.pi - 0.1
    assert free.x[:, 1].max() > hi + 1e-3
    assert r.status is Status.OPTIMAL
    assert r.x[:, 1].max() == pytest.approx(hi, abs=1e-7)
    assert r.verification.violations["theta2"] <= 1e-8
    assert r.objective > free.objective


def test_acceleration_limit_active_and_feasible():
    t_min = 2 * math.sqrt(1.4 / 2.0)  # joint 2 with amax = 2
    r = solve(preset("accel", N=100, T=1.02 * t_min, constraints=Constraints(amax=(2.0, 2.0))))
    assert r.status is Status.OPTIMAL
    assert np.abs(r.u).max() == pytest.approx(2.0, abs=1e-7)
    assert r.verification.violations["amax"] <= 1e-8


def test_bang_bang_time_is_infeasible_on_an_odd_grid():
    # T equal to the bang-bang minimum: the switch at T/2 falls inside an interval when N is odd
    t_min = 2 * math.sqrt(1.4 / 2.0)
    r = solve(preset("accel", N=11, T=t_min, constraints=Constraints(amax=(2.0, 2.0))))
    assert r.status is Status.INFEASIBLE
    assert "infeasible" in r.message
    even = solve(preset("accel", N=12, T=t_min, constraints=Constraints(amax=(2.0, 2.0))))
    assert even.status is Status.OPTIMAL
    np.testing.assert_allclose(np.abs(even.u[:, 1]), 2.0, atol=1e-6)


def test_solver_failure_is_a_status_not_optimal():
    # a structure no other test compiles: OSQP warm-starts from the structure's last solution
    qp = AccelQP(preset("accel", N=103), QPSettings(osqp_max_iter=10))
    r = qp.solve(solver="osqp", structured=False)  # (the QP itself: no closed form first)
    assert r.status is Status.SOLVER_ERROR
    assert "osqp" in r.message


def test_nonconvex_variants_go_to_scp_and_inactive_ground_changes_nothing():
    # the default move never comes near the ground: SCP must return the QP optimum
    r = solve(preset("accel", N=50, constraints=Constraints(ground=True)), starts=1)
    assert r.status is Status.OPTIMAL and r.method == "scp"
    assert r.objective == pytest.approx(closed_form(50)[1], rel=1e-9)
    assert r.verification.violations["ground_ee"] == 0.0
    # torque limits under acceleration control are nonconvex (τ = Mθ̈ + c + g): SCP, and they hold
    r = solve(preset("accel", N=40, constraints=Constraints(tau_max=25.0)), starts=1)
    assert r.status is Status.OPTIMAL and r.method == "scp"
    assert r.verification.violations["tau_max"] <= 1e-8
    assert "torque limits" in " ".join(r.nonconvex_parts)


@pytest.mark.parametrize("n", [2, 3, 10, 100])
def test_guess_in_closed_form_is_the_qp_optimum(n):
    # the SCP guess skips the QP when no inequality binds: min-norm solution of the end-state equations
    from scp_arm.methods.guesses import min_energy_closed_form

    x, u = min_energy_closed_form(preset("accel", N=n))
    np.testing.assert_allclose(u, closed_form(n)[0], rtol=0, atol=1e-10 * np.abs(u).max())
    qp = AccelQP(preset("accel", N=n)).solve(verify_continuous=False)
    np.testing.assert_allclose(x, qp.x, atol=1e-9)


def test_guess_in_closed_form_declines_when_a_bound_binds():
    from scp_arm.methods.guesses import initial_guess, min_energy_closed_form

    # moving towards the θ2 limit at 2 rad/s, the unconstrained optimum overshoots it
    p = preset("accel", N=40, start=JointBC((0.1, math.pi - 0.2), (0.0, 2.0), label="theta0"),
               goal=JointBC((0.5, math.pi - 0.3), label="thetaf"))
    assert min_energy_closed_form(p) is None
    x = initial_guess(p).x
    assert x[:, 1].max() <= math.pi - 0.1 + 1e-8  # the QP was solved, with the bound


@pytest.mark.parametrize("n", [5000, 20000, 100000])
def test_large_grids_meet_the_closed_form_exactly(n):
    # issue 33 #8: N = 5000 was exit 3 (defect 5.4e-8), N = 20000 defect 1.5e-4 through CVXPY; the
    # closed form where no inequality binds is O(N), and its KKT check too
    r = solve(preset("accel", N=n))
    assert r.status is Status.OPTIMAL and r.solver == "closed form"
    assert r.objective == pytest.approx(closed_form(n)[1], rel=1e-12)
    v = r.verification
    assert v.max_dynamics_defect < 1e-12 and v.kkt_residual < 1e-10 and v.max_flow_defect < 1e-12


def test_the_closed_form_is_the_qp_optimum_and_gives_way_when_a_bound_binds():
    problem = preset("accel", N=40)
    fast, qp = AccelQP(problem).solve(), AccelQP(problem).solve(structured=False)
    assert fast.solver == "closed form" and qp.solver == "clarabel"
    assert fast.objective == pytest.approx(qp.objective, rel=1e-12) and np.allclose(fast.x, qp.x, atol=1e-9)
    peak = float(np.max(np.abs(fast.u)))
    bound = preset("accel", N=40, constraints=Constraints(amax=0.95 * peak))
    r = AccelQP(bound).solve()
    assert r.status is Status.OPTIMAL and r.solver == "clarabel"  # the closed form breaks |θ̈| <= 2.2


def test_the_structured_kkt_check_refuses_a_feasible_point_that_is_not_optimal():
    from scp_arm.problem.transcription import double_integrator_rollout
    from scp_arm.results.verify import verify

    r = solve(preset("accel", N=50))
    p, n, h = r.problem, r.problem.N, r.problem.h
    k = np.arange(n)
    G = np.stack([np.full(n, h), h * h * (n - k - 0.5)])
    d = np.random.default_rng(0).standard_normal((n, 2))
    d -= G.T @ np.linalg.lstsq(G.T, d, rcond=None)[0]  # along the null space of the end-state map
    u = r.u + 1e-3 * d
    x = double_integrator_rollout(np.array(p.start.theta), np.array(p.start.dtheta), u, h)
    v = verify(p, x, u, p.T, continuous=False)
    assert v.feasible and v.kkt_residual > 1e-4 and not v.passed
