"""The SCP engine (``scp_arm.scp``): its parts against closed forms and differences, and the loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import fd_jacobian

from scp_arm import Constraints, JointBC, PoseBC, SCPSettings, Status, preset, solve, solve_torque
from scp_arm.methods.accel_qp import AccelQP
from scp_arm.problem.nlp import build_nlp
from scp_arm.scp import dynamics_hessian, inequality_hessian, reduced_hessian_positive, solve_scp
from scp_arm.scp.sparsity import Pattern
from scp_arm.scp.subqp import SubQP


@pytest.fixture(scope="module")
def torque100():
    return solve_torque(flow_tol=None, starts=1, N=100)


def test_engine_on_the_linear_model_converges_at_once_to_the_qp_optimum():
    # accel control: the "linearisation" is exact, so SCP must reproduce the QP in 1–2 solves
    problem = preset("accel", N=60)
    qp = AccelQP(problem).solve()
    nlp = build_nlp(problem)
    x0 = np.linspace(problem.start.state, problem.goal.state, 61)
    out = solve_scp(nlp, x0, np.zeros((60, 2)))
    assert out.status is Status.OPTIMAL
    assert out.iterations <= 2
    assert out.cost == pytest.approx(qp.objective, rel=1e-9)
    np.testing.assert_allclose(out.u, qp.u, atol=1e-7)


def test_dynamics_hessian_against_second_differences():
    # the NLP's exact curvature (the RK4 map's second derivatives) and the fallback by forward
    # differences of the Jacobians, both against central differences of the Jacobians
    problem = preset("torque", N=4).replace(flow_tol=None)
    nlp = build_nlp(problem)
    assert nlp.dynamics_hessian is not None
    by_differences = replace(nlp, dynamics_hessian=None)
    rng = np.random.default_rng(5)
    x, u, w = rng.normal(size=(4, 4)), rng.normal(size=(4, 2)) * 10, rng.normal(size=(4, 4))
    exact = dynamics_hessian(nlp, x, u, np.zeros(0), w, np.full(6, 1e-4))
    hess = dynamics_hessian(by_differences, x, u, np.zeros(0), w, np.full(6, 1e-7))
    coarse = dynamics_hessian(by_differences, x, u, np.zeros(0), w, np.full(6, 1e-4))
    k = 1

    def grad(z):
        xx, uu = x.copy(), u.copy()
        xx[k], uu[k] = z[:4], z[4:]
        _, a, b, _ = nlp.dynamics(xx, uu, np.zeros(0))
        return np.concatenate([w[k] @ a[k], w[k] @ b[k]])

    ref = fd_jacobian(grad, np.concatenate([x[k], u[k]]), eps=1e-5)
    sym = 0.5 * (ref + ref.T)
    np.testing.assert_allclose(exact[k], sym, atol=1e-8 * np.abs(ref).max())  # (the step is not used)
    np.testing.assert_allclose(hess[k], sym, atol=2e-5 * np.abs(ref).max())
    # forward differences: the error is first order in the step (1e-4 → 1e-7: about 1000× smaller)
    err_fine, err_coarse = np.abs(hess[k] - sym).max(), np.abs(coarse[k] - sym).max()
    assert 100.0 * err_fine < err_coarse < 1e-2 * np.abs(ref).max()


def test_dynamics_hessian_of_free_final_time_under_torque_control():
    # exact in (x, u), differences in the h column; the (x, u) block against central differences
    problem = preset("time", N=5, control="torque", constraints=Constraints(tau_max=(20.0, 10.0)),
                     substeps=2).replace(flow_tol=None)
    nlp = build_nlp(problem)
    rng = np.random.default_rng(6)
    x, u, w = rng.normal(size=(5, 4)), rng.normal(size=(5, 2)) * 3, rng.normal(size=(5, 4))
    p = np.array([problem.T / problem.N])
    hess = dynamics_hessian(nlp, x, u, p, w, np.full(7, 1e-8))
    np.testing.assert_allclose(hess, hess.transpose(0, 2, 1), rtol=0, atol=1e-12 * np.abs(hess).max())
    k = 3

    def grad(z):
        xx, uu = x.copy(), u.copy()
        xx[k], uu[k] = z[:4], z[4:6]
        _, a, b, ph = nlp.dynamics(xx, uu, z[6:])
        return np.concatenate([w[k] @ a[k], w[k] @ b[k], w[k] @ ph[k]])

    ref = fd_jacobian(grad, np.concatenate([x[k], u[k], p]), eps=1e-6)
    np.testing.assert_allclose(hess[k, :6, :6], ref[:6, :6], atol=1e-7 * np.abs(ref).max())
    np.testing.assert_allclose(hess[k, :, 6], ref[:, 6], atol=1e-5 * np.abs(ref).max())


def test_pattern_sums_duplicates_in_csc_order():
    pat = Pattern(np.array([0, 2, 0, 1]), np.array([1, 0, 1, 1]), (3, 2))
    pat.fill(np.array([1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_array_equal(pat.matrix.toarray(), [[0.0, 4.0], [0.0, 4.0], [2.0, 0.0]])


def test_pattern_cache_shares_indices_not_values():
    rng = np.random.default_rng(3)
    rows, cols = rng.integers(0, 200, 3000), rng.integers(0, 150, 3000)
    vals = rng.normal(size=3000)
    first, second = Pattern(rows, cols, (200, 150)), Pattern(rows, cols, (200, 150))  # a miss, then a hit
    first.fill(vals)
    second.fill(2.0 * vals)
    dense = np.zeros((200, 150))
    np.add.at(dense, (rows, cols), vals)
    np.testing.assert_allclose(first.matrix.toarray(), dense, atol=1e-12)
    np.testing.assert_allclose(second.matrix.toarray(), 2.0 * dense, atol=1e-12)  # its own values
    # same sampled bucket (shape, size, every 64th entry), different pattern: no confusion
    other = cols.copy()
    other[1] = (other[1] + 1) % 150
    third = Pattern(rows, other, (200, 150))
    third.fill(vals)
    dense3 = np.zeros((200, 150))
    np.add.at(dense3, (rows, other), vals)
    np.testing.assert_allclose(third.matrix.toarray(), dense3, atol=1e-12)


def test_a_qp_from_the_cached_structure_is_the_freshly_built_one_with_its_own_values():
    # the second SubQP of one structure comes from the per-process cache: the same matrices,
    # right-hand sides and solution as one built from scratch, and no values shared
    from scp_arm.scp import evaluate
    from scp_arm.scp.step import Weights

    problem = preset("torque", N=14, constraints=Constraints(ground=True)).replace(flow_tol=None)
    nlp, st = build_nlp(problem), SCPSettings()
    x = np.linspace(problem.start.state, problem.goal.state, 15)
    u = np.tile(problem.arm.gravity(problem.start.theta), (14, 1))
    ev = evaluate(nlp, x, u, np.zeros(0))
    for virtual, trust in ((True, True), (False, True), (False, False)):
        SubQP._structures.clear()
        fresh = SubQP(nlp, st, virtual, trust)
        cached = SubQP(nlp, st, virtual, trust)  # a hit
        assert len(SubQP._structures) == 1
        w = Weights(np.ones(fresh.n_box), np.ones(14 * 4), 1e3)
        for qp in (fresh, cached):
            qp.set_jacobians(ev)
            qp.fill_rhs(ev, x, u, np.zeros(0), 1.0, w)
        assert cached.A is not fresh.A and cached.P is not fresh.P and cached.vals is not fresh.vals
        assert (cached.A != fresh.A).nnz == 0 and (cached.P != fresh.P).nnz == 0
        np.testing.assert_array_equal(cached.b, fresh.b)
        np.testing.assert_array_equal(cached.q, fresh.q)
        a, b = fresh.solve(), cached.solve()
        assert a.status == b.status  # (the exact-row variants may be infeasible at this guess)
        if a.solved:
            np.testing.assert_allclose(b.y, a.y, atol=1e-12)
        cached.A.data[:] = 0.0  # a QP's values are its own
        assert fresh.A.data.any()
    # another structure (other finite bounds) is a miss, not a confusion
    other = build_nlp(preset("torque", N=14).replace(flow_tol=None))
    assert SubQP(other, st, False, False).m != SubQP(nlp, st, False, False).m


def test_settings_reach_the_engine():
    r = solve_torque(flow_tol=None, starts=1, N=30, scp_settings=SCPSettings(max_iterations=2, polish=False))
    assert r.status is Status.MAX_ITERATIONS
    assert r.iterations <= 2
    assert "no convergence" in r.message or "stalled" in r.message


def test_reduced_hessian_check_is_finsler():
    # H = diag(1, −1) is indefinite, but positive on the null space of J = [0, 1]
    h = sp.csc_matrix(np.diag([1.0, -1.0]))
    assert reduced_hessian_positive(h, sp.csc_matrix([[0.0, 1.0]]))
    # ... and not on the null space of J = [1, 0]
    assert not reduced_hessian_positive(h, sp.csc_matrix([[1.0, 0.0]]))
    assert not reduced_hessian_positive(h, sp.csc_matrix((0, 2)), rho=0.0)


@pytest.mark.parametrize("hessian", ["cost", "exact"])
def test_both_qp_hessians_reach_the_same_optimum(hessian, torque100):
    r = solve_torque(flow_tol=None, starts=1, N=100, scp_settings=SCPSettings(hessian=hessian))
    assert r.status is Status.OPTIMAL
    assert r.objective == pytest.approx(torque100.objective, rel=1e-10)


def test_inequality_hessian_of_the_ground_constraints_in_closed_form():
    # g = (−l1 sin θ1, −l1 sin θ1 − l2 sin(θ1 + θ2)) ≤ 0: ∇²g1 = l1 sin θ1 e1e1ᵀ,
    # ∇²g2 = l1 sin θ1 e1e1ᵀ + l2 sin(θ1 + θ2) 11ᵀ (in θ; zero in θ̇ and u)
    problem = preset("torque", N=5, constraints=Constraints(theta2_margin=0.1, ground=True)).replace(flow_tol=None)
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
    problem = preset("torque", N=40).replace(flow_tol=None)
    lean = solve(problem, starts=1, verify_continuous=False, scp_settings=SCPSettings(lean_qp=True))
    full = solve(problem, starts=1, verify_continuous=False, scp_settings=SCPSettings(lean_qp=False))
    assert lean.status is Status.OPTIMAL and full.status is Status.OPTIMAL
    assert lean.timings["steps_from_smaller_qp"] > 0
    assert full.timings["steps_from_smaller_qp"] == 0
    assert lean.objective == pytest.approx(full.objective, rel=1e-11)
    np.testing.assert_allclose(lean.x, full.x, atol=1e-7)



def test_the_qps_without_virtual_controls_keep_the_ground_rows_exactly():
    # the IK branch of the pose problem that runs along the ground (elbow on it, forearm on its θ2
    # limit): the QPs without ν have no slack columns either, and give the SCvx QP's optimum
    base = preset("ee-pose", N=30, goal=PoseBC(0.4, 0.4, None, label="posef"))
    problem = base.replace(start=JointBC((0.0, 0.0), label="theta0"),
                           goal=JointBC((0.22779933669791141, 1.6375124752051218), label="thetaf"))
    nlp = build_nlp(problem)
    full, lean = SubQP(nlp, SCPSettings()), SubQP(nlp, SCPSettings(), virtual=False, trust=False)
    assert nlp.n_state_ineq == 2 and full.n - full.o_sg == 31 * 2  # a slack per ground row, SCvx QP only
    # rows: equalities, box (trust region / finite bounds), signs of ν and slacks, ground rows
    assert full.m == full.m_eq + 2 * full.n_box + (full.n - full.o_vp) + 31 * 2
    assert lean.n == lean.n_box and lean.m == lean.m_eq + lean.box_hi.size + lean.box_lo.size + 31 * 2
    smaller = solve(problem, starts=1, verify_continuous=False, scp_settings=SCPSettings(lean_qp=True))
    scvx = solve(problem, starts=1, verify_continuous=False, scp_settings=SCPSettings(lean_qp=False))
    assert smaller.status is Status.OPTIMAL and scvx.status is Status.OPTIMAL
    assert smaller.timings["steps_from_smaller_qp"] > 0
    assert smaller.verification.violations["ground_elbow"] <= 1e-8
    assert smaller.objective == pytest.approx(scvx.objective, rel=1e-9)


def test_a_backend_behind_the_qp_interface_is_used_for_every_solve():
    # the QP layer talks to its solver through one small interface: a wrapper sees every call
    # with the fixed sparsity pattern, and the solutions are the backend's own
    from scp_arm.scp import evaluate
    from scp_arm.scp.backend import ClarabelBackend
    from scp_arm.scp.step import Weights
    from scp_arm.scp.subqp import SubQP

    problem = preset("torque", N=12).replace(flow_tol=None)
    nlp = build_nlp(problem)
    calls = []

    class Recording:
        def __init__(self, inner):
            self.inner = inner

        def solve(self, P, q, A, b):
            calls.append((P.nnz, A.nnz, A.shape))
            return self.inner.solve(P, q, A, b)

    st = SCPSettings(qp_backend="clarabel")
    plain = SubQP(nlp, st)
    wrapped = SubQP(nlp, st, backend=Recording(ClarabelBackend(plain.m_eq, plain.m, st.qp_tol, False)))
    x = np.linspace(problem.start.state, problem.goal.state, 13)
    u = np.tile(problem.arm.gravity(problem.start.theta), (12, 1))
    ev = evaluate(nlp, x, u, np.zeros(0))
    w = Weights(np.ones(plain.n_box), np.ones(12 * 4), 1e3)
    sols = []
    for qp in (plain, wrapped):
        qp.set_jacobians(ev)
        qp.fill_rhs(ev, x, u, np.zeros(0), 1.0, w)
        sols.append(qp.solve())
        sols.append(qp.solve())  # the second call updates values in place
    assert len(calls) == 2 and calls[0] == calls[1]
    assert all(s.solved for s in sols)
    np.testing.assert_allclose(sols[2].y, sols[0].y, atol=1e-12)


def test_engine_status_is_the_enum_and_the_history_records_every_iteration(torque100):
    assert isinstance(torque100.status, Status)
    assert [h.iteration for h in torque100.history] == list(range(1, len(torque100.history) + 1))
    assert torque100.timings["qp_solve"] > 0.0 and torque100.timings["newton_steps"] >= 1


@pytest.mark.parametrize("bad", [dict(max_iterations=-3), dict(max_iterations=2.5), dict(penalty=float("nan")),
                                 dict(trust_radius=0.0), dict(polish="no"), dict(hessian="lagrangian"),
                                 dict(proximal=-1.0), dict(exact_below=float("nan")), dict(penalty=float("inf"))])
def test_settings_are_validated_when_built(bad):
    from scp_arm import InvalidParameterError

    with pytest.raises(InvalidParameterError, match=next(iter(bad))):
        SCPSettings(**bad)
    SCPSettings(proximal=0.0, lean_qp=False, verbose=True, exact_below=float("inf"))  # valid ones pass


def test_hessian_tries_hold_bounds_late_while_they_change_and_skip_repeats():
    # ρ, 100ρ, then the active inequalities' faces up to 10⁴ρ before any bound is held while the
    # held bounds change from QP to QP; once settled, the bounds before 10⁴ρ; an augmentation
    # with nothing to augment is not tried
    from scp_arm.scp.convexify import hessian_tries

    plain = [(1.0, False, False), (1e2, False, False)]
    for settled in (False, True):
        assert hessian_tries(False, False, settled) == plain
        # bounds alone: the same as before the inequalities' tries existed, no 10⁴ρ
        assert hessian_tries(False, True, settled) == plain + [(1.0, False, True), (1e2, False, True)]
    assert hessian_tries(True, True, False) == [(1.0, False, False), (1.0, True, False), (1e2, False, False),
                                                (1e2, True, False), (1e4, True, False), (1.0, True, True),
                                                (1e2, True, True)]
    assert hessian_tries(True, True, True) == plain + [(1.0, True, True), (1e2, True, True), (1e4, True, False)]
    assert hessian_tries(True, False, True) == plain + [(1.0, True, False), (1e2, True, False), (1e4, True, False)]


def test_running_out_of_solves_while_a_qp_variant_hands_over_is_max_iterations_not_a_qp_failure(monkeypatch):
    # seed 7's move 26 of the study from its guess "random single 5": a run whose smaller QPs hand
    # over (fail, or step out of the trust region) now and then; capped at a solve that hands over,
    # the full QP that would follow has no solve left. Which solves hand over depends on round-off
    # (the machine's BLAS: on one machine this run ends optimal at J 14.53, on another out of solves),
    # so the run itself says where: its verbose log names each handover.
    from scp_arm import Arm
    from scp_arm.methods.guesses import starting_guesses
    from scp_arm.methods.local_solve import solve_local
    from scp_arm.scp import loop

    problem = preset("torque", Arm(m1=1.4580868773890263, m2=2.763300311946943, l1=0.7200844085791949,
                                   l2=0.24496229659703161), N=50,
                     start=JointBC((2.000606775643935, -0.11649962861810126), label="theta0"),
                     goal=JointBC((1.962942490815252, 0.891940037010754), label="thetaf")).replace(flow_tol=None)
    guess = next(g for g in starting_guesses(problem) if g.name == "random single 5")
    st = SCPSettings(exact_below=float("inf"), qp_backend="clarabel")
    solves: list[int] = []
    real = loop._qp_solve

    def counting(run, qp):
        sol = real(run, qp)
        solves.append(run.solves)
        return sol

    monkeypatch.setattr(loop, "_qp_solve", counting)
    handovers: list[int] = []
    full = solve_local(problem, guess, settings=replace(st, verbose=True), verify_continuous=False,
                       log=lambda line: handovers.append(solves[-1]) if line.endswith(", next") else None)
    assert handovers, "the run never handed over: pick another start"
    cap = handovers[0]
    capped = solve_local(problem, guess, settings=replace(st, max_iterations=cap), verify_continuous=False)
    assert capped.status is Status.MAX_ITERATIONS and "handed over" in capped.message
    assert capped.iterations == cap and capped.history[-1].solves < cap < full.iterations
    assert [h.cost for h in full.history if h.solves <= capped.history[-1].solves] == [h.cost for h in capped.history]
