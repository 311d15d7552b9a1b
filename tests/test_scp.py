"""The SCP engine and the torque-controlled minimum-energy move."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import fd_jacobian

from scp_arm import Constraints, JointBC, SCPSettings, Status, preset, solve, solve_torque
from scp_arm.cli import main
from scp_arm.convex import AccelQP
from scp_arm.nlp import build_nlp
from scp_arm.scp import _Pattern, dynamics_hessian, psd_part, solve_scp


@pytest.fixture(scope="module")
def torque100():
    return solve_torque(N=100)


def test_default_torque_problem_is_optimal_and_verified(torque100):
    r = torque100
    assert r.status is Status.OPTIMAL, r.message
    v = r.verification
    assert v.max_dynamics_defect <= 1e-8  # the RK4 transcription is satisfied
    assert v.max_constraint_violation <= 1e-8
    assert v.violations["theta2"] <= 1e-8
    # the θ2 self-collision bound is active on this move (the forearm folds to π − 0.1)
    assert r.x[:, 1].max() == pytest.approx(math.pi - 0.1, abs=1e-9)
    # one RK4 step per interval: the exact flow differs by ~1e-4 per interval and the
    # open-loop simulation of these torques drifts by ~0.3 rad (the arm is unstable)
    assert 1e-5 < v.max_flow_defect < 1e-3
    assert 0.05 < v.open_loop_drift < 1.0
    assert r.iterations <= 30 and len(r.history) >= 1


def test_engine_on_the_linear_model_converges_at_once_to_the_qp_optimum():
    # accel control: the "linearisation" is exact, so SCP must reproduce the QP in 1–2 solves
    problem = preset("accel", N=60)
    qp = AccelQP(problem).solve()
    nlp = build_nlp(problem)
    x0 = np.linspace(problem.start.state, problem.goal.state, 61)
    out = solve_scp(nlp, x0, np.zeros((60, 2)))
    assert out.status == "optimal"
    assert out.iterations <= 2
    assert out.cost == pytest.approx(qp.objective, rel=1e-9)
    np.testing.assert_allclose(out.u, qp.u, atol=1e-7)


def test_flow_defect_falls_at_rk4_order_with_substeps():
    flows, drifts = [], []
    for s in (1, 2, 4):
        r = solve_torque(N=50, substeps=s)
        assert r.status is Status.OPTIMAL, r.message
        flows.append(r.verification.max_flow_defect)
        drifts.append(r.verification.open_loop_drift)
    ratios = np.array(flows[:-1]) / np.array(flows[1:])
    # per interval the error of s RK4 steps is ~ h^5 / s^4: a factor 16 per doubling
    assert np.all(ratios > 10) and np.all(ratios < 25), ratios
    assert drifts[0] > drifts[1] > drifts[2]


def test_impossible_torque_limit_is_reported_not_hidden(capsys):
    # 5 N·m cannot even hold the arm against gravity (≈ 20 N·m at the start)
    rc = main(["solve", "torque", "--N", "40", "--tau-max", "5"])
    assert rc == 3
    err = capsys.readouterr().err
    assert "max_iterations" in err or "solver_error" in err
    r = solve_torque(N=40, constraints=Constraints(tau_max=5.0))
    assert r.status in (Status.MAX_ITERATIONS, Status.SOLVER_ERROR)
    assert r.message and r.status is not Status.OPTIMAL


def test_torque_limits_are_respected_when_active():
    r = solve_torque(N=50, constraints=Constraints(tau_max=(28.0, 15.0)))
    assert r.status is Status.OPTIMAL, r.message
    assert np.abs(r.u[:, 0]).max() == pytest.approx(28.0, abs=1e-8)
    assert r.verification.violations["tau_max"] <= 1e-8


def test_verbose_cli_prints_one_line_per_iteration(tmp_path, capsys):
    png, conv = tmp_path / "t.png", tmp_path / "c.png"
    rc = main(["solve", "torque", "--N", "30", "--verbose", "--plot", str(png), "--convergence-plot", str(conv)])
    assert rc == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()[:3].strip().isdigit() and " J " in ln]
    assert len(lines) >= 2 and "radius" in lines[0]
    assert png.stat().st_size > 10_000 and conv.stat().st_size > 10_000


def test_caller_guess_is_used_and_checked():
    problem = preset("torque", N=20)
    with pytest.raises(Exception, match="guess"):
        solve(problem, guess=(np.zeros((3, 4)), np.zeros((20, 2))))
    r = solve(problem)
    again = solve(problem, guess=(r.x, r.u))
    assert again.status is Status.OPTIMAL and again.iterations <= 2
    assert again.objective == pytest.approx(r.objective, rel=1e-10)


# ------------------------------------------------------------------ engine parts
def test_dynamics_hessian_against_second_differences():
    problem = preset("torque", N=4)
    nlp = build_nlp(problem)
    rng = np.random.default_rng(5)
    x, u, w = rng.normal(size=(4, 4)), rng.normal(size=(4, 2)) * 10, rng.normal(size=(4, 4))
    hess = dynamics_hessian(nlp, x, u, np.zeros(0), w, np.full(6, 1e-7))
    coarse = dynamics_hessian(nlp, x, u, np.zeros(0), w, np.full(6, 1e-4))
    k = 1

    def grad(z):
        xx, uu = x.copy(), u.copy()
        xx[k], uu[k] = z[:4], z[4:]
        _, a, b, _ = nlp.dynamics(xx, uu, np.zeros(0))
        return np.concatenate([w[k] @ a[k], w[k] @ b[k]])

    ref = fd_jacobian(grad, np.concatenate([x[k], u[k]]), eps=1e-5)
    sym = 0.5 * (ref + ref.T)
    np.testing.assert_allclose(hess[k], sym, atol=2e-5 * np.abs(ref).max())
    # forward differences: the error is first order in the step (1e-4 → 1e-7: about 1000× smaller)
    err_fine, err_coarse = np.abs(hess[k] - sym).max(), np.abs(coarse[k] - sym).max()
    assert 100.0 * err_fine < err_coarse < 1e-2 * np.abs(ref).max()


def test_psd_part_is_the_nearest_psd_matrix():
    m = np.array([[[2.0, 0.0], [0.0, -3.0]], [[1.0, 2.0], [2.0, 1.0]]])
    out = psd_part(m)
    np.testing.assert_allclose(out[0], [[2.0, 0.0], [0.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(out[1], [[1.5, 1.5], [1.5, 1.5]], atol=1e-14)
    assert np.all(np.linalg.eigvalsh(out) >= -1e-14)


def test_pattern_sums_duplicates_in_csc_order():
    pat = _Pattern(np.array([0, 2, 0, 1]), np.array([1, 0, 1, 1]), (3, 2))
    pat.fill(np.array([1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_array_equal(pat.matrix.toarray(), [[0.0, 4.0], [0.0, 4.0], [2.0, 0.0]])


def test_settings_reach_the_engine():
    r = solve_torque(N=30, scp_settings=SCPSettings(max_iterations=2, polish=False))
    assert r.status is Status.MAX_ITERATIONS
    assert r.iterations <= 2
    assert "no convergence" in r.message or "stalled" in r.message


def test_other_moves_converge_and_verify():
    moves = [((0.0, 0.0), (0.5, -0.5)), ((-0.5, 1.0), (0.8, 0.2)), ((1.2, -1.0), (0.3, 0.9))]
    for a, b in moves:
        r = solve(preset("torque", N=40, start=JointBC(a, label="theta0"), goal=JointBC(b, label="thetaf")))
        assert r.status is Status.OPTIMAL, (a, b, r.message)
        assert r.verification.max_dynamics_defect <= 1e-8


def test_reduced_hessian_check_is_finsler():
    import scipy.sparse as sp

    from scp_arm.scp import reduced_hessian_positive

    # H = diag(1, −1) is indefinite, but positive on the null space of J = [0, 1]
    h = sp.csc_matrix(np.diag([1.0, -1.0]))
    assert reduced_hessian_positive(h, sp.csc_matrix([[0.0, 1.0]]))
    # ... and not on the null space of J = [1, 0]
    assert not reduced_hessian_positive(h, sp.csc_matrix([[1.0, 0.0]]))
    assert not reduced_hessian_positive(h, sp.csc_matrix((0, 2)), rho=0.0)


@pytest.mark.parametrize("hessian", ["cost", "exact"])
def test_both_qp_hessians_reach_the_same_optimum(hessian, torque100):
    r = solve_torque(N=100, scp_settings=SCPSettings(hessian=hessian))
    assert r.status is Status.OPTIMAL
    assert r.objective == pytest.approx(torque100.objective, rel=1e-10)


def test_inequality_hessian_of_the_ground_constraints_in_closed_form():
    # g = (−l1 sin θ1, −l1 sin θ1 − l2 sin(θ1 + θ2)) ≤ 0: ∇²g1 = l1 sin θ1 e1e1ᵀ,
    # ∇²g2 = l1 sin θ1 e1e1ᵀ + l2 sin(θ1 + θ2) 11ᵀ (in θ; zero in θ̇ and u)
    from scp_arm.scp import inequality_hessian

    problem = preset("torque", N=5, constraints=Constraints(theta2_margin=0.1, ground=True))
    nlp = build_nlp(problem)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1.0, 2.0, size=(6, 4))
    lam = rng.uniform(0.0, 2.0, size=(6, 2))
    hess = inequality_hessian(nlp, x, np.zeros((5, 2)), lam, None, np.full(7, 1e-7))
    arm = problem.arm
    for k in range(5):
        s1, s12 = np.sin(x[k, 0]), np.sin(x[k, 0] + x[k, 1])
        ref = np.zeros((6, 6))
        ref[0, 0] = (lam[k, 0] + lam[k, 1]) * arm.l1 * s1
        ref[:2, :2] += lam[k, 1] * arm.l2 * s12
        np.testing.assert_allclose(hess[k], ref, atol=1e-6)


def test_smaller_qp_variants_give_the_scvx_iterates():
    # the QPs without virtual controls / trust-region rows are used only where they give the
    # SCvx QP's step: the same optimum, with and without them
    problem = preset("torque", N=40)
    lean = solve(problem, verify_continuous=False, scp_settings=SCPSettings(lean_qp=True))
    full = solve(problem, verify_continuous=False, scp_settings=SCPSettings(lean_qp=False))
    assert lean.status is Status.OPTIMAL and full.status is Status.OPTIMAL
    assert lean.extra["timings_s"]["steps_from_smaller_qp"] > 0
    assert full.extra["timings_s"]["steps_from_smaller_qp"] == 0
    assert lean.objective == pytest.approx(full.objective, rel=1e-11)
    np.testing.assert_allclose(lean.x, full.x, atol=1e-7)
