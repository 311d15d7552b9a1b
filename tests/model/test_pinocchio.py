"""The rigid arm against Pinocchio (the [robots] extra, installed in CI): M, RNEA, its derivatives and
ABA for random arms built as Pinocchio models, and the shipped URDFs read by Pinocchio itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import rigid_arms, states
from hypothesis import given
from hypothesis import strategies as st

from scp_arm import Arm

DATA = Path(__file__).resolve().parent.parent / "data"

pin = pytest.importorskip("pinocchio", reason="the [robots] extra (Pinocchio) cross-checks the dynamics")


def _pinocchio_model(arm: Arm):
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "shoulder")
    model.appendBodyToJoint(j1, pin.Inertia(arm.m1, np.array([arm.com1, 0, 0]), np.diag([0, 0, arm.I1])),
                            pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([arm.l1, 0, 0])), "elbow")
    model.appendBodyToJoint(j2, pin.Inertia(arm.m2, np.array([arm.com2, 0, 0]), np.diag([0, 0, arm.I2])),
                            pin.SE3.Identity())
    model.appendBodyToJoint(j2, pin.Inertia(arm.payload, np.array([arm.l2, 0, 0]), np.zeros((3, 3))),
                            pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, -arm.g, 0.0])
    model.armature = np.array([arm.J1, arm.J2])
    return model


def _check_against_pinocchio(arm: Arm, model, q, v, a, tol: float = 1e-10) -> None:
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(arm.mass_matrix(q), M, atol=tol * (1 + np.abs(M).max()))
    damping = arm.friction(v)  # Pinocchio's RNEA carries no joint damping
    tau = pin.rnea(model, data, q, v, a)
    np.testing.assert_allclose(arm.inverse_dynamics(q, v, a) - damping, tau, atol=tol * (1 + np.abs(tau).max()))
    np.testing.assert_allclose(arm.bias(q, v) - damping, pin.nonLinearEffects(model, data, q, v),
                               atol=tol * (1 + np.abs(tau).max()))
    np.testing.assert_allclose(arm.gravity(q), pin.computeGeneralizedGravity(model, data, q),
                               atol=tol * (1 + np.abs(tau).max()))
    dq, dv, da = pin.computeRNEADerivatives(model, data, q, v, a)
    _, jac = arm.inverse_dynamics_jacobian(q, v, a)
    scale = 1 + np.abs(jac).max()
    np.testing.assert_allclose(jac[:, :2], dq, atol=tol * scale)
    np.testing.assert_allclose(jac[:, 2:4] - np.diag([arm.b1, arm.b2]), dv, atol=tol * scale)
    np.testing.assert_allclose(jac[:, 4:], np.triu(da) + np.triu(da, 1).T, atol=tol * scale)
    # forward dynamics: Pinocchio's ABA with the damping as an external joint torque
    acc = pin.aba(model, data, q, v, arm.input_matrix @ np.array([1.5, -0.7]) - damping)
    np.testing.assert_allclose(arm.joint_acceleration(np.concatenate([q, v]), [1.5, -0.7]), acc,
                               atol=tol * (1 + np.abs(acc).max()))


@given(states(), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), rigid_arms())
def test_dynamics_and_rnea_derivatives_agree_with_pinocchio(x, a1, a2, arm):
    _check_against_pinocchio(arm, _pinocchio_model(arm), x[:2], x[2:], np.array([a1, a2]))


@pytest.mark.parametrize("name,arm", [("seed_arm.urdf", Arm()), ("acrobot.urdf", Arm.acrobot())])
def test_the_shipped_urdfs_through_pinocchio_are_our_arms(name, arm):
    # Pinocchio reads the URDF itself; gravity along −(the arm's up): −y for axes along z, else −z
    model = pin.buildModelFromUrdf(str(DATA / name))
    model.gravity.linear = np.array([0.0, -arm.g, 0.0]) if name == "seed_arm.urdf" else np.array([0, 0, -arm.g])
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, v, a = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2), rng.uniform(-10, 10, 2)
        _check_against_pinocchio(arm, model, q, v, a)
