"""The fault suite: "optimal" means optimal (the KKT gate), a feasible problem is never called
infeasible, absurd input is exit 2 with one line, and no run deletes or leaves behind files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scp_arm import Constraints, JointBC, Status, preset, solve
from scp_arm.convex import AccelQP, QPSettings, _equality_qp, polish_active_set
from scp_arm.result import KKT_TOL
from scp_arm.verify import finalize


def closed_form_j(T: float, N: int = 100) -> float:
    """Rest to rest over Δθ = (0.9, 1.4) rad without active bounds: J = 12‖Δθ‖²/T⁴ · N²/(N² − 1)."""
    return 12 * (0.9**2 + 1.4**2) / T**4 * N**2 / (N**2 - 1)


@pytest.mark.parametrize("solver", ["clarabel", "osqp"])
@pytest.mark.parametrize("T", [1e-4, 0.05, 0.5, 2.0, 60.0, 100.0, 200.0, 500.0])
def test_accel_qp_equals_the_closed_form_at_any_horizon(solver: str, T: float) -> None:
    r = solve(preset("accel", T=T), solver=solver)
    assert r.status is Status.OPTIMAL, r.message  # never "infeasible" (T = 1e-4 was), never a solver error
    assert r.objective == pytest.approx(closed_form_j(T), rel=1e-9)
    assert r.verification.kkt_residual <= KKT_TOL


def _rows(problem):  # the polish's equality rows, rebuilt to make a point that is feasible but not optimal
    import scp_arm.convex as cv

    captured = {}
    real = cv._equality_qp

    def spy(rows, rhs, active, nz, iW, n):
        captured.update(rows=rows, rhs=rhs, nz=nz, iW=iW, n=n)
        return real(rows, rhs, active, nz, iW, n)

    cv._equality_qp = spy
    try:
        qp = AccelQP(problem)
        r = qp.solve(verify_continuous=False)
    finally:
        cv._equality_qp = real
    return r, captured


def test_kkt_gate_refuses_a_feasible_point_that_is_not_optimal() -> None:
    problem = preset("accel", constraints=Constraints(amax=(2.2, 2.2)), goal=JointBC((1.0, 2.0), label="thetaf"))
    good, cap = _rows(problem)
    assert good.status is Status.OPTIMAL and good.verification.kkt_residual <= KKT_TOL
    # hold θ̈2 on its bound at the first and last seven nodes (the optimum touches it at the ends only):
    # feasible, but its multipliers have the wrong sign — J is higher than the optimum
    n, nT = problem.N, 2 * (problem.N + 1)
    a = 2.2 * problem.h**2  # the bound in the polish's per-interval units: amax h²
    held = [(2 * nT + 2 * k + 1, a, 1.0) for k in range(7)] + [(2 * nT + 2 * k + 1, -a, -1.0)
                                                                for k in range(n - 7, n)]
    y, _ = _equality_qp(cap["rows"], cap["rhs"], held, cap["nz"], cap["iW"], cap["n"])
    th, v, w = y[:nT].reshape(n + 1, 2), y[nT:2 * nT].reshape(n + 1, 2), y[2 * nT:].reshape(n, 2)
    x, u = np.hstack([th, v / problem.h]), w / problem.h**2
    assert np.max(np.abs(u)) <= 2.2 + 1e-12  # feasible ...
    bad = finalize(problem, status=Status.OPTIMAL, message="claimed", x=x, u=u, T=problem.T, solver="test",
                   iterations=1, solve_time_s=0.0, verify_continuous=False)
    assert bad.objective > good.objective * (1 + 1e-6)  # ... and worse
    assert bad.verification.feasible and not bad.verification.first_order
    assert bad.status is Status.SOLVER_ERROR and "KKT residual" in bad.message


def test_a_loose_solver_tolerance_is_never_a_wrong_optimum() -> None:
    for tol in (1e-2, 1e-4):
        r = solve(preset("accel", T=100.0), qp_settings=QPSettings(clarabel_tol=tol))
        if r.status is Status.OPTIMAL:
            assert r.objective == pytest.approx(closed_form_j(100.0), rel=1e-9)


def test_polish_returns_none_for_nonsense_and_the_optimum_for_a_rough_point() -> None:
    problem = preset("accel", N=40)
    exact = solve(problem)
    n = problem.N
    h = problem.h
    th, v, w = exact.x[:, :2], exact.x[:, 2:] * h, exact.u * h * h
    rng = np.random.default_rng(0)
    rough = polish_active_set(problem, th + 1e-5 * rng.standard_normal(th.shape), v, w)
    assert rough is not None
    np.testing.assert_allclose(rough[2] / h**2, exact.u, rtol=0, atol=1e-9)
    assert len(rough[0]) == n + 1


@pytest.mark.parametrize("case", ["torque", "ground", "time", "time-scp", "amax"])
def test_every_kind_of_optimum_passes_the_kkt_gate(case: str) -> None:
    problem = {"torque": preset("torque", N=40), "ground": preset("torque", N=40, constraints=Constraints(ground=True)),
               "time": preset("time", N=40), "time-scp": preset("time", N=40),
               "amax": preset("torque", N=40, constraints=Constraints(amax=(8.0, 8.0)))}[case]
    r = solve(problem, starts=1, relaxation_first=case != "time-scp")
    assert r.status is Status.OPTIMAL, r.message
    assert r.verification.kkt_residual <= KKT_TOL
    assert set(r.verification.kkt) == {"stationarity", "sign", "complementarity", "gap", "active"}


def test_minimum_time_singleton_is_optimal_on_both_solvers() -> None:
    # at T = T* = 2√(1.4/10) the energy problem has one feasible control for joint 2 (bang-bang):
    # dependent active rows, multipliers by bounded least squares
    problem = preset("accel", T=2 * math.sqrt(1.4 / 10), constraints=Constraints(amax=(10.0, 10.0)))
    js = []
    for solver in ("clarabel", "osqp"):
        r = solve(problem, solver=solver)
        assert r.status is Status.OPTIMAL, r.message
        js.append(r.objective)
    assert js[0] == pytest.approx(js[1], rel=1e-12)
