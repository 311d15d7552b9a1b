"""The time-varying LQR along a returned motion and the motion run on the arm (issue 35): the
Riccati recursion against scipy's stationary solution, the linear closed loop against the
recursion's prediction, the gains' Jacobians against the engine's, the open-loop run against the
verification's own drift, and bad input refused."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from scp_arm import Arm, InvalidParameterError, Status, preset, simulate, solve
from scp_arm.problem.nlp import build_nlp
from scp_arm.results.tracking import ANGLE_TOL, RATE_TOL, default_weights, riccati


@pytest.fixture(scope="module")
def torque20():
    return solve(preset("torque", N=20), starts=1)


@pytest.fixture(scope="module")
def accel():
    return solve(preset("accel", N=40))


def test_riccati_on_a_long_horizon_converges_to_the_stationary_gains():
    rng = np.random.default_rng(3)
    a = np.eye(4) + 0.05 * rng.standard_normal((4, 4))
    b = 0.1 * rng.standard_normal((4, 2))
    q, r = np.diag([3.0, 2.0, 1.0, 0.5]), np.diag([0.7, 1.3])
    n = 2000
    K, P = riccati(np.repeat(a[None], n, 0), np.repeat(b[None], n, 0), q, r, np.zeros((4, 4)))
    p_inf = solve_discrete_are(a, b, q, r)
    k_inf = np.linalg.solve(r + b.T @ p_inf @ b, b.T @ p_inf @ a)
    assert np.allclose(P[0], p_inf, rtol=1e-9, atol=1e-9)
    assert np.allclose(K[0], k_inf, rtol=1e-9, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(P[0]) > 0) and np.allclose(P, np.swapaxes(P, 1, 2))


def test_the_double_integrators_gains_use_its_closed_form_zoh(accel):
    c = accel.tracking()
    h = accel.T / accel.N
    a = np.block([[np.eye(2), h * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
    b = np.vstack([0.5 * h * h * np.eye(2), h * np.eye(2)])
    assert np.allclose(c.A, a, atol=1e-15) and np.allclose(c.B, b, atol=1e-15)


def test_the_linear_closed_loop_error_decays_as_the_recursion_predicts(accel):
    # θ̈ = u is exactly linear: the node errors of the closed loop are ∏ (A_k − B_k K_k) e_0
    c = accel.tracking()
    e0 = np.array([0.02, -0.01, 0.05, 0.0])
    run = simulate(accel, c, x0=accel.x[0] + e0)
    predicted = [e0]
    for m in c.closed_loop():
        predicted.append(m @ predicted[-1])
    assert np.allclose(run.x - accel.x, np.array(predicted), rtol=1e-9, atol=1e-12)
    assert run.final_error < 1e-3 * np.max(np.abs(e0))


def test_the_tracking_jacobians_are_the_engines(torque20):
    # the resolved grid's own exact Jacobians (per-interval substeps), not finite differences
    c = torque20.tracking()
    nlp = build_nlp(torque20.problem)
    _, fx, fu, _ = nlp.dynamics(torque20.x[:-1], torque20.u, np.zeros(0))
    assert np.allclose(c.A, fx, rtol=1e-12, atol=1e-12) and np.allclose(c.B, fu, rtol=1e-12, atol=1e-12)


def test_open_loop_on_the_nominal_arm_reproduces_the_verifications_drift(torque20):
    # the open loop amplifies every integration error (the motion is a knife edge): against an
    # independent DOP853 at rtol 1e-13 to 1e-4 relative, against the verification's own RK4
    # estimate to 1 % (its figure is good to ~0.5 % here)
    from scipy.integrate import solve_ivp

    v = torque20.verification
    run = simulate(torque20)
    assert not run.closed_loop and np.array_equal(run.u, torque20.u)
    model, h, x = torque20.problem.model, torque20.T / torque20.N, torque20.x[0]
    ref = [x]
    for uk in torque20.u:
        x = solve_ivp(lambda _t, y, uk=uk: model.f(y, uk), (0.0, h), x, method="DOP853", rtol=1e-13,
                      atol=1e-14).y[:, -1]
        ref.append(x)
    drift = np.max(np.abs(np.array(ref) - torque20.x), axis=1)
    # its first interval is the exact flow from node 0: the verification's flow defect of that interval
    assert drift[1] <= v.max_flow_defect * (1 + 1e-6)
    assert float(np.max(np.abs(run.x[1] - torque20.x[1]))) == pytest.approx(drift[1], rel=1e-6, abs=1e-12)
    assert run.final_angle_error <= run.final_error
    assert run.max_deviation == pytest.approx(np.max(drift), rel=1e-4)
    assert run.final_error == pytest.approx(drift[-1], rel=1e-4)
    assert run.max_deviation == pytest.approx(v.open_loop_drift, rel=1e-2)
    assert run.objective == pytest.approx(torque20.objective, rel=1e-14)


def test_the_closed_loop_arrives_from_a_start_error_and_holds_the_nominal(torque20):
    c = torque20.tracking()
    assert simulate(torque20, c).final_error < 1e-6
    off = simulate(torque20, c, x0=torque20.x[0] + [0.01, 0.01, 0, 0])
    assert off.final_error < 1e-4 < simulate(torque20, x0=torque20.x[0] + [0.01, 0.01, 0, 0]).final_error


def test_default_weights_follow_brysons_rule_in_the_problems_units(torque20):
    q, r, qf = default_weights(torque20.u)
    assert np.allclose(np.diag(q), [ANGLE_TOL**-2] * 2 + [RATE_TOL**-2] * 2)
    assert np.allclose(np.diag(r) * np.max(np.abs(torque20.u), axis=0) ** 2, 1.0) and np.allclose(qf, 10 * q)


def test_saturation_applies_the_problems_torque_limit():
    r = solve(preset("torque", N=20, constraints=preset("torque").constraints.__class__(tau_max=30.0)), starts=1)
    assert r.status is Status.OPTIMAL
    run = simulate(r, r.tracking(R=1e-8), x0=r.x[0] + [0.3, -0.3, 0, 0])
    assert np.max(np.abs(run.u)) <= 30.0 + 1e-12 and run.saturated > 0


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(Q=-np.eye(4)), "Q = 'smallest eigenvalue -1' is invalid: must be positive semidefinite"),
    (dict(Q=np.ones((3, 3))), r"Q = 'shape \(3, 3\)' is invalid"),
    (dict(R=np.zeros(2)), "R = 'smallest eigenvalue 0' is invalid: must be positive definite"),
    (dict(R=[[1.0, 2.0], [0.0, 1.0]]), "R = 'not symmetric' is invalid"),
    (dict(Qf=[math.nan] * 4), "Qf = 'non-finite entries' is invalid"),
])
def test_bad_weights_are_refused_by_name(torque20, kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        torque20.tracking(**kwargs)


def test_a_result_that_is_not_optimal_is_not_tracked(torque20):
    stopped = replace(torque20, status=Status.MAX_ITERATIONS)
    with pytest.raises(InvalidParameterError, match="must be optimal to be tracked"):
        stopped.tracking()


def test_simulate_refuses_what_it_cannot_run(torque20, accel):
    c = torque20.tracking()
    with pytest.raises(InvalidParameterError, match="controller"):
        simulate(accel, c)
    with pytest.raises(InvalidParameterError, match="x0"):
        simulate(torque20, c, x0=[0.0, 0.0])
    with pytest.raises(InvalidParameterError, match="torque_noise"):
        simulate(torque20, c, torque_noise=-0.1)
    with pytest.raises(InvalidParameterError, match="arm"):
        simulate(accel, arm=Arm(m2=1.1))


def test_torque_noise_is_seeded(torque20):
    c = torque20.tracking()
    a, b = (simulate(torque20, c, torque_noise=0.01, seed=4) for _ in range(2))
    other = simulate(torque20, c, torque_noise=0.01, seed=5)
    assert np.array_equal(a.x, b.x) and not np.array_equal(a.x, other.x)


@pytest.mark.slow
def test_the_seeds_best_motion_is_followed_under_the_issues_perturbations():
    # the Done-when of issue 35 on the seed's move (the default answer, N = 100)
    from scp_arm.outputs.following import distribution, given_cases, random_cases, run_cases

    r = solve(preset("torque"))
    c = r.tracking()
    x0 = r.x[0] + [0.01, 0.01, 0, 0]
    assert simulate(r, c).final_error < 1e-6 and simulate(r, c, x0=x0).final_error < 1e-6
    heavy = simulate(r, c, arm=Arm(m2=1.05))
    assert heavy.final_error < 0.02 and heavy.objective <= 1.2 * r.objective
    out = run_cases(r, c, given_cases() + random_cases(100, {"m1": 0.05, "m2": 0.05}, 0.01, 0.01, seed=0))
    d = distribution(out)
    assert d["trials"] == 100 and d["max"] < 0.05
