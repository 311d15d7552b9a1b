"""The rigid two-link arm (issue 42): SPEC §1b's closed forms, the mechanics identities and every
derivative for random arms (centres of mass, inertias, payload, damping, armature, input maps), the
generic derivation of the Manipulator protocol against the closed forms, the point-mass arm bit for
bit as the seed's formulas, named arms, files and URDFs, and Pinocchio as an independent check."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import angles, arms, fd_jacobian, rigid_arms, states, torques
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from scp_arm import Arm, InvalidParameterError, Manipulator, TorqueModel

DATA = Path(__file__).resolve().parent.parent / "data"


def spec_terms(arm: Arm, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """M, c, g, damping of SPEC §1b written from the link parameters (independently of the package)."""
    m1, m2, l1, l2, g, mp = arm.m1, arm.m2, arm.l1, arm.l2, arm.g, arm.payload
    lc1 = l1 if arm.lc1 is None else arm.lc1
    lc2 = l2 if arm.lc2 is None else arm.lc2
    # the payload: link 2's mass, centre of mass and inertia about it with the tip mass merged in
    m2p = m2 + mp
    lc2p = (m2 * lc2 + mp * l2) / m2p
    i2p = arm.I2 + m2 * (lc2 - lc2p) ** 2 + mp * (l2 - lc2p) ** 2
    a = arm.I1 + m1 * lc1**2 + i2p + m2p * (l1**2 + lc2p**2)
    b = m2p * l1 * lc2p
    d = i2p + m2p * lc2p**2
    th1, th2, d1, d2 = x
    M = np.array([[a + 2 * b * math.cos(th2) + arm.J1, d + b * math.cos(th2)],
                  [d + b * math.cos(th2), d + arm.J2]])
    c = np.array([-b * math.sin(th2) * (2 * d1 * d2 + d2**2), b * math.sin(th2) * d1**2])
    gv = np.array([(m1 * lc1 + m2p * l1) * g * math.cos(th1) + m2p * lc2p * g * math.cos(th1 + th2),
                   m2p * lc2p * g * math.cos(th1 + th2)])
    return M, c, gv, np.array([arm.b1 * d1, arm.b2 * d2])


# ------------------------------------------------------------------ closed forms
@given(states(), st.tuples(torques, torques), rigid_arms())
def test_the_closed_forms_are_spec_1b(x, tau, arm):
    M, c, g, damp = spec_terms(arm, x)
    scale = 1.0 + np.abs(M).max()
    np.testing.assert_allclose(arm.mass_matrix(x[:2]), M, rtol=1e-12, atol=1e-13 * scale)
    np.testing.assert_allclose(arm.coriolis(x[:2], x[2:]), c, atol=1e-12 * (1 + np.abs(c).max()))
    np.testing.assert_allclose(arm.gravity(x[:2]), g, atol=1e-12 * (1 + np.abs(g).max()))
    np.testing.assert_allclose(arm.friction(x[2:]), damp, rtol=1e-15)
    B = np.diag(np.asarray(arm.actuated, dtype=float))
    acc = np.linalg.solve(M, B @ np.asarray(tau) - c - g - damp)
    f = arm.forward_dynamics(x, tau)
    np.testing.assert_array_equal(f[:2], x[2:])
    np.testing.assert_allclose(f[2:], acc, rtol=1e-10, atol=1e-10 * (1 + np.abs(acc).max()))
    ddth = np.array([0.7, -1.3])
    np.testing.assert_allclose(arm.inverse_dynamics(x[:2], x[2:], ddth), M @ ddth + c + g + damp,
                               atol=1e-11 * (1 + np.abs(M @ ddth + c + g).max()))


@given(angles, angles, rigid_arms())
def test_mass_matrix_symmetric_positive_definite_for_any_rigid_arm(t1, t2, arm):
    m = arm.mass_matrix([t1, t2])
    np.testing.assert_array_equal(m, m.T)
    assert np.all(np.linalg.eigvalsh(m) > 0)


@given(states(), rigid_arms())
def test_mdot_minus_2c_is_skew_for_any_rigid_arm(x, arm):
    th, dth = x[:2], x[2:]
    eps = 1e-6
    mdot = (arm.mass_matrix(th + eps * dth) - arm.mass_matrix(th - eps * dth)) / (2 * eps)
    s = mdot - 2 * arm.coriolis_matrix(th, dth)
    np.testing.assert_allclose(s, -s.T, atol=1e-7 * (1 + np.abs(mdot).max()))
    np.testing.assert_allclose(arm.coriolis_matrix(th, dth) @ dth, arm.coriolis(th, dth),
                               atol=1e-12 * (1 + np.abs(mdot).max() * np.abs(dth).max()))


@given(angles, angles, rigid_arms())
def test_gravity_is_the_gradient_of_the_potential(t1, t2, arm):
    th = np.array([t1, t2])
    np.testing.assert_allclose(arm.gravity(th), fd_jacobian(arm.potential, th), atol=1e-7 * (1 + arm.m1 + arm.m2) * 20)


@given(states(), st.tuples(torques, torques), rigid_arms())
def test_energy_balance_with_damping(x0, tau, arm):
    # dE/dt = θ̇ᵀ(Bτ) − Σ b_i θ̇_i²: the energy's change against the integrated power, on the exact flow
    tau = np.asarray(tau) / 10.0
    Btau = tau * np.asarray(arm.actuated, dtype=float)
    b = np.array([arm.b1, arm.b2])
    model = TorqueModel(arm)

    def rhs(_t, z):
        th_dot = z[2:4]
        return np.append(model.f(z[:4], tau), th_dot @ Btau - b @ th_dot**2)

    sol = solve_ivp(rhs, (0.0, 0.3), np.append(x0, 0.0), method="DOP853", rtol=1e-11, atol=1e-12)
    z = sol.y[:, -1]
    scale = 1.0 + abs(arm.energy(x0)) + abs(z[4])
    assert arm.energy(z[:4]) - arm.energy(x0) == pytest.approx(z[4], abs=1e-8 * scale)


# ------------------------------------------------------------------ derivatives
@given(states(), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), rigid_arms())
def test_inverse_dynamics_jacobian_against_finite_differences(x, a1, a2, arm):
    q = np.concatenate([x, [a1, a2]])

    def tau(v):
        return arm.inverse_dynamics(v[:2], v[2:4], v[4:])

    value, jac = arm.inverse_dynamics_jacobian(q[:2], q[2:4], q[4:])
    np.testing.assert_allclose(value, tau(q), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(jac[:, 4:], arm.mass_matrix(q[:2]), rtol=1e-15)
    num = fd_jacobian(tau, q)
    np.testing.assert_allclose(jac, num, atol=1e-6 * (1 + np.abs(num).max() + np.abs(value).max()))


@given(states(), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), torques, torques, rigid_arms())
def test_inverse_dynamics_hessian_against_finite_differences(x, a1, a2, w1, w2, arm):
    q, w = np.concatenate([x, [a1, a2]]), np.array([w1, w2])

    def grad(v):
        return w @ arm.inverse_dynamics_jacobian(v[:2], v[2:4], v[4:])[1]

    hess = arm.inverse_dynamics_hessian(q[:2], q[2:4], q[4:], w)
    num = fd_jacobian(grad, q)
    np.testing.assert_allclose(hess, num, atol=1e-6 * (1 + np.abs(num).max()))


@given(states(), st.tuples(torques, torques), rigid_arms())
def test_forward_dynamics_jacobians_against_finite_differences(x, tau, arm):
    tau = np.asarray(tau)
    f, fx, fu = arm.forward_dynamics_and_jacobians(x, tau)
    nfx = fd_jacobian(lambda z: arm.forward_dynamics(z, tau), x)
    nfu = fd_jacobian(lambda v: arm.forward_dynamics(x, v), tau)
    rounding = 1e-9 * float(np.abs(f).max())
    np.testing.assert_allclose(fx, nfx, atol=1e-6 * (1 + np.abs(nfx).max()) + rounding)
    np.testing.assert_allclose(fu, nfu, atol=1e-6 * (1 + np.abs(nfu).max()) + rounding)
    for i in range(2):  # an undriven joint's torque has no effect at all
        if not arm.actuated[i]:
            assert np.all(fu[:, i] == 0.0)
            other = tau.copy()
            other[i] += 17.0
            np.testing.assert_array_equal(arm.forward_dynamics(x, other), f)


@given(states(), torques, torques, torques, torques, rigid_arms())
def test_forward_dynamics_hessian_against_finite_differences(x, t1, t2, w1, w2, arm):
    v, w = np.concatenate([x, [t1, t2]]), np.array([w1, w2])

    def grad(z):
        _, fx, fu = arm.forward_dynamics_and_jacobians(z[:4], z[4:])
        return w @ np.hstack([fx[2:], fu[2:]])

    hess = arm.forward_dynamics_hessian(v[:4], v[4:], w)
    np.testing.assert_allclose(hess, hess.T, atol=1e-12 * (1 + np.abs(hess).max()))
    num = fd_jacobian(grad, v)
    np.testing.assert_allclose(hess, num, atol=1e-6 * (1 + np.abs(num).max()))


@given(states(), st.tuples(torques, torques), torques, torques, rigid_arms())
def test_the_protocols_generic_derivation_equals_the_closed_forms(x, tau, w1, w2, arm):
    # forward dynamics, its Jacobians and Hessian from M, the bias and the inverse dynamics' derivatives
    # alone (Manipulator's own methods) against the Arm's closed forms
    tau, w = np.asarray(tau), np.array([w1, w2])
    f, fx, fu = arm.forward_dynamics_and_jacobians(x, tau)
    gf, gfx, gfu = Manipulator.forward_dynamics_and_jacobians(arm, x, tau)
    scale = 1.0 + np.abs(f).max()
    np.testing.assert_allclose(gf, f, atol=1e-11 * scale)
    np.testing.assert_allclose(gfx, fx, atol=1e-10 * (1 + np.abs(fx).max()))
    np.testing.assert_allclose(gfu, fu, atol=1e-12 * (1 + np.abs(fu).max()))
    h = arm.forward_dynamics_hessian(x, tau, w)
    np.testing.assert_allclose(Manipulator.forward_dynamics_hessian(arm, x, tau, w), h,
                               atol=1e-9 * (1 + np.abs(h).max()))
    ddth = f[2:]
    np.testing.assert_allclose(Manipulator.inverse_dynamics(arm, x[:2], x[2:], ddth),
                               arm.inverse_dynamics(x[:2], x[2:], ddth), atol=1e-11 * (1 + np.abs(tau).max()))
    np.testing.assert_allclose(Manipulator.gravity(arm, x[:2]), arm.gravity(x[:2]), atol=1e-12 * (1 + arm.m1 + arm.m2))


# ------------------------------------------------------------------ the point-mass arm as before
def _seed_forward(arm: Arm, x: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The forward dynamics as the package wrote them before the open model (the seed's formulas in
    their original order of operations)."""
    m1, m2, l1, l2, g = arm.m1, arm.m2, arm.l1, arm.l2, arm.g
    k = m2 * l1 * l2
    th1, th2, d1, d2 = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    c2, s2 = np.cos(th2), np.sin(th2)
    g2 = (m2 * g * l2) * np.cos(th1 + th2)
    m22 = m2 * l2 * l2
    m12 = m22 + k * c2
    m11 = m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2) + (2 * k) * c2
    ks2 = k * s2
    r1 = tau[..., 0] + ks2 * (2 * d1 * d2 + d2 * d2) - ((m1 + m2) * l1 * g * np.cos(th1) + g2)
    r2 = tau[..., 1] - ks2 * d1 * d1 - g2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@given(arms())
def test_the_point_mass_arm_computes_the_seeds_formulas_bit_for_bit(arm):
    rng = np.random.default_rng(0)
    x, tau = rng.uniform(-3, 3, size=(50, 4)), rng.uniform(-30, 30, size=(50, 2))
    a1, a2 = _seed_forward(arm, x, tau)
    f = arm.forward_dynamics(x, tau)
    np.testing.assert_array_equal(f[:, 2], a1)
    np.testing.assert_array_equal(f[:, 3], a2)
    assert arm.point_masses and arm.actuated == (True, True)


def test_the_default_arm_is_the_seeds_with_the_new_parameters_at_rest():
    arm = Arm()
    assert (arm.lc1, arm.lc2, arm.I1, arm.I2, arm.b1, arm.b2, arm.J1, arm.J2, arm.payload) == (
        None, None, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert Arm(lc1=0.5, lc2=0.3) == Arm(lc1=0.5, lc2=0.3)
    assert Arm(lc1=0.5, lc2=0.3).coefficients == Arm().coefficients  # lc = l is the point-mass arm


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize("kw,name", [({"I1": -0.1}, "I1"), ({"b2": -1.0}, "b2"), ({"J1": math.nan}, "J1"),
                                     ({"payload": -2.0}, "payload"), ({"lc1": math.inf}, "lc1"),
                                     ({"I2": "heavy"}, "I2"), ({"actuated": "neither"}, "actuated"),
                                     ({"actuated": (False, False)}, "actuated")])
def test_bad_rigid_arm_parameters_name_the_parameter(kw, name):
    with pytest.raises(InvalidParameterError) as err:
        Arm(**kw)
    assert err.value.parameter == name


def test_a_singular_mass_matrix_is_refused():
    with pytest.raises(InvalidParameterError, match="singular mass matrix"):
        Arm(lc2=0.0)  # link 2's mass on the elbow axis, no inertia: M22 = 0
    Arm(lc2=0.0, I2=0.01)  # an inertia makes it regular


def test_acceleration_control_of_an_underactuated_arm_is_refused():
    from scp_arm import preset

    with pytest.raises(InvalidParameterError, match="needs both joints driven"):
        preset("accel", Arm.acrobot())
    assert preset("torque", Arm.acrobot()).arm.actuated == (False, True)


# ------------------------------------------------------------------ named arms and files
def test_luus_arm_has_the_published_mass_matrix_in_absolute_angles():
    arm = Arm.luus()
    S = np.array([[1.0, 0.0], [1.0, 1.0]])  # φ = (θ1, θ1 + θ2) = S θ
    for th2 in np.linspace(-3, 3, 13):
        c = math.cos(th2)
        m_abs = np.array([[7 / 3, 1.5 * c], [1.5 * c, 4 / 3]])
        np.testing.assert_allclose(arm.mass_matrix([0.4, th2]), S.T @ m_abs @ S, rtol=1e-15, atol=1e-15)
    assert arm.g == 0.0 and np.all(arm.gravity([0.3, 0.2]) == 0.0)


def test_the_acrobot_is_drakes():
    a = Arm.acrobot()
    assert (a.m1, a.m2, a.l1, a.l2, a.lc1, a.lc2, a.I1, a.I2, a.b1, a.b2, a.actuated) == (
        1.0, 1.0, 1.0, 2.0, 0.5, 1.0, 0.083, 0.33, 0.1, 0.1, (False, True))
    assert Arm.pendubot().actuated == (True, False)
    assert Arm.named("seed") == Arm()
    with pytest.raises(InvalidParameterError, match="must be one of"):
        Arm.named("scara")


def test_arms_from_toml_and_json_files(tmp_path):
    toml = tmp_path / "rig.toml"
    toml.write_text('base = "acrobot"\nb1 = 0.0\nJ2 = 0.01\n', encoding="utf-8")
    assert Arm.from_file(toml) == Arm.acrobot(b1=0.0, J2=0.01)
    js = tmp_path / "rig.json"
    js.write_text(json.dumps({"arm": Arm.acrobot(payload=0.5).to_dict()}), encoding="utf-8")
    assert Arm.from_file(js) == Arm.acrobot(payload=0.5)
    bad = tmp_path / "bad.toml"
    bad.write_text("mass = 3\n", encoding="utf-8")
    with pytest.raises(InvalidParameterError, match="unknown keys"):
        Arm.from_file(bad)
    assert Arm(**Arm.acrobot().to_dict()) == Arm.acrobot()


def test_arms_from_urdf():
    assert Arm.from_urdf(DATA / "seed_arm.urdf") == Arm(lc1=0.5, lc2=0.3)
    assert Arm.from_urdf(DATA / "acrobot.urdf") == Arm.acrobot()
    assert Arm.from_urdf(DATA / "acrobot.urdf", g=0.0, actuated="both").g == 0.0


def _urdf(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "arm.urdf"
    path.write_text(text.replace("'", '"'), encoding="utf-8")
    return path


_LINKS = ("<link name='base'/><link name='a'><inertial><origin xyz='0.5 0 0'/><mass value='1'/>"
          "<inertia ixx='0' ixy='0' ixz='0' iyy='0' iyz='0' izz='0.1'/></inertial></link>"
          "<link name='b'><inertial><origin xyz='0.3 {off} 0'/><mass value='1'/>"
          "<inertia ixx='0' ixy='0' ixz='0' iyy='0' iyz='0' izz='0.1'/></inertial></link><link name='tip'/>")
_JOINTS = ("<joint name='j1' type='revolute'><limit effort='1' velocity='1'/><parent link='base'/>"
           "<child link='a'/><axis xyz='0 0 1'/></joint>"
           "<joint name='j2' type='{kind}'><limit effort='1' velocity='1'/><parent link='a'/><child link='b'/>"
           "<origin xyz='1 {y} 0'/><axis xyz='{axis}'/></joint>"
           "<joint name='t' type='fixed'><parent link='b'/><child link='tip'/><origin xyz='0.6 0 0'/></joint>")


@pytest.mark.parametrize("kind,axis,y,off,why", [
    ("prismatic", "0 0 1", "0", "0", "prismatic"), ("revolute", "1 0 0", "0", "0", "not parallel"),
    ("revolute", "0 0 1", "1", "0", "off the arm's convention"), ("revolute", "0 0 1", "0", "0.2", "off the line"),
    ("revolute", "0 0 -1", "0", "0", "opposite directions")])
def test_a_urdf_that_is_no_planar_2r_arm_is_refused(tmp_path, kind, axis, y, off, why):
    text = "<robot name='r'>" + _LINKS.format(off=off) + _JOINTS.format(kind=kind, axis=axis, y=y) + "</robot>"
    with pytest.raises(InvalidParameterError, match=why):
        Arm.from_urdf(_urdf(tmp_path, text))
    good = "<robot name='r'>" + _LINKS.format(off=0) + _JOINTS.format(kind="revolute", axis="0 0 1", y=0) + "</robot>"
    arm = Arm.from_urdf(_urdf(tmp_path, good))
    assert (arm.l1, arm.l2, arm.lc1, arm.lc2, arm.I1, arm.I2) == (1.0, 0.6, 0.5, 0.3, 0.1, 0.1)
