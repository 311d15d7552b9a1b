"""The resolved transcription: per-interval RK4 substeps from the error estimate, their exact
derivatives, the solve that re-grids until the exact flow is met, the gate, and the raw grid."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import fd_jacobian, states, torques
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from scp_arm import Arm, JointBC, Status, TorqueModel, preset, solve
from scp_arm.cli import main
from scp_arm.methods.local_solve import FLOW_SAFETY
from scp_arm.problem.transcription import RK4, SUBSTEP_LADDER, choose_substeps
from scp_arm.results.verify import flow_gate

MODEL = TorqueModel(Arm())
TOL = 1e-6


def exact_flow(model: TorqueModel, h: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The state after h [s] under the held torque u, DOP853 at rtol 1e-12."""
    sol = solve_ivp(lambda _t, z: model.f(z, u), (0.0, h), x, method="DOP853", rtol=1e-12, atol=1e-13)
    assert sol.success
    return sol.y[:, -1]


@given(x=states(), u1=torques, u2=torques, h=st.floats(0.02, 0.1))
def test_the_chosen_substeps_meet_the_tolerance_and_the_rung_below_does_not(x, u1, u2, h) -> None:
    """Against DOP853: the count chosen for tol meets it to the estimate's accuracy, and strictly at
    the solver's margin (FLOW_SAFETY × tol); the ladder's rung below it is estimated above tol and
    truly misses it. (On 1500 random intervals: the chosen count's error at most 1.0015 tol, the rung
    below's at least 1.0003 tol.)"""
    u = np.array([u1, u2])
    exact = exact_flow(MODEL, h, x, u)
    s = int(choose_substeps(MODEL, h, x[None], u[None], TOL)[0])
    assert s in SUBSTEP_LADDER
    assert np.max(np.abs(RK4(MODEL, h, s)(x, u) - exact)) <= 1.05 * TOL
    safe = int(choose_substeps(MODEL, h, x[None], u[None], FLOW_SAFETY * TOL)[0])
    assert np.max(np.abs(RK4(MODEL, h, safe)(x, u) - exact)) <= TOL
    if s > 1:
        below = SUBSTEP_LADDER[SUBSTEP_LADDER.index(s) - 1]
        coarse, fine = RK4(MODEL, h, below)(x, u), RK4(MODEL, h, 2 * below)(x, u)
        assert np.max(np.abs(coarse - fine)) * 16 / 15 > TOL  # why it was passed over
        assert np.max(np.abs(coarse - exact)) > 0.95 * TOL  # fewer substeps would not do


def test_choose_substeps_respects_minimum_and_maximum() -> None:
    x = np.array([[0.3, -1.0, 6.0, -8.0], [0.0, 0.0, 0.0, 0.0]])
    u = np.array([[30.0, -20.0], [0.0, 0.0]])
    free = choose_substeps(MODEL, 0.1, x, u, TOL)
    assert free[0] > free[1] >= 1  # the fast interval gets the steps
    floor = choose_substeps(MODEL, 0.1, x, u, TOL, minimum=np.array([1, 12]))
    assert floor[1] >= 12 and floor[0] == free[0]
    capped = choose_substeps(MODEL, 0.1, x, u, TOL, maximum=4)
    assert capped.max() <= 4


def test_a_grid_of_equal_counts_is_the_uniform_path_and_per_interval_counts_match_row_by_row() -> None:
    assert RK4(MODEL, 0.05, (4, 4, 4)).substeps == 4 and not RK4(MODEL, 0.05, [4, 4]).per_interval
    rng = np.random.default_rng(3)
    counts = (1, 3, 8, 2, 5)
    x = rng.uniform(-2, 2, (5, 4))
    u = rng.uniform(-20, 20, (5, 2))
    grid = RK4(MODEL, 0.07, counts)
    xn, jx, ju, jh = grid.jacobians_h(x, u)
    for k, c in enumerate(counts):
        one = RK4(MODEL, 0.07, c)
        yk, ax, au, ah = one.jacobians_h(x[k], u[k])
        np.testing.assert_allclose(grid(x, u)[k], one(x[k], u[k]), rtol=1e-15, atol=1e-15)
        for a, b in ((xn[k], yk), (jx[k], ax), (ju[k], au), (jh[k], ah)):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_the_exact_derivatives_of_a_non_uniform_grid_against_finite_differences() -> None:
    rng = np.random.default_rng(7)
    counts = (1, 2, 6, 12)
    h = 0.08
    x = rng.uniform(-2, 2, (4, 4))
    u = rng.uniform(-25, 25, (4, 2))
    w = rng.normal(size=(4, 4))
    _, jx, ju, jh = RK4(MODEL, h, counts).jacobians_h(x, u)
    hess = RK4(MODEL, h, counts).hessian(x, u, w)
    for k, c in enumerate(counts):
        def flow(z, k=k, c=c, hh=h):
            return RK4(MODEL, hh, c)(z[:4], z[4:])

        z = np.concatenate([x[k], u[k]])
        fd = fd_jacobian(flow, z)
        np.testing.assert_allclose(jx[k], fd[:, :4], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(ju[k], fd[:, 4:], rtol=1e-6, atol=1e-6)
        eps = 1e-6
        fd_h = (RK4(MODEL, h + eps, c)(x[k], u[k]) - RK4(MODEL, h - eps, c)(x[k], u[k])) / (2 * eps)
        np.testing.assert_allclose(jh[k], fd_h, rtol=1e-6, atol=1e-6)

        def grad(z, k=k, c=c):  # ∇_(x,u) of w·F, from the exact Jacobians
            _, gx, gu, _ = RK4(MODEL, h, c).jacobians_h(z[:4], z[4:], with_h=False)
            return w[k] @ np.concatenate([gx, gu], axis=-1)

        np.testing.assert_allclose(hess[k], fd_jacobian(grad, z), rtol=1e-5, atol=1e-5)


def test_the_raw_grid_reproduces_the_one_step_answers_bit_for_bit() -> None:
    """flow_tol=None: the fixed one-step grid of earlier releases (numbers measured there)."""
    raw = solve(preset("torque"), starts=1, flow_tol=None)
    assert raw.problem.substeps == 1 and raw.problem.flow_tol is None
    assert raw.objective == pytest.approx(146.86692923333803, rel=1e-14, abs=0) and raw.iterations == 6
    also = solve(preset("torque", N=40).replace(flow_tol=None), starts=1)
    assert also.objective == pytest.approx(147.45038349879337, rel=1e-14, abs=0)


def test_the_seed_move_at_n_100_is_the_resolved_optimum() -> None:
    r = solve(preset("torque", N=100))
    v = r.verification
    assert r.status is Status.OPTIMAL and r.problem.resolved
    assert v.max_flow_defect <= 1e-6 and math.isfinite(v.open_loop_drift)
    # the resolved optimum, independently: the answer re-solved on 32 uniform substeps (flow ~1e-10)
    fine = solve(preset("torque", N=100, substeps=32).replace(flow_tol=None), guess=r, starts=1)
    assert fine.verification.max_flow_defect < 1e-8
    assert abs(r.objective - fine.objective) <= 1e-6
    assert fine.objective == pytest.approx(1.3731880127, abs=2e-10)
    assert r.local_optima[0].resolved and r.local_optima[0].objective == pytest.approx(r.objective, rel=1e-12)
    assert "substeps" in r.summary() and "drift" in r.summary()


def test_the_gate_demotes_an_optimal_motion_that_misses_the_flow() -> None:
    raw = solve(preset("torque", N=30), starts=1, flow_tol=None)
    assert raw.status is Status.OPTIMAL and raw.verification.max_flow_defect > 1e-3
    claimed = replace(raw, problem=raw.problem.replace(flow_tol=1e-6))
    gated = flow_gate(claimed)
    assert gated.status is Status.SOLVER_ERROR and gated.message.startswith("not resolved")
    assert flow_gate(raw) is raw  # the raw grid claims nothing about the flow


@pytest.mark.slow
def test_a_swing_where_the_one_step_optimum_is_an_artifact() -> None:
    """A fast swing of another arm (issue 32's example): the one-step grid's best motion misses
    the arm's flow by rad; the default answer is resolved — 0.7477487, below the 0.7536 that IPOPT
    from 40 starts at 16 substeps did not beat (the probes run here: the best refined optimum is
    below the cheapest screened cost), and 0.74774873 again on 32 uniform substeps — and its listed
    optima carry resolved values or say they are not."""
    p = preset("torque", Arm(m1=1.4085, m2=1.9973, l1=0.3248, l2=0.3566), N=60, T=2.877,
               start=JointBC((0.9715, 0.6559), label="theta0"), goal=JointBC((0.0034, -1.4747), label="thetaf"))
    r = solve(p)
    assert r.status is Status.OPTIMAL and r.verification.max_flow_defect <= 1e-6
    assert r.objective == pytest.approx(0.7477487, rel=1e-6)
    best = r.local_optima[0]
    assert best.resolved and best.objective == pytest.approx(r.objective, rel=1e-12)
    assert all(o.objective >= r.objective * (1 - 1e-9) for o in r.local_optima if o.resolved)
    raw = solve(p, flow_tol=None, starts=1, guess=r)  # the resolved motion on one step per interval
    assert raw.verification.max_flow_defect > 0.1  # the one-step grid is not the arm here
    raw_best = solve(p, flow_tol=None)
    assert raw_best.objective < 0.9 * r.objective or raw_best.verification.max_flow_defect > 1e-3


@pytest.mark.slow
def test_free_time_resolves_with_the_horizon() -> None:
    """Time-optimal under |τ| ≤ 30 (the CLI's ``solve time --control torque --tau-max 30``): the
    grid follows the horizon; the answer within 1e-5 of the 8-uniform-substep re-solve from it."""
    base = preset("time", control="torque", N=50)
    r = solve(base.replace(constraints=replace(base.constraints, tau_max=30.0, amax=None)))
    assert r.status is Status.OPTIMAL and r.problem.resolved and r.verification.max_flow_defect <= 1e-6
    fine = solve(r.problem.replace(substeps=8, flow_tol=None), guess=r, starts=1)
    assert fine.status is Status.OPTIMAL and fine.verification.max_flow_defect < 1e-7
    assert r.T == pytest.approx(fine.T, rel=1e-5)


def test_cli_flow_tol(capsys) -> None:
    assert main(["solve", "torque", "--N", "40", "--starts", "1", "--flow-tol", "none"]) == 0
    out = capsys.readouterr()
    assert "raw grid" in out.out and "--flow-tol" in out.err  # the raw grid says what it is, and warns
    assert main(["solve", "torque", "--N", "40", "--starts", "1"]) == 0
    out = capsys.readouterr()
    assert "substeps" in out.out and "--flow-tol" not in out.err
    assert main(["solve", "torque", "--N", "30"]) == 0  # the search: resolved optima, and the others say so
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  local optimum")]
    assert lines[0].startswith("  local optimum 1: J = ") and "not resolved" not in lines[0]
    assert all(" J = " in ln or ("J ≈ " in ln and "(not resolved)" in ln) for ln in lines)
    assert main(["solve", "torque", "--flow-tol", "2"]) == 2
    assert "flow_tol" in capsys.readouterr().err
