"""Reliability over random problems: every result is either optimal AND verified in continuous
time, or carries a non-optimal status with a reason. Zero unverified "optimal" results.

Continuous-time verification here: the exact flow from every node (solve_ivp, rtol 1e-10)
meets the next node within the RK4 error the transcription promises — estimated independently
by Richardson extrapolation, |F_s − F_2s|·16/15 with s and 2s substeps (factor 2 of slack) —,
and the path constraints hold between the nodes (8 points per interval) within the bound
below. Constraints are imposed at the nodes (scp_arm/docs/problem.md), so an active bound may be exceeded
between two nodes by at most the parabola bound h²/8 · max|q̈|, q the constrained quantity
(θ2: |θ̈2|; heights y: ≤ (l1 + l2)(|θ̈|₁ + |θ̇|₁²)) — 1e-2 and more at N = 30. That is the
transcription, reported in every result; the check asserts the excursion stays within that
bound (with a factor 2). Four RK4 substeps per interval at N = 30.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from scp_arm import Arm, Constraints, ControlMode, JointBC, PoseBC, Status, preset, solve

SUBSTEPS = 4
ARM = Arm()
pytestmark = pytest.mark.slow


def excursion_bound(result) -> float:
    """2 · h²/8 · (a bound on the second time derivative of every constrained quantity)."""
    h = result.T / result.N
    x = result.x
    acc = ARM.joint_acceleration(x[:-1], result.u) if result.problem.control is ControlMode.TORQUE else result.u
    a1 = float(np.max(np.sum(np.abs(acc), axis=1)))
    v1 = float(np.max(np.sum(np.abs(x[:, 2:]), axis=1)))
    qdd = max(float(np.max(np.abs(acc))), (ARM.l1 + ARM.l2) * (a1 + v1 * v1))
    return 2.0 * h * h / 8.0 * qdd + 1e-9


def flow_bound(result) -> float:
    """2 · the Richardson estimate of the per-interval RK4 error; under acceleration control the
    ZOH step is exact, so the flow defect is the discrete defect (gated at 1e-8)."""
    if result.problem.control is not ControlMode.TORQUE:
        return 1e-8
    from scp_arm import TorqueModel
    from scp_arm.problem.transcription import RK4

    h, s = result.T / result.N, SUBSTEPS
    model = TorqueModel(ARM)
    xs, us = result.x[:-1], result.u
    est = np.max(np.abs(RK4(model, h, s)(xs, us) - RK4(model, h, 2 * s)(xs, us))) * 16.0 / 15.0
    return 2.0 * float(est) + 1e-9


def check(result) -> None:
    if result.status is Status.OPTIMAL:
        v = result.verification
        assert v is not None
        assert v.max_dynamics_defect <= 1e-8 and v.max_constraint_violation <= 1e-8
        assert v.max_flow_defect <= flow_bound(result), (v.max_flow_defect, flow_bound(result))
        assert v.max_refined_violation <= excursion_bound(result), (v.max_refined_violation,
                                                                    excursion_bound(result))
    else:
        assert result.message, "a non-optimal result must say why"


theta2 = st.floats(-math.pi + 0.2, math.pi - 0.2)
theta1 = st.floats(-0.5, math.pi + 0.5)


@settings(max_examples=8)
@given(theta1, theta2, theta1, theta2)
def test_random_joint_moves_torque(a1, a2, b1, b2):
    r = solve(preset("torque", N=30, substeps=SUBSTEPS, start=JointBC((a1, a2), label="theta0"),
                     goal=JointBC((b1, b2), label="thetaf")), starts=1)
    check(r)


@st.composite
def positions(draw):
    r = draw(st.floats(0.25, 0.78))
    phi = draw(st.floats(0.15, math.pi - 0.15))
    return r * math.cos(phi), r * math.sin(phi)


@settings(max_examples=5)
@given(positions(), positions())
def test_random_pose_moves_with_ground(p0, pf):
    problem = preset("accel", N=30, start=PoseBC(*p0, None, label="pose0"),
                     goal=PoseBC(*pf, None, label="posef"), constraints=Constraints(ground=True))
    r = solve(problem, starts=1)
    check(r)
    for b in r.branches:
        assert b.status is Status.OPTIMAL or b.reason, "a branch that is not optimal must say why"


@settings(max_examples=5)
@given(theta1, theta2, theta1, theta2)
def test_random_time_optimal_accel(a1, a2, b1, b2):
    assume(max(abs(b1 - a1), abs(b2 - a2)) > 0.05)
    start, goal = JointBC((a1, a2), label="theta0"), JointBC((b1, b2), label="thetaf")
    r = solve(preset("time", N=30, start=start, goal=goal, constraints=Constraints(amax=10.0)))
    check(r)
    if r.status is Status.OPTIMAL:  # without ground constraints the bound is attained on an even grid
        assert r.certificate.gap_s <= 1e-7


def test_success_rate_on_seeded_random_moves():
    """The properties above hold for any status; this asserts how often the answer is optimal:
    every one of 10 seeded random torque moves (N = 30, four RK4 substeps) and 6 seeded random
    time-optimal moves with ground constraints is solved to a verified optimum."""
    rng = np.random.default_rng(2026)
    results = []
    for _ in range(10):
        a, b = rng.uniform([-0.5, -2.5], [2.5, 2.5]), rng.uniform([-0.5, -2.5], [2.5, 2.5])
        results.append(solve(preset("torque", N=30, substeps=SUBSTEPS, start=JointBC(tuple(a), label="theta0"),
                                    goal=JointBC(tuple(b), label="thetaf")), starts=1))
    for _ in range(6):
        a, b = rng.uniform([0.3, -1.5], [2.5, 1.5]), rng.uniform([0.3, -1.5], [2.5, 1.5])
        results.append(solve(preset("time", N=30, start=JointBC(tuple(a), label="theta0"),
                                    goal=JointBC(tuple(b), label="thetaf"))))
    for r in results:
        check(r)
    failed = [r.message for r in results if r.status is not Status.OPTIMAL]
    assert not failed, failed
