"""Result.sample: the exact flow between the nodes, checked against an independent integration."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from scp_arm import InvalidParameterError, preset, solve


@pytest.mark.slow
def test_torque_sample_matches_an_independent_flow_at_400_points() -> None:
    r = solve(preset("torque", N=40), starts=1)
    t = np.linspace(0.0, r.T, 400)
    xs = r.sample(t)
    h, model = r.T / r.N, r.problem.model
    for tt, xv in zip(t, xs):
        k = min(int(tt / h), r.N - 1)
        tau = tt - k * h
        ref = r.x[k] if tau == 0 else solve_ivp(lambda _t, y, k=k: model.f(y, r.u[k]), (0.0, tau), r.x[k],
                                                method="Radau", rtol=1e-12, atol=1e-13).y[:, -1]
        np.testing.assert_allclose(xv, ref, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(r.sample(r.t[:-1]), r.x[:-1])  # at the nodes: the nodes
    # at t = T: the flow from node N−1, which differs from x_N by the flow defect the verification reports
    assert np.max(np.abs(r.sample(r.T)[0] - r.x[-1])) == pytest.approx(
        np.max(np.abs(r.sample(r.T - 1e-15)[0] - r.x[-1])), rel=1e-3)


def test_accel_sample_is_the_closed_form_and_the_interpolant_is_reusable() -> None:
    r = solve(preset("accel", N=20))
    x_of = r.interpolant()
    np.testing.assert_allclose(x_of(r.t), r.x, rtol=0, atol=1e-12)  # exact ZOH: the flow hits every node
    t = 0.37
    k = int(t / r.problem.h)
    tau = t - k * r.problem.h
    th = r.x[k, :2] + r.x[k, 2:] * tau + 0.5 * r.u[k] * tau**2
    np.testing.assert_allclose(x_of(t)[:2], th, rtol=0, atol=1e-15)
    assert x_of(t).shape == (4,) and x_of([t]).shape == (1, 4)  # a scalar time is one state
    with pytest.raises(InvalidParameterError):
        r.sample(2.5)
    with pytest.raises(InvalidParameterError):
        r.sample(float("nan"))
