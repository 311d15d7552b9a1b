"""The verification's reference flow and open-loop simulation (RK4 with step doubling, Newton on
the shooting equations) against an independent ODE solver (scipy's DOP853 at tight tolerances)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from scp_arm import Arm, JointBC, preset, solve
from scp_arm.problem.transcription import RK4
from scp_arm.results.verify import _flow_from_nodes, _open_loop, _sequential


def _dop853(problem, x0, u, h):
    sol = solve_ivp(lambda _t, y: problem.model.f(y, u), (0.0, h), x0, method="DOP853", rtol=1e-12, atol=1e-13)
    return sol.y[:, -1]


@pytest.mark.parametrize("arm, a, b", [(Arm(), (0.1, 0.5), (1.0, 1.9)),
                                       (Arm(m1=1.2, m2=2.0, l1=0.4, l2=0.55), (-0.5, 1.0), (0.8, -0.6))])
def test_reference_flow_and_open_loop_match_an_independent_ode_solver(arm, a, b):
    problem = preset("torque", arm, N=30, start=JointBC(a, label="theta0"),
                     goal=JointBC(b, label="thetaf")).replace(flow_tol=None)
    r = solve(problem, starts=1, verify_continuous=False)
    h = problem.h
    flows, substeps = _flow_from_nodes(problem, h, r.x, r.u, 8)
    assert flows.shape == (9, 30, 4) and substeps % 8 == 0 and substeps >= 64
    exact = np.array([_dop853(problem, r.x[k], r.u[k], h) for k in range(30)])
    np.testing.assert_allclose(flows[-1], exact, rtol=0, atol=1e-9)
    assert np.max(np.abs(flows[-1] - r.x[1:])) > 1e-6  # the RK4 step's own error, well above that
    ol = _open_loop(problem, h, r.x, r.u, substeps)  # Newton on the shooting equations
    # the flow's last samples are the first sweep of the shooting, bit for bit
    np.testing.assert_array_equal(_open_loop(problem, h, r.x, r.u, substeps, flows[-1]), ol)
    seq = _sequential(RK4(problem.model, h, substeps), r.x[0], r.u, 30)
    np.testing.assert_allclose(ol, seq, rtol=0, atol=1e-9)
    ref = [r.x[0]]
    for k in range(30):
        ref.append(_dop853(problem, ref[-1], r.u[k], h))
    ref = np.array(ref)  # the open loop is unstable: differences of 1e-12 grow along it
    np.testing.assert_allclose(ol, ref, rtol=0, atol=1e-7 * (1 + np.abs(ref).max()))


def test_the_flow_under_acceleration_control_is_the_closed_form():
    problem = preset("accel", N=12)
    r = solve(problem)
    flows, substeps = _flow_from_nodes(problem, problem.h, r.x, r.u, 4)
    assert substeps == 0
    np.testing.assert_allclose(flows[-1], r.x[1:], atol=1e-12)  # the exact ZOH step


def test_the_open_loop_stops_a_sweep_early_with_the_same_trajectory(monkeypatch):
    # the seed's move (drift ≈ 0.29): the last correction's predicted residual is below DRIFT_TOL,
    # so the sweep that would only confirm it is skipped; the answer is the one converged to ATOL
    import scp_arm.results.verify as verify_mod

    problem = preset("torque", N=100).replace(flow_tol=None)
    r = solve(problem, starts=1, verify_continuous=False)
    h = problem.h
    flows, substeps = _flow_from_nodes(problem, h, r.x, r.u, 8)
    calls = []
    real = RK4.__call__

    def counted(self, x, u):
        calls.append(self.substeps)
        return real(self, x, u)

    monkeypatch.setattr(RK4, "__call__", counted)
    early = _open_loop(problem, h, r.x, r.u, substeps, flows[-1])
    n_early = calls.count(substeps)
    monkeypatch.setattr(verify_mod, "DRIFT_TOL", 0.0)  # converge to ATOL, as before the early stop
    calls.clear()
    full = _open_loop(problem, h, r.x, r.u, substeps, flows[-1])
    assert calls.count(substeps) == n_early + 1
    np.testing.assert_allclose(early, full, rtol=0, atol=1e-9 * (1 + np.abs(full).max()))  # DRIFT_TOL
    seq = _sequential(RK4(problem.model, h, substeps), r.x[0], r.u, 100)
    np.testing.assert_allclose(early, seq, rtol=0, atol=1e-9 * (1 + np.abs(seq).max()))
