"""Free final time in dilated time (``scp_arm.problem.nlp.build_dilated_nlp``): the same transcription as
(h, x, u) under a change of variables, exact Jacobians, declared sparsity, and the same optima."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fd_jacobian
from hypothesis import given, settings
from hypothesis import strategies as st

from scp_arm import Constraints, ControlMode, Status, preset, solve
from scp_arm.errors import UnsupportedProblemError
from scp_arm.methods.local_solve import solve_local
from scp_arm.methods.time_optimal import time_lower_bound
from scp_arm.problem.definition import JointBC
from scp_arm.problem.nlp import build_dilated_nlp, build_nlp, dilate, dilation_applies, undilate
from scp_arm.problem.transcription import double_integrator_rollout
from scp_arm.scp import SCPSettings
from scp_arm.scp.subqp import SubQP

LIMITS = Constraints(theta2_margin=0.01, ground=True, amax=(10.0, 6.0), tau_max=(40.0, 25.0), vmax=(6.0, 5.0))


def _random_point(rng: np.random.Generator, N: int, T: float) -> tuple[np.ndarray, np.ndarray]:
    u = rng.normal(size=(N, 2)) * 3.0
    x = double_integrator_rollout(rng.uniform(0.2, 1.2, 2), rng.normal(size=2), u, T / N)
    return x + rng.normal(size=x.shape) * 0.1, u  # off the dynamics, so defects are not zero


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.2, 3.0), st.integers(2, 12))
def test_dilated_map_is_the_zoh_map_in_other_variables(seed, T, N):
    # F̃(dilate(x_k, u_k)) = dilate(F(x_k, u_k)) with F the ZOH map of h = T/N: the same transcription
    rng = np.random.default_rng(seed)
    problem = preset("time", N=N, T=T)
    x, u = _random_point(rng, N, T)
    step = problem.step(T / N)
    xd, ud = dilate(x, u, T)
    nlp = build_dilated_nlp(problem)
    F, _, _, P = nlp.dynamics(xd[:-1], ud, np.zeros(0))
    want, _ = dilate(step(x[:-1], u), u, T)
    np.testing.assert_allclose(F, want, rtol=1e-13, atol=1e-13)
    assert P.shape == (N, 5, 0)
    # and the round trip is the identity
    xb, ub, Tb = undilate(xd, ud)
    np.testing.assert_allclose(xb, x, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(ub, u, rtol=1e-14, atol=1e-14)
    assert Tb == pytest.approx(T, rel=1e-15)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.3, 2.5))
def test_dilated_constraints_are_sigma_times_the_original_ones(seed, T):
    # |v| ≤ amax σ, |σ τ| ≤ τmax σ and w² ≤ vmax² σ are the original limits multiplied by σ = T² > 0
    rng = np.random.default_rng(seed)
    N = 6
    problem = preset("time", N=N, T=T, constraints=LIMITS)
    x, u = _random_point(rng, N, T)
    xd, ud = dilate(x, u, T)
    nlp = build_dilated_nlp(problem)
    s = T * T
    c, _, _ = nlp.stage_ineq(xd[:-1], ud)
    amax, tmax, vmax = (np.asarray(v) for v in (LIMITS.amax, LIMITS.tau_max, LIMITS.vmax))
    tau = problem.arm.inverse_dynamics(x[:-1, :2], x[:-1, 2:], u)
    want = np.concatenate([u - amax, -u - amax, tau - tmax, -tau - tmax], axis=1) * s
    np.testing.assert_allclose(c, want, rtol=1e-11, atol=1e-10 * s * tmax.max())
    g, _ = nlp.state_ineq(xd)
    ground, _ = build_nlp(problem).state_ineq(x)
    np.testing.assert_allclose(g[:, :2], ground, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(g[:, 2:], s * (x[:, 2:] ** 2 - vmax**2), rtol=1e-12, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31))
def test_dilated_jacobians_against_differences_and_inside_the_declared_sparsity(seed):
    rng = np.random.default_rng(seed)
    N = 3
    nlp = build_dilated_nlp(preset("time", N=N, constraints=LIMITS))
    x = np.concatenate([rng.uniform(-1, 2, (N + 1, 2)), rng.normal(size=(N + 1, 2)), rng.uniform(0.2, 2, (N + 1, 1))],
                       axis=1)
    u = rng.normal(size=(N, 2)) * 5
    masks = nlp.jacobian_masks()
    c, cx, cu = nlp.stage_ineq(x[:-1], u)
    g, gx = nlp.state_ineq(x)
    _, A, B, _ = nlp.dynamics(x[:-1], u, np.zeros(0))
    k = 1
    ref_cx = fd_jacobian(lambda z: nlp.stage_ineq(np.tile(z, (N, 1)), u)[0][k], x[k])
    ref_cu = fd_jacobian(lambda z: nlp.stage_ineq(x[:-1], np.where(np.arange(N)[:, None] == k, z, u))[0][k], u[k])
    ref_gx = fd_jacobian(lambda z: nlp.state_ineq(np.tile(z, (N + 1, 1)))[0][k], x[k])
    scale = 1.0 + np.abs(c).max()
    np.testing.assert_allclose(cx[k], ref_cx, atol=1e-7 * scale)
    np.testing.assert_allclose(cu[k], ref_cu, atol=1e-7 * scale)
    np.testing.assert_allclose(gx[k], ref_gx, atol=1e-7 * (1.0 + np.abs(g).max()))
    for name, jac in (("A", A), ("B", B), ("Cx", cx), ("Cu", cu), ("G", gx)):
        assert not np.any(jac[:, ~masks[name]]), name  # nothing outside the declared pattern
    # the amax rows |v| ≤ amax σ (the first four) are linear: their Jacobian does not depend on the point
    lin = np.arange(nlp.n_stage_ineq) < 4
    _, cx2, cu2 = nlp.stage_ineq(x[:-1] * 1.7 + 0.3, u * -2.0)
    np.testing.assert_array_equal(cx2[:, lin], cx[:, lin])
    np.testing.assert_array_equal(cu2[:, lin], cu[:, lin])


def test_cost_gradient_is_the_gradient_of_the_cost():
    nlp = build_dilated_nlp(preset("time", N=4))
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=(5, 5)), rng.normal(size=(4, 2))
    z = np.concatenate([x.ravel(), u.ravel()])
    ref = fd_jacobian(lambda zz: nlp.cost(zz[:25].reshape(5, 5), zz[25:].reshape(4, 2), np.zeros(0)), z)
    np.testing.assert_allclose(nlp.cost_gradient(u), ref, atol=1e-9)
    assert nlp.cost(x, u, np.zeros(0)) == x[0, 4]  # J = σ


def test_the_qps_of_the_dilated_form_are_small():
    # P diagonal (cost Hessian only), masked Jacobian entries, no slack on any inequality row in
    # the QP without virtual controls
    nlp = build_dilated_nlp(preset("time", N=10))
    full = SubQP(nlp, SCPSettings())
    lean = SubQP(nlp, SCPSettings(), virtual=False)
    assert full.diagonal_p and full.P.nnz == full.n_box
    with pytest.raises(ValueError, match="diagonal"):
        full.set_hessian(np.ones((10, 7, 7)))
    assert full.o_vm - full.o_vp == 50 and lean.o_vm == lean.o_vp  # ν only in the SCvx QP
    assert full.n - full.o_sc == 40 and lean.n == lean.n_box  # the 4 amax rows: slacks only in the SCvx QP
    dyn_entries = 10 * (int(nlp.jacobian_masks()["A"].sum()) + int(nlp.jacobian_masks()["B"].sum()))
    assert dyn_entries == 10 * (7 + 4)  # of 25 + 10 dense


def test_applies_to_acceleration_control_at_rest_only():
    assert dilation_applies(preset("time"))
    assert not dilation_applies(preset("torque"))  # fixed T
    torque_time = preset("time", control=ControlMode.TORQUE, constraints=Constraints(tau_max=30.0))
    assert not dilation_applies(torque_time)  # torque control: on (h, x, u)
    moving = preset("time", start=JointBC((0.1, 0.5), (0.3, 0.0), label="theta0"))
    assert not dilation_applies(moving)
    with pytest.raises(UnsupportedProblemError, match="dilated"):
        build_dilated_nlp(moving)
    r = solve(moving, starts=1)  # on (h, x, u) instead
    assert r.status is Status.OPTIMAL and r.method == "scp", r.message


@pytest.mark.parametrize("constraints", [
    Constraints(theta2_margin=0.01, ground=True, amax=(10.0, 10.0)),  # the seed's: T* attains the bound
    Constraints(theta2_margin=0.01, ground=True, amax=(10.0, 10.0), tau_max=(25.0, 12.0)),  # torque-limited
    Constraints(theta2_margin=0.01, ground=True, amax=(10.0, 10.0), vmax=(2.0, 2.0)),  # velocity-limited
])
def test_dilated_and_h_forms_reach_the_same_optimum(constraints):
    problem = preset("time", N=30, constraints=constraints)
    d = solve_local(problem, dilated=True)
    h = solve_local(problem, dilated=False)
    assert d.status is Status.OPTIMAL and h.status is Status.OPTIMAL, (d.message, h.message)
    assert d.method == "scp in dilated time" and h.method == "scp"
    assert abs(d.T - h.T) <= 1e-9 * h.T
    assert d.iterations < h.iterations  # linear dynamics: fewer convex solves
    lb = time_lower_bound(problem)[0]
    assert lb is not None and d.T >= lb - 1e-12
    if constraints.tau_max is None and constraints.vmax is None:
        assert d.T == pytest.approx(lb, rel=1e-12)
    else:
        assert d.T > lb * (1 + 1e-3)  # the extra limit binds



@pytest.mark.parametrize("problem", [
    preset("time", N=4, constraints=LIMITS),  # (h, x, u) form: the double integrator's A, B and the ground
    preset("torque", N=4, constraints=Constraints(ground=True, tau_max=30.0)),  # RK4: only the ground declared
])
def test_declared_sparsity_of_the_h_form_holds_at_random_points(problem):
    nlp = build_nlp(problem)
    masks = nlp.jacobian_masks()
    rng = np.random.default_rng(11)
    for _ in range(5):
        x, u = rng.normal(size=(5, 4)) * 2, rng.normal(size=(4, 2)) * 5
        p = np.full(nlp.n_p, problem.h * rng.uniform(0.5, 2.0))
        _, A, B, P = nlp.dynamics(x[:-1], u, p)
        _, G = nlp.state_ineq(x)
        for name, jac in (("A", A), ("B", B), ("P", P), ("G", G)):
            assert not np.any(jac[:, ~masks[name]]), name
    assert masks["G"].sum() == 4  # the ground rows depend on θ only
