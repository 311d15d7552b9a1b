"""Convexity verdicts made by the program, every certificate re-checked independently."""

from __future__ import annotations

import numpy as np

from scp_arm import Arm, Constraints, ControlMode, PoseBC, preset
from scp_arm.outputs.convexity_verdicts import analyse

ARM = Arm()


def part(verdict, name):
    return next(p for p in verdict.parts if p.part.startswith(name))


def test_verdicts_of_the_presets():
    assert analyse(preset("accel")).convex is True
    assert "is_dcp() = True, is_qp() = True" in part(analyse(preset("accel")), "dynamics").reason
    for name in ("torque", "time", "ee-pose"):
        assert analyse(preset(name)).convex is False
    assert analyse(preset("ee-pose", goal=PoseBC(0.4, 0.4, None, label="posef"))).convex is False
    # the objective alone is convex in the torque problem (the seed's only valid argument)
    assert part(analyse(preset("torque")), "J =").verdict == "convex"


def test_torque_dynamics_certificate_rechecked():
    problem = preset("torque")
    cert = part(analyse(problem), "dynamics").certificate
    step = problem.replace(N=cert["N"]).step()
    xa, ua, xb, ub = (np.array(cert[k]) for k in ("x_a", "u_a", "x_b", "u_b"))
    assert np.max(np.abs(step(xa[:-1], ua) - xa[1:])) <= 1e-12  # a satisfies the dynamics
    assert np.max(np.abs(step(xb[:-1], ub) - xb[1:])) <= 1e-12  # b satisfies the dynamics
    xm, um = 0.5 * (xa + xb), 0.5 * (ua + ub)
    assert np.max(np.abs(step(xm[:-1], um) - xm[1:])) > 1e-2  # their average does not


def test_ground_certificate_rechecked():
    cert = part(analyse(preset("time")), "y_elbow").certificate
    a, b, m = (np.array(cert[k]) for k in ("a", "b", "midpoint"))
    np.testing.assert_allclose(m, 0.5 * (a + b))

    def feasible(th):
        y_el = ARM.l1 * np.sin(th[0])
        y_ee = y_el + ARM.l2 * np.sin(th[0] + th[1])
        return min(y_el, y_ee) >= 0.0 and abs(th[1]) <= np.pi - 0.01

    assert feasible(a) and feasible(b) and not feasible(m)


def test_pose_certificate_rechecked():
    cert = part(analyse(preset("ee-pose", goal=PoseBC(0.4, 0.4, None, label="posef"))), "goal pose").certificate
    for key in ("a", "b"):
        th = np.array(cert[key])
        x = ARM.l1 * np.cos(th[0]) + ARM.l2 * np.cos(th.sum())
        y = ARM.l1 * np.sin(th[0]) + ARM.l2 * np.sin(th.sum())
        assert abs(x - 0.4) < 1e-12 and abs(y - 0.4) < 1e-12
    m = np.array(cert["midpoint"])
    xm = ARM.l1 * np.cos(m[0]) + ARM.l2 * np.cos(m.sum())
    assert abs(xm - 0.4) > 0.05


def test_time_certificate_rechecked():
    cert = part(analyse(preset("time")), "free final time").certificate

    def step(h, x, u):
        return np.array([x[0] + h * x[2] + h * h / 2 * u[0], x[1] + h * x[3] + h * h / 2 * u[1],
                         x[2] + h * u[0], x[3] + h * u[1]])

    xa, xb = np.array(cert["x_a"]), np.array(cert["x_b"])
    ua, ub = np.array(cert["u_a"]), np.array(cert["u_b"])
    ha, hb = cert["h_a"], cert["h_b"]
    assert all(np.allclose(step(ha, xa[k], ua), xa[k + 1]) for k in range(len(xa) - 1))
    assert all(np.allclose(step(hb, xb[k], ub), xb[k + 1]) for k in range(len(xb) - 1))
    xm, hm, um = 0.5 * (xa + xb), 0.5 * (ha + hb), 0.5 * (ua + ub)
    assert max(np.max(np.abs(step(hm, xm[k], um) - xm[k + 1])) for k in range(len(xm) - 1)) > 1e-3


def test_mixed_limit_certificate_rechecked():
    problem = preset("torque", constraints=Constraints(amax=10.0))
    cert = part(analyse(problem), "|θ̈_i| ≤ amax").certificate
    xa, ua, xb, ub = (np.array(cert[k]) for k in ("x_a", "u_a", "x_b", "u_b"))
    assert np.all(np.abs(ARM.joint_acceleration(xa, ua)) <= 10.0)
    assert np.all(np.abs(ARM.joint_acceleration(xb, ub)) <= 10.0)
    assert np.max(np.abs(ARM.joint_acceleration(0.5 * (xa + xb), 0.5 * (ua + ub)))) > 10.0


def test_torque_limit_certificate_under_accel_control():
    problem = preset("accel", control=ControlMode.ACCEL, constraints=Constraints(tau_max=20.0))
    cert = part(analyse(problem), "|τ_i| ≤ tau_max").certificate
    xa, ua, xb, ub = (np.array(cert[k]) for k in ("x_a", "u_a", "x_b", "u_b"))
    tau = lambda x, a: ARM.inverse_dynamics(x[:2], x[2:], a)  # noqa: E731
    assert np.all(np.abs(tau(xa, ua)) <= 20.0) and np.all(np.abs(tau(xb, ub)) <= 20.0)
    assert np.max(np.abs(tau(0.5 * (xa + xb), 0.5 * (ua + ub)))) > 20.0

