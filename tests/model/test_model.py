"""The arm model: kinematics, IK, mechanics identities and every analytic Jacobian."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import angles, arms, fd_jacobian, rates, states, torques
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from scp_arm import AccelModel, Arm, InvalidParameterError, TorqueModel
from scp_arm.model.arm import wrap_angle

ARM = Arm()


# ------------------------------------------------------------------ parameters
@pytest.mark.parametrize("name,value", [("m1", -1.0), ("m2", 0.0), ("l1", math.nan), ("l2", math.inf),
                                        ("m1", "heavy"), ("g", math.nan)])
def test_bad_arm_parameters_name_the_parameter(name, value):
    with pytest.raises(InvalidParameterError) as err:
        Arm(**{name: value})
    assert err.value.parameter == name
    assert str(err.value).startswith(f"{name} = ")
    assert "finite" in str(err.value)


def test_defaults_are_the_seed_report_values():
    assert (ARM.m1, ARM.m2, ARM.l1, ARM.l2, ARM.g) == (3.0, 1.0, 0.5, 0.3, 9.81)


# ------------------------------------------------------------------ kinematics
@given(angles, angles, arms())
def test_fk_by_transforms_matches_closed_form(t1, t2, arm):
    t01, t12, t02 = arm.transforms([t1, t2])
    np.testing.assert_allclose(t02, t01 @ t12)
    pose = arm.fk([t1, t2])
    x = arm.l1 * math.cos(t1) + arm.l2 * math.cos(t1 + t2)
    y = arm.l1 * math.sin(t1) + arm.l2 * math.sin(t1 + t2)
    np.testing.assert_allclose(pose[:2], [x, y], atol=1e-14)
    # yaw is θ1 + θ2 wrapped to (−π, π]
    d = (pose[2] - (t1 + t2) + math.pi) % (2 * math.pi) - math.pi
    assert abs(d) < 1e-12 and -math.pi < pose[2] <= math.pi
    np.testing.assert_allclose(arm.ee_position([t1, t2]), [x, y], atol=1e-14)
    np.testing.assert_allclose(arm.elbow_position([t1, t2]), [arm.l1 * math.cos(t1), arm.l1 * math.sin(t1)])


def test_fk_is_vectorised():
    th = np.random.default_rng(0).uniform(-3, 3, size=(5, 7, 2))
    poses = ARM.fk(th)
    assert poses.shape == (5, 7, 3)
    np.testing.assert_allclose(poses[2, 3], ARM.fk(th[2, 3]))


def test_wrap_angle_interval():
    np.testing.assert_allclose(wrap_angle([math.pi, -math.pi, 3 * math.pi, 0.5]), [math.pi, math.pi, math.pi, 0.5])


@given(angles, angles, arms())
def test_fk_jacobians_against_finite_differences(t1, t2, arm):
    th = np.array([t1, t2])
    np.testing.assert_allclose(arm.ee_jacobian(th), fd_jacobian(arm.ee_position, th), atol=1e-8)
    np.testing.assert_allclose(arm.elbow_jacobian(th), fd_jacobian(arm.elbow_position, th), atol=1e-8)


def test_ik_of_report_target_gives_both_branches_with_their_yaw():
    ik = ARM.ik(0.4, 0.4)
    assert len(ik.solutions) == 2 and ik.distance == 0.0
    by_kind = {s.elbow: s for s in ik.solutions}
    np.testing.assert_allclose(by_kind["up"].theta, [0.2278, 1.6375], atol=5e-5)
    np.testing.assert_allclose(by_kind["down"].theta, [1.3430, -1.6375], atol=5e-5)
    assert by_kind["up"].yaw == pytest.approx(1.8653, abs=5e-5)
    assert by_kind["down"].yaw == pytest.approx(-0.2945, abs=5e-5)


@given(st.floats(0.0, 1.0), st.floats(-math.pi, math.pi), arms())
def test_fk_of_ik_round_trip(frac, phi, arm):
    r_in, r_out = abs(arm.l1 - arm.l2), arm.l1 + arm.l2
    r = r_in + (0.02 + 0.96 * frac) * (r_out - r_in)  # strictly inside the annulus
    target = np.array([r * math.cos(phi), r * math.sin(phi)])
    ik = arm.ik(*target)
    assert len(ik.solutions) == 2
    assert ik.solutions[0].theta[1] == pytest.approx(-ik.solutions[1].theta[1])
    for sol in ik.solutions:
        pose = arm.fk(sol.theta)
        np.testing.assert_allclose(pose[:2], target, atol=1e-12)
        assert pose[2] == pytest.approx(sol.yaw, abs=1e-12)


def test_ik_on_the_workspace_boundary_has_one_branch():
    outer = ARM.ik(0.8, 0.0)  # the ee-pose start: stretched on the ground
    assert len(outer.solutions) == 1
    np.testing.assert_allclose(outer.solutions[0].theta, [0.0, 0.0], atol=1e-7)
    assert outer.solutions[0].yaw == pytest.approx(0.0, abs=1e-7)
    inner = ARM.ik(0.0, 0.2)  # r = l1 − l2: folded
    assert len(inner.solutions) == 1
    assert inner.solutions[0].theta[1] == pytest.approx(math.pi)
    np.testing.assert_allclose(ARM.fk(inner.solutions[0].theta)[:2], [0.0, 0.2], atol=1e-12)


@pytest.mark.parametrize("x,y,dist", [(1.0, 0.0, 0.2), (0.0, 0.9, 0.1), (0.1, 0.0, 0.1), (0.0, 0.0, 0.2)])
def test_ik_unreachable_gives_no_branch_and_the_distance(x, y, dist):
    ik = ARM.ik(x, y)
    assert not ik.reachable and ik.solutions == ()
    assert ik.distance == pytest.approx(dist, abs=1e-12)


def test_ik_rejects_nan():
    with pytest.raises(InvalidParameterError, match="x = nan"):
        ARM.ik(math.nan, 0.3)


# -------------------------------------------------------------------- dynamics
@given(angles, angles, arms())
def test_mass_matrix_symmetric_positive_definite(t1, t2, arm):
    m = arm.mass_matrix([t1, t2])
    np.testing.assert_array_equal(m, m.T)
    assert np.all(np.linalg.eigvalsh(m) > 0)


@given(states(), arms())
def test_mdot_minus_2c_is_skew_and_c_is_christoffel(x, arm):
    th, dth = x[:2], x[2:]
    # Ṁ along the motion, by central differences of M(θ + s θ̇) in s (independent of our C)
    eps = 1e-6
    mdot = (arm.mass_matrix(th + eps * dth) - arm.mass_matrix(th - eps * dth)) / (2 * eps)
    cm = arm.coriolis_matrix(th, dth)
    s = mdot - 2 * cm
    np.testing.assert_allclose(s, -s.T, atol=1e-7 * (1 + np.abs(mdot).max()))
    # C from Christoffel symbols computed with finite-difference ∂M/∂q
    dm = fd_jacobian(lambda q: arm.mass_matrix(q), th)  # dm[i, j, k] = ∂M_ij/∂q_k
    gamma = 0.5 * (dm + dm.transpose(0, 2, 1) - dm.transpose(2, 1, 0))
    np.testing.assert_allclose(cm, gamma @ dth, atol=1e-7 * (1 + np.abs(cm).max()))
    np.testing.assert_allclose(cm @ dth, arm.coriolis(th, dth), atol=1e-12 * (1 + np.abs(cm).max()))


@given(angles, angles, arms())
def test_gravity_is_the_gradient_of_potential_energy(t1, t2, arm):
    th = np.array([t1, t2])
    grad = fd_jacobian(lambda q: arm.energy(np.concatenate([q, [0.0, 0.0]])), th)
    np.testing.assert_allclose(arm.gravity(th), grad, atol=1e-6 * (1 + np.abs(grad).max()))


@given(states(), st.tuples(torques, torques), arms())
def test_inverse_dynamics_inverts_forward_dynamics(x, tau, arm):
    acc = arm.joint_acceleration(x, tau)
    np.testing.assert_allclose(arm.inverse_dynamics(x[:2], x[2:], acc), tau, atol=1e-9 * (1 + np.abs(acc).max()))
    acc2 = np.array(tau) / 10.0
    tau2 = arm.inverse_dynamics(x[:2], x[2:], acc2)
    np.testing.assert_allclose(arm.joint_acceleration(x, tau2), acc2, atol=1e-9 * (1 + np.abs(tau2).max()))


@given(states(), st.tuples(torques, torques), arms())
def test_forward_dynamics_is_m_inverse_of_tau_minus_c_minus_g(x, tau, arm):
    # the fused closed form (Cramer's rule) against the matrix form solved by LAPACK
    th, dth = np.asarray(x[:2]), np.asarray(x[2:])
    rhs = np.asarray(tau) - arm.coriolis(th, dth) - arm.gravity(th)
    acc = np.linalg.solve(arm.mass_matrix(th), rhs)
    f = arm.forward_dynamics(x, tau)
    np.testing.assert_array_equal(f[:2], dth)
    np.testing.assert_allclose(f[2:], acc, rtol=1e-12, atol=1e-12 * (1 + np.abs(acc).max()))
    np.testing.assert_array_equal(arm.joint_acceleration(x, tau), f[2:])
    # broadcasting: one state against many torques and many states against one torque
    taus = np.array([tau, np.asarray(tau) * 0.5])
    np.testing.assert_array_equal(arm.forward_dynamics(x, taus)[0], f)
    np.testing.assert_array_equal(arm.forward_dynamics(np.array([x, x]), tau)[1], f)


@given(states())
def test_unforced_motion_conserves_energy(x0):
    model = TorqueModel(ARM)
    sol = solve_ivp(lambda _t, x: model.f(x, np.zeros(2)), (0.0, 1.0), x0, method="DOP853",
                    rtol=1e-11, atol=1e-12, dense_output=True)
    energies = ARM.energy(sol.sol(np.linspace(0.0, 1.0, 50)).T)
    scale = 1.0 + np.abs(energies).max()
    assert np.ptp(energies) <= 1e-8 * scale


def test_power_balance_with_torque():
    # dE/dt = θ̇ᵀτ: integrate a constant torque and compare ΔE with ∫ θ̇ᵀτ dt
    model, tau = TorqueModel(ARM), np.array([12.0, -3.0])
    x0 = np.array([0.3, -0.4, 0.5, 1.0])
    sol = solve_ivp(lambda _t, z: np.append(model.f(z[:4], tau), z[2:4] @ tau), (0.0, 0.7),
                    np.append(x0, 0.0), method="DOP853", rtol=1e-11, atol=1e-12)
    z = sol.y[:, -1]
    assert ARM.energy(z[:4]) - ARM.energy(x0) == pytest.approx(z[4], rel=1e-9, abs=1e-9)


@given(states(), st.tuples(torques, torques), arms())
def test_forward_dynamics_jacobians_against_finite_differences(x, tau, arm):
    tau = np.array(tau)
    fx, fu = arm.forward_dynamics_jacobians(x, tau)
    nfx = fd_jacobian(lambda z: arm.forward_dynamics(z, tau), x)
    nfu = fd_jacobian(lambda v: arm.forward_dynamics(x, v), tau)
    scale = 1.0 + np.abs(nfx).max()
    # central differences with step 1e-6 carry a rounding error ≈ 2e-16·|f|/1e-6 (light arms
    # have large accelerations): the tolerance adds five times that to the truncation part
    rounding = 1e-9 * float(np.abs(arm.forward_dynamics(x, tau)).max())
    np.testing.assert_allclose(fx, nfx, atol=1e-6 * scale + rounding)
    np.testing.assert_allclose(fu, nfu, atol=1e-6 * (1 + np.abs(nfu).max()) + rounding)
    # the combined evaluation used by RK4 returns the same three, f included
    f2, fx2, fu2 = arm.forward_dynamics_and_jacobians(x, tau)
    np.testing.assert_allclose(f2, arm.forward_dynamics(x, tau), rtol=1e-13, atol=1e-13 * scale)
    np.testing.assert_array_equal(fx2, fx)
    np.testing.assert_array_equal(fu2, fu)


def test_dynamics_are_vectorised():
    rng = np.random.default_rng(1)
    x, tau = rng.normal(size=(6, 4)), rng.normal(size=(6, 2)) * 10
    fx, fu = ARM.forward_dynamics_jacobians(x, tau)
    assert fx.shape == (6, 4, 4) and fu.shape == (6, 4, 2)
    for k in range(6):
        fxk, fuk = ARM.forward_dynamics_jacobians(x[k], tau[k])
        np.testing.assert_allclose(fx[k], fxk)
        np.testing.assert_allclose(fu[k], fuk)
        np.testing.assert_allclose(ARM.forward_dynamics(x, tau)[k], ARM.forward_dynamics(x[k], tau[k]))


# ------------------------------------------------------------ state-space forms
def test_accel_state_space_matrices():
    m = AccelModel(ARM)
    np.testing.assert_array_equal(m.A, np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]]))
    np.testing.assert_array_equal(m.B, np.vstack([np.zeros((2, 2)), np.eye(2)]))
    np.testing.assert_array_equal(m.C, np.eye(4))
    np.testing.assert_array_equal(m.D, np.zeros((4, 2)))
    x, u = np.array([0.1, 0.2, 0.3, 0.4]), np.array([5.0, -6.0])
    np.testing.assert_array_equal(m.f(x, u), m.A @ x + m.B @ u)
    np.testing.assert_array_equal(m.output(x, u), x)


@given(states(), st.tuples(rates, rates))
def test_accel_and_torque_models_agree_through_inverse_dynamics(x, acc):
    tau = AccelModel(ARM).torques(x, np.array(acc))
    np.testing.assert_allclose(TorqueModel(ARM).f(x, tau), AccelModel(ARM).f(x, np.array(acc)), atol=1e-9)


@given(states(), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), arms())
def test_inverse_dynamics_jacobians_against_finite_differences(x, a1, a2, arm):
    q = np.concatenate([x, [a1, a2]])  # (θ, θ̇, θ̈)

    def tau(v: np.ndarray) -> np.ndarray:
        return arm.inverse_dynamics(v[:2], v[2:4], v[4:])

    value, jac = arm.inverse_dynamics_jacobian(q[:2], q[2:4], q[4:])
    np.testing.assert_allclose(value, tau(q), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jac[:, 4:], arm.mass_matrix(q[:2]), rtol=1e-14)
    scale = 1.0 + np.abs(tau(q)).max() + arm.m2 * arm.l1 * arm.l2 * 50
    np.testing.assert_allclose(jac, fd_jacobian(tau, q), atol=1e-6 * scale)


@given(states(), torques, torques, torques, torques, arms())
def test_forward_dynamics_hessian_against_finite_differences_of_the_jacobians(x, t1, t2, w1, w2, arm):
    # ∇²(wᵀθ̈) over (θ, θ̇, τ) by the implicit function theorem on the inverse dynamics, against central
    # differences of the analytic ∂θ̈/∂(x, τ)
    v, w = np.concatenate([x, [t1, t2]]), np.array([w1, w2])

    def grad(z: np.ndarray) -> np.ndarray:
        _, fx, fu = arm.forward_dynamics_and_jacobians(z[:4], z[4:])
        return w @ np.hstack([fx[2:], fu[2:]])

    hess = arm.forward_dynamics_hessian(v[:4], v[4:], w)
    np.testing.assert_allclose(hess, hess.T, rtol=0, atol=1e-12 * (1 + np.abs(hess).max()))
    num = fd_jacobian(grad, v)
    np.testing.assert_allclose(hess, num, atol=1e-6 * (1 + np.abs(num).max()))
    np.testing.assert_allclose(TorqueModel(arm).f_hessian(v[:4], v[4:], np.concatenate([[9.0, -3.0], w])), hess,
                               rtol=0, atol=0)  # θ̇'s rows of f are linear: their weights add nothing
    # the caller's own f_and_jacobians at the point (RK4's sweeps pass theirs): the same, bit for bit
    fj = arm.forward_dynamics_and_jacobians(v[:4], v[4:])
    np.testing.assert_array_equal(arm.forward_dynamics_hessian(v[:4], v[4:], w, fj), hess)


@given(states(), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), torques, torques, arms())
def test_inverse_dynamics_hessian_against_finite_differences_of_the_jacobian(x, a1, a2, w1, w2, arm):
    q, w = np.concatenate([x, [a1, a2]]), np.array([w1, w2])

    def grad(v: np.ndarray) -> np.ndarray:  # ∇(wᵀτ) from the analytic Jacobians
        return w @ arm.inverse_dynamics_jacobian(v[:2], v[2:4], v[4:])[1]

    hess = arm.inverse_dynamics_hessian(q[:2], q[2:4], q[4:], w)
    np.testing.assert_allclose(hess, hess.T, rtol=0, atol=0)
    scale = (1.0 + np.abs(w).max()) * (1.0 + arm.m2 * arm.l1 * arm.l2 * 50 + (arm.m1 + arm.m2) * arm.l1 * arm.g)
    np.testing.assert_allclose(hess, fd_jacobian(grad, q), atol=1e-6 * scale)
    assert np.all(hess[4:, 4:] == 0.0) and np.all(hess[0, 2:] == 0.0)  # linear in θ̈; θ1 only in gravity
