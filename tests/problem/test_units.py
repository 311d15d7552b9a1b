"""The torque unit the solvers work in (scp_arm.problem.units): 1 where they are tuned, a power of
two elsewhere, and a problem in another unit has the same motions."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from scp_arm import Constraints, preset
from scp_arm.problem.units import TUNED_TORQUE, characteristic_torque, cost_unit, in_torque_unit, torque_unit


def _scaled(k: float):
    p = preset("torque", N=10)
    return p.replace(arm=replace(p.arm, m1=p.arm.m1 * k, m2=p.arm.m2 * k))


def test_the_default_arm_and_acceleration_control_keep_newton_metres() -> None:
    assert torque_unit(preset("torque")) == 1.0 and torque_unit(preset("accel")) == 1.0
    assert 1.0 < characteristic_torque(preset("torque").arm) < 1000.0
    assert cost_unit(preset("time", control="torque", constraints=Constraints(tau_max=(1e-3, 1e-3)))) == 1.0


@settings(max_examples=50, deadline=None)
@given(st.floats(-5.0, 5.5))
def test_the_unit_is_a_power_of_two_that_brings_the_arm_into_the_tuned_range(log10_k: float) -> None:
    p = _scaled(10.0**log10_k)
    unit = torque_unit(p)
    assert math.log2(unit) == round(math.log2(unit))
    tau = characteristic_torque(in_torque_unit(p, unit).arm)
    assert TUNED_TORQUE[0] <= tau <= TUNED_TORQUE[1]
    assert cost_unit(p) == unit**2


@settings(max_examples=30, deadline=None)
@given(st.integers(-18, 18), st.floats(-3, 3), st.floats(-3, 3), st.floats(-5, 5), st.floats(-5, 5),
       st.floats(-50, 50), st.floats(-50, 50))
def test_a_problem_in_another_unit_has_the_same_accelerations_bit_for_bit(p2: int, a: float, b: float, c: float,
                                                                         d: float, t1: float, t2: float) -> None:
    """Masses and torques divided by 2^p: M, c, g scale exactly, θ̈ = M⁻¹(τ − c − g) is the same number."""
    unit = 2.0**p2
    p = preset("torque", constraints=Constraints(tau_max=(30.0, 10.0)))
    q = in_torque_unit(p, unit)
    x, tau = np.array([a, b, c, d]), np.array([t1, t2])
    assert np.array_equal(q.model.f(x, tau / unit), p.model.f(x, tau))
    assert q.constraints.tau_max == (30.0 / unit, 10.0 / unit)
