"""The batched screen of the global search: the surrogate against closed forms and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from scp_arm import Arm, Constraints, JointBC, preset
from scp_arm.methods.guesses import starting_guesses
from scp_arm.search.screen import ScreenSettings, _Spline, _Surrogate, band_to_dense, fine_guess, screen


def _paths(problem, M, limit=None):
    return [(g.name, g.x[:, :2]) for g in starting_guesses(problem.replace(N=M), limit=limit)]


def test_acceleration_energy_screen_is_the_cubic_of_the_closed_form():
    # min (1/T)∫‖θ̈‖² rest to rest: θ̈ = 6Δ/T² (1 − 2t/T), J = 12 Σ Δ² / T⁴; a cubic is a spline and
    # two Gauss points integrate θ̈² (quadratic) exactly, so the screen must land on it
    problem = preset("accel", T=1.5)
    delta = np.subtract(problem.goal.theta, problem.start.theta)
    out = screen(problem, _paths(problem, 12, limit=5), ScreenSettings(intervals=12))
    assert all(s.converged for s in out)
    best = min(out, key=lambda s: s.cost)
    assert best.cost == pytest.approx(12 * np.sum(delta**2) / 1.5**4, rel=1e-9)
    t = np.linspace(0.0, 1.5, 31)
    pos = _Spline(problem, 12).evaluate(best.control_points, t)[0]
    s = t / 1.5
    np.testing.assert_allclose(pos, problem.start.theta + np.outer(3 * s**2 - 2 * s**3, delta), atol=1e-7)


@pytest.mark.parametrize("constraints", [Constraints(), Constraints(tau_max=20.0, vmax=3.0, amax=8.0),
                                         Constraints(ground=True, tau_max=20.0, vmax=3.0, amax=8.0)])
@pytest.mark.parametrize("control", ["torque", "accel"])
def test_surrogate_derivatives_against_finite_differences(constraints, control):
    problem = preset("torque", control=control, arm=Arm(m1=2.1, m2=1.3, l1=0.6, l2=0.4), constraints=constraints)
    sur = _Surrogate(problem, 8, 1e4)
    z = np.random.default_rng(0).normal(size=(3, 7, 2)) * 1.5
    r, jac, second, _ = sur.residuals(z)
    band, diag, grad = sur.normal_equations(r, jac, second)
    hess = band_to_dense(band)
    eps = 1e-6
    for i in range(7):
        for a in range(2):
            zp, zm = z.copy(), z.copy()
            zp[:, i, a] += eps
            zm[:, i, a] -= eps
            rp, jp, sp, _ = sur.residuals(zp)
            rm, jm, sm, _ = sur.residuals(zm)
            # the gradient Jᵀr is exact: compare with the difference of the cost ½Σr²
            dcost = 0.5 * (np.sum(rp**2, axis=(1, 2)) - np.sum(rm**2, axis=(1, 2))) / (2 * eps)
            np.testing.assert_allclose(grad[:, 2 * i + a], dcost, rtol=1e-5, atol=1e-5)
            if not constraints.ground:  # the exact Hessian (the ground's penalty is Gauss–Newton only)
                dgrad = (sur.normal_equations(rp, jp, sp)[2] - sur.normal_equations(rm, jm, sm)[2]) / (2 * eps)
                np.testing.assert_allclose(hess[:, :, 2 * i + a], dgrad, rtol=1e-5, atol=1e-5 * np.abs(hess).max())
    linear = control == "accel" and not constraints.ground and constraints.tau_max is None
    gn = np.einsum("sii->si", hess) if linear else None
    if gn is not None:  # linear residuals: the Hessian is JᵀJ
        np.testing.assert_allclose(diag, gn, rtol=1e-12)


def test_screen_cost_is_the_gauss_quadrature_of_the_path():
    # the surrogate cost is (1/T)∫‖τ‖² of the screened spline by two Gauss points per interval
    # (recomputed here from the spline alone) plus the penalties of what it violates
    problem = preset("torque", N=50)
    out = screen(problem, _paths(problem, 24, limit=20), ScreenSettings(intervals=24))
    best = min(out, key=lambda s: s.cost)
    g = 0.5 + 0.5 * np.array([-1.0, 1.0]) / np.sqrt(3.0)
    t = (np.repeat(np.arange(24), 2) + np.tile(g, 24)) * (2.0 / 24)
    pos, vel, acc = _Spline(problem, 24).evaluate(best.control_points, t)
    quad = np.mean(np.sum(problem.arm.inverse_dynamics(pos, vel, acc) ** 2, axis=1))
    lo, hi = problem.constraints.theta2_bounds
    excess = np.maximum(0.0, np.maximum(pos[:, 1] - hi, lo - pos[:, 1]))
    assert best.cost == pytest.approx(quad + 1e4 * np.sum(excess**2), rel=1e-12)
    assert best.violation == pytest.approx(excess.max(), rel=1e-9) and best.violation < 1e-3
    assert best.cost < 2.0  # a swing past hanging (the straight line's optimum costs 147)


def test_screen_of_one_start_does_not_depend_on_the_others():
    problem = preset("torque", N=40)
    paths = _paths(problem, 16, limit=6)
    together = screen(problem, paths, ScreenSettings(intervals=16, merge=0.0))
    alone = screen(problem, paths[3:4], ScreenSettings(intervals=16, merge=0.0))
    np.testing.assert_array_equal(together[3].control_points, alone[0].control_points)
    assert together[3].cost == alone[0].cost


def test_merge_stops_a_start_that_joined_a_cheaper_one():
    problem = preset("torque", N=40)
    name, theta = _paths(problem, 16, limit=1)[0]
    twins = [(name, theta), ("twin", theta + 1e-4 * np.sin(np.linspace(0, np.pi, 17))[:, None])]
    out = screen(problem, twins, ScreenSettings(intervals=16, merge=0.02))
    assert sum(s.converged for s in out) == 1  # the dearer twin stopped when it came within 0.02 rad
    dearer = max(out, key=lambda s: s.cost)
    assert dearer.merged and not dearer.converged and not min(out, key=lambda s: s.cost).merged


def test_best_screened_leaves_out_merged_starts_and_keeps_distinct_ones():
    from dataclasses import replace

    from scp_arm.search.global_search import best_screened
    from scp_arm.search.settings import SearchSettings

    problem = preset("torque", N=40)
    out = screen(problem, _paths(problem, 16, limit=12), ScreenSettings(intervals=16))
    cheapest = min(out, key=lambda s: s.cost)
    twin = replace(cheapest, name="twin", cost=cheapest.cost * 1.5, merged=True)
    picks = best_screened([*out, twin], 3, SearchSettings())
    assert picks[0] is cheapest and all(p.name != "twin" and not p.merged for p in picks)
    assert [p.cost for p in picks] == sorted(p.cost for p in picks) and len(picks) == 3
    for i, a in enumerate(picks):  # distinct: no two within the cost and path tolerances at once
        for b in picks[:i]:
            far = np.abs(a.control_points - b.control_points).max() > 0.05
            assert abs(a.cost - b.cost) > 1e-4 * (1 + b.cost) or far


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_banded_hessian_solve_equals_the_dense_one(seed):
    # the normal equations' lower band (half-bandwidth 7) and its banded Cholesky against dense LU,
    # also for indefinite matrices (the exact Hessian away from a minimum), which fall back to LU
    from scp_arm.search.screen import _solve_band

    problem = preset("torque", arm=Arm(m1=1.7, m2=0.9, l1=0.5, l2=0.45), constraints=Constraints(tau_max=15.0))
    sur = _Surrogate(problem, 10, 1e4)
    z = np.random.default_rng(seed).normal(size=(6, 9, 2)) * 2.0
    band, _, grad = sur.normal_equations(*sur.residuals(z)[:3])
    dense = band_to_dense(band)
    assert np.all(dense[:, np.abs(np.subtract.outer(np.arange(18), np.arange(18))) > 7] == 0)
    definite = band.copy()
    definite[:, :, 0] += 2 * np.abs(dense).sum(axis=2)  # diagonally dominant: the Cholesky path
    assert np.all(np.linalg.eigvalsh(band_to_dense(definite)) > 0)
    assert np.all(np.linalg.eigvalsh(dense).min(axis=1) < 0)  # far from a minimum: the LU path
    for b in (definite, band):
        x = _solve_band(b.copy(), grad)
        np.testing.assert_allclose(np.einsum("sij,sj->si", band_to_dense(b), x), grad, rtol=0,
                                   atol=1e-12 * np.abs(grad).max())


def test_ground_is_kept_by_the_penalty():
    problem = preset("torque", N=40, constraints=Constraints(ground=True), start=JointBC((0.3, 0.4), label="theta0"),
                     goal=JointBC((2.6, -0.5), label="thetaf"))
    out = screen(problem, _paths(problem, 16), ScreenSettings(intervals=16))
    best = min(out, key=lambda s: s.cost)
    pos = _Spline(problem, 16).evaluate(best.control_points, np.linspace(0.0, 2.0, 161))[0]
    low = np.minimum(problem.arm.elbow_position(pos)[:, 1], problem.arm.ee_position(pos)[:, 1])
    assert low.min() > -2e-3


def test_fine_guess_samples_the_spline_and_meets_the_boundary_conditions():
    problem = preset("torque", N=37, start=JointBC((0.2, 0.1), (0.5, -0.3), label="theta0"))
    out = screen(problem, _paths(problem, 12, limit=3), ScreenSettings(intervals=12))
    g = fine_guess(problem, out[0])
    assert g.x.shape == (38, 4) and g.u.shape == (37, 2) and "spline M = 12" in g.name
    np.testing.assert_allclose(g.x[0], problem.start.state, atol=1e-12)
    np.testing.assert_allclose(g.x[-1], problem.goal.state, atol=1e-12)
    sp = _Spline(problem, 12)
    pos, vel, _ = sp.evaluate(out[0].control_points, problem.T * np.arange(38) / 37)
    np.testing.assert_allclose(g.x[:, :2], pos, atol=1e-9)  # the spline's own ends are the BCs
    np.testing.assert_allclose(g.x[:, 2:], vel, atol=1e-9)
    pm, vm, am = sp.evaluate(out[0].control_points, problem.T * (np.arange(37) + 0.5) / 37)
    np.testing.assert_allclose(g.u, problem.arm.inverse_dynamics(pm, vm, am), rtol=1e-12)
