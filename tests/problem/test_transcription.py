"""ZOH discretisation and the RK4 step with chained Jacobians."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fd_jacobian, states, torques
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from scp_arm import AccelModel, Arm, InvalidParameterError, TorqueModel
from scp_arm.problem.transcription import RK4, LinearStep, zoh

ARM = Arm()


@pytest.mark.parametrize("h", [1e-3, 0.02, 0.5, 3.0])
def test_zoh_of_double_integrator_is_closed_form(h):
    m = AccelModel(ARM)
    ad, bd = zoh(m.A, m.B, h)
    eye = np.eye(2)
    np.testing.assert_allclose(ad, np.block([[eye, h * eye], [0 * eye, eye]]), atol=1e-15)
    np.testing.assert_allclose(bd, np.vstack([h * h / 2 * eye, h * eye]), atol=1e-15)


def test_zoh_rejects_bad_step():
    with pytest.raises(InvalidParameterError, match="h = "):
        zoh(np.zeros((4, 4)), np.zeros((4, 2)), -0.1)


def test_rk4_is_exact_on_the_double_integrator():
    # θ is quadratic in t under constant θ̈; RK4 integrates it exactly
    m = AccelModel(ARM)
    x = np.array([[0.1, 0.5, -1.0, 2.0], [3.0, -1.0, 0.0, 0.5]])
    u = np.array([[4.0, -2.0], [0.3, 0.1]])
    step = RK4(m, 0.37)
    np.testing.assert_allclose(step(x, u), LinearStep.of(m, 0.37)(x, u), atol=1e-15)


@given(states(), st.tuples(torques, torques), st.sampled_from([1, 2, 4]), st.floats(0.005, 0.1))
def test_rk4_jacobians_against_finite_differences(x, tau, substeps, h):
    step = RK4(TorqueModel(ARM), h, substeps)
    tau = np.array(tau)
    xn, jx, ju = step.jacobians(x, tau)
    np.testing.assert_allclose(xn, step(x, tau), atol=1e-14)
    njx = fd_jacobian(lambda z: step(z, tau), x)
    nju = fd_jacobian(lambda v: step(x, v), tau)
    np.testing.assert_allclose(jx, njx, atol=1e-7 * (1 + np.abs(njx).max()))
    np.testing.assert_allclose(ju, nju, atol=1e-7 * (1 + np.abs(nju).max()))


@given(states(), st.tuples(torques, torques), st.tuples(torques, torques, torques, torques), st.sampled_from([1, 2, 3]),
       st.floats(0.005, 0.1))
def test_rk4_hessian_against_finite_differences_of_its_jacobians(x, tau, w, substeps, h):
    # ∇²(wᵀF) over (x, τ), exact (forward and reverse sweep through the stages, the model's closed-form
    # ∇²f), against central differences of the exact Jacobians wᵀ[∂F/∂x, ∂F/∂τ]
    step = RK4(TorqueModel(ARM), h, substeps)
    tau, w = np.array(tau), np.array(w)

    def grad(v: np.ndarray) -> np.ndarray:
        _, jx, ju = step.jacobians(v[:4], v[4:])
        return w @ np.hstack([jx, ju])

    hess = step.hessian(x, tau, w)
    assert hess.shape == (6, 6)
    np.testing.assert_allclose(hess, hess.T, rtol=0, atol=1e-13 * (1 + np.abs(hess).max()))
    num = fd_jacobian(grad, np.concatenate([x, tau]))
    np.testing.assert_allclose(hess, num, atol=1e-6 * (1 + np.abs(num).max()))


def test_rk4_hessian_vectorised_and_zero_for_the_double_integrator():
    rng = np.random.default_rng(4)
    x, u, w = rng.normal(size=(5, 4)), rng.normal(size=(5, 2)) * 10, rng.normal(size=(5, 4))
    step = RK4(TorqueModel(ARM), 0.02, 2)
    hess = step.hessian(x, u, w)
    for k in range(5):
        np.testing.assert_allclose(hess[k], step.hessian(x[k], u[k], w[k]), rtol=1e-13, atol=1e-13)
    assert np.all(RK4(AccelModel(ARM), 0.02, 2).hessian(x, u, w) == 0.0)  # F is linear in (x, u)


def test_rk4_jacobians_vectorised_over_steps():
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=(5, 4)), rng.normal(size=(5, 2)) * 10
    step = RK4(TorqueModel(ARM), 0.02, 2)
    xn, jx, ju = step.jacobians(x, u)
    for k in range(5):
        xk, jxk, juk = step.jacobians(x[k], u[k])
        np.testing.assert_allclose(xn[k], xk)
        np.testing.assert_allclose(jx[k], jxk)
        np.testing.assert_allclose(ju[k], juk)


def test_rk4_local_error_falls_at_fifth_order():
    model = TorqueModel(ARM)
    x0, tau = np.array([0.1, 0.5, 0.4, -0.3]), np.array([20.0, 3.0])
    errs = []
    hs = [0.08, 0.04, 0.02]
    for h in hs:
        exact = solve_ivp(lambda _t, x: model.f(x, tau), (0, h), x0, method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
        errs.append(np.max(np.abs(RK4(model, h)(x0, tau) - exact)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 4.6) and np.all(orders < 5.4)


@pytest.mark.parametrize("bad", [0, -1, 1.5])
def test_rk4_rejects_bad_substeps(bad):
    with pytest.raises(InvalidParameterError, match="substeps"):
        RK4(TorqueModel(ARM), 0.1, bad)


def test_rk4_hessian_after_jacobians_at_the_same_point_reuses_the_sweep_bit_for_bit():
    # jacobians_h keeps its stages; hessian at that (x, u) takes them (the SCP's and the polish's
    # order) and gives the same bits as a fresh sweep; at any other point it sweeps again
    import scp_arm.problem.transcription as tr

    rng = np.random.default_rng(3)
    arm = Arm(m1=1.7, m2=0.6, l1=0.45, l2=0.35)
    x, u, w = rng.normal(size=(9, 4)), rng.normal(size=(9, 2)) * 5, rng.normal(size=(9, 4))
    rk = RK4(TorqueModel(arm), 0.05)
    tr._last().clear()
    fresh = rk.hessian(x, u, w)
    assert rk._last_sweep(x, u) is None  # hessian itself keeps nothing
    rk.jacobians_h(x, u)
    assert RK4(TorqueModel(arm), 0.05)._last_sweep(x, u) is not None  # an equal model and step: a hit
    assert np.array_equal(RK4(TorqueModel(arm), 0.05).hessian(x, u, w), fresh)
    for other in (RK4(TorqueModel(arm), 0.051), RK4(TorqueModel(Arm()), 0.05), RK4(TorqueModel(arm), 0.05, 2)):
        assert other._last_sweep(x, u) is None  # another step, arm or substep count: no hit
    x2 = x.copy()
    x2[4, 1] += 1e-12
    assert rk._last_sweep(x2, u) is None
    np.testing.assert_allclose(rk.hessian(x2, u, w), fresh, rtol=1e-9, atol=1e-9)


def test_rk4_jacobians_again_at_the_same_point_are_copies_of_the_same_numbers():
    import scp_arm.problem.transcription as tr

    rng = np.random.default_rng(4)
    x, u = rng.normal(size=(7, 4)), rng.normal(size=(7, 2)) * 5
    rk = RK4(TorqueModel(Arm()), 0.04)
    tr._last().clear()
    first = rk.jacobians_h(x, u)
    again = RK4(TorqueModel(Arm()), 0.04).jacobians_h(x, u)
    for a, b in zip(first, again):
        assert np.array_equal(a, b) and a is not b
        b += 1.0  # a caller's change does not reach the next caller
    for a, b in zip(first, rk.jacobians_h(x, u)):
        assert np.array_equal(a, b)


def test_rk4_jacobians_without_the_step_derivative_are_the_same_and_never_serve_it():
    import scp_arm.problem.transcription as tr

    rng = np.random.default_rng(5)
    x, u = rng.normal(size=(6, 4)), rng.normal(size=(6, 2)) * 5
    rk = RK4(TorqueModel(Arm()), 0.03)
    tr._last().clear()
    full = rk.jacobians_h(x, u)
    tr._last().clear()
    plain = rk.jacobians_h(x, u, with_h=False)  # fixed final time: ∂F/∂h skipped, kept as zero
    assert all(np.array_equal(a, b) for a, b in zip(full[:3], plain[:3])) and not np.any(plain[3])
    again = rk.jacobians_h(x, u)  # the cached sweep has no ∂F/∂h: swept again
    assert np.array_equal(again[3], full[3]) and np.any(full[3])
