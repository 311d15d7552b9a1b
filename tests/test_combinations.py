"""Every combination class of the problem description is solved by the same engine (scp_arm/docs/problem.md)."""

from __future__ import annotations

import numpy as np
import pytest

from scp_arm import Arm, Constraints, ControlMode, InvalidParameterError, JointBC, Objective, PoseBC, Status, preset
from scp_arm import solve as solve_problem

ARM = Arm()


def solve(problem):
    r = solve_problem(problem, starts=1)
    assert r.status is Status.OPTIMAL, r.message
    assert r.verification.max_dynamics_defect <= 1e-8
    assert r.verification.max_constraint_violation <= 1e-8
    return r


def test_torque_energy_with_ground_pushes_the_path_up():
    # swinging down through θ1 < 0 would put the elbow below the ground
    base = dict(N=30, start=JointBC((0.4, -0.3), label="theta0"), goal=JointBC((0.05, 0.6), label="thetaf"))
    free = solve(preset("torque", **base).replace(flow_tol=None))
    grounded = solve(preset("torque", **base, constraints=Constraints(ground=True)).replace(flow_tol=None))
    y_free = min(ARM.elbow_position(free.x[:, :2])[:, 1].min(), ARM.ee_position(free.x[:, :2])[:, 1].min())
    y_gr = min(ARM.elbow_position(grounded.x[:, :2])[:, 1].min(), ARM.ee_position(grounded.x[:, :2])[:, 1].min())
    assert y_gr >= -1e-9
    if y_free < 0:  # the constraint was needed: it costs effort
        assert grounded.objective >= free.objective - 1e-9


def test_torque_energy_with_acceleration_limits():
    r = solve(preset("torque", N=30, constraints=Constraints(amax=12.0)).replace(flow_tol=None))
    acc = ARM.joint_acceleration(r.x[:-1], r.u)
    assert np.abs(acc).max() <= 12.0 + 1e-7
    assert r.verification.violations["amax"] <= 1e-8


def test_torque_energy_with_velocity_limits():
    r = solve(preset("torque", N=30, constraints=Constraints(vmax=4.0)).replace(flow_tol=None))
    assert np.abs(r.x[:, 2:]).max() <= 4.0 + 1e-9


def test_accel_energy_with_torque_limits_and_ground():
    r = solve(preset("accel", N=30, constraints=Constraints(tau_max=(26.0, 8.0), ground=True)))
    tau = ARM.inverse_dynamics(r.x[:-1, :2], r.x[:-1, 2:], r.u)
    assert np.abs(tau[:, 0]).max() <= 26.0 + 1e-7 and np.abs(tau[:, 1]).max() <= 8.0 + 1e-7


def test_time_optimal_accel_between_two_poses():
    r = solve(preset("time", N=30, start=PoseBC(0.6, 0.3, None, label="pose0"),
                     goal=PoseBC(0.1, 0.5, None, label="posef")).replace(flow_tol=None))
    assert r.objective == r.T and r.T > 0
    assert len(r.branches) == 4
    np.testing.assert_allclose(ARM.ee_position(r.x[-1, :2]), [0.1, 0.5], atol=1e-9)
    assert np.abs(r.u).max() <= 10.0 + 1e-9


def test_torque_energy_with_substeps_and_torque_limits():
    r = solve(preset("torque", N=30, substeps=2, constraints=Constraints(tau_max=35.0)).replace(flow_tol=None))
    one = solve(preset("torque", N=30, substeps=1, constraints=Constraints(tau_max=35.0)).replace(flow_tol=None))
    assert np.abs(r.u).max() <= 35.0 + 1e-9
    assert r.verification.max_flow_defect < one.verification.max_flow_defect / 8.0


@pytest.mark.parametrize("changes,needle", [
    (dict(objective=Objective.TIME, control=ControlMode.TORQUE, constraints=Constraints()), "tau_max"),
    (dict(goal=JointBC((1.0, 3.1), label="thetaf")), "self-collision"),
    (dict(start=JointBC((-0.3, 0.2), label="theta0"), constraints=Constraints(ground=True)), "below the ground"),
    (dict(T=0.5, constraints=Constraints(amax=10.0)), "needs T >="),
])
def test_contradictory_inputs_are_bad_input(changes, needle):
    with pytest.raises(InvalidParameterError, match=needle):
        preset("accel", **changes)
