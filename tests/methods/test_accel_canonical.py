"""The acceleration QP compiled once per structure (methods.accel_canonical), its banded KKT path
(problem.accel_kkt) and the batched solves: every answer equals a cold solve, the cache never
serves another structure, the banded systems agree with the sparse ones and with Clarabel."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scp_arm import Constraints, InvalidParameterError, JointBC, Status, preset, solve
from scp_arm.methods import accel_canonical as ac
from scp_arm.methods.accel_qp import AccelQP
from scp_arm.problem.accel_kkt import active_set_solve, equality_solve, joint_qps, kkt_residual
from scp_arm.problem.definition import bang_bang_time
from scp_arm.solve import solve_convex_many

BOUND = Constraints(theta2_margin=0.1, amax=(2.0, 2.0), vmax=(0.6, 1.0))  # amax and vmax bind on the default move


def _cold(problem, **kw):
    """A solve with the canonical cache emptied (what a fresh process computes)."""
    ac._CACHE.clear()
    return AccelQP(problem).solve(**kw)


def _same(a, b, rel=1e-12):
    assert a.status is Status.OPTIMAL and b.status is Status.OPTIMAL, (a.message, b.message)
    assert a.objective == pytest.approx(b.objective, rel=rel)
    assert np.max(np.abs(a.x - b.x)) <= 1e-9 and np.max(np.abs(a.u - b.u)) <= 1e-9 * max(1.0, np.max(np.abs(b.u)))


def test_the_bounds_bind_and_the_qp_runs() -> None:
    r = solve(preset("accel", constraints=BOUND))
    assert r.status is Status.OPTIMAL and r.solver == "clarabel" and "polished" in r.message
    assert r.verification.kkt["active"] > 0 and r.verification.kkt_residual <= 1e-10
    free = solve(preset("accel"))
    assert r.objective > free.objective * 1.01  # the limits cost something
    assert r.objective == pytest.approx(2.123886623, rel=1e-8)  # IPOPT's, from its interior (the bench: 7.8e-9)


def test_a_resolve_with_new_boundary_conditions_equals_a_cold_solve() -> None:
    p = preset("accel", constraints=BOUND)
    ac._CACHE.clear()
    qp = AccelQP(p)
    qp.solve()
    start, goal = JointBC((0.0, 0.6), label="theta0"), JointBC((0.8, 1.7), label="thetaf")
    again = qp.solve(start=start, goal=goal)
    _same(again, _cold(p.replace(start=start, goal=goal)))
    assert qp.build_time_s > 0.0  # (its first solve compiled the structure)


@pytest.mark.parametrize("change", ["N", "T", "theta2 off", "amax off", "vmax off", "amax value", "theta2 value",
                                    "vmax value"])
def test_the_cache_never_serves_another_structure(change: str) -> None:
    base = preset("accel", constraints=BOUND)
    c = base.constraints
    variant = {
        "N": base.replace(N=101),
        "T": base.replace(T=2.5),
        "theta2 off": base.replace(constraints=Constraints(theta2_margin=None, amax=c.amax, vmax=c.vmax)),
        "amax off": base.replace(constraints=Constraints(theta2_margin=0.1, vmax=c.vmax)),
        "vmax off": base.replace(constraints=Constraints(theta2_margin=0.1, amax=c.amax)),
        "amax value": base.replace(constraints=Constraints(theta2_margin=0.1, amax=(2.3, 1.9), vmax=c.vmax)),
        "theta2 value": base.replace(goal=JointBC((1.0, 2.5), label="thetaf"),
                                     constraints=Constraints(theta2_margin=0.5, amax=(2.0, 3.0), vmax=(0.8, 1.6))),
        "vmax value": base.replace(constraints=Constraints(theta2_margin=0.1, amax=c.amax, vmax=(0.9, 1.1))),
    }[change]
    cold = _cold(variant, structured=False)
    AccelQP(base).solve(structured=False)  # the cache now holds the base's structure (and solver) ...
    warm = AccelQP(variant).solve(structured=False)  # ... and serves the variant only if it is the same
    _same(warm, cold)
    same_structure = ac.structure_of(variant) == ac.structure_of(base)
    assert same_structure == (change in ("T", "amax value", "theta2 value", "vmax value"))


def test_the_parameter_map_gives_cvxpys_own_b() -> None:
    """b from the tensor read once equals CVXPY's canonicalisation of a new problem of the structure."""
    import cvxpy as cp

    p = preset("accel", constraints=BOUND)
    canon = ac.canonical(p)
    q = p.replace(T=3.1, start=JointBC((0.3, -0.4), (0.1, -0.2), label="theta0"),
                  goal=JointBC((-0.5, 1.0), label="thetaf"), constraints=Constraints(amax=(1.5, 2.5), vmax=(1.0, 2.0)))
    values = ac.parameter_values(q)
    for name, value in values.items():
        canon.params[name].value = value
    data, _, _ = canon.cvx.get_problem_data(cp.CLARABEL)
    np.testing.assert_array_equal(canon.b(values), data["b"])


def test_an_infeasible_qp_is_infeasible_through_the_cache() -> None:
    import math

    t_min = 2 * math.sqrt(1.4 / 2.0)  # bang-bang minimum of joint 2: the switch falls inside an interval at odd N
    p = preset("accel", N=11, T=t_min, constraints=Constraints(amax=(2.0, 2.0)))
    AccelQP(p).solve()
    r = AccelQP(p).solve()
    assert r.status is Status.INFEASIBLE and "infeasible" in r.message


# ------------------------------------------------------------------------------- the banded path
@settings(max_examples=25, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.5, 3.0), st.floats(0.5, 3.0), st.integers(3, 80))
def test_the_banded_active_set_solve_is_clarabels_optimum(d1: float, d2: float, a: float, v: float, n: int) -> None:
    try:
        p = preset("accel", N=n, goal=JointBC((0.1 + d1, 0.5 + d2), label="thetaf"),
                   constraints=Constraints(amax=(a, a), vmax=(v, v)))
    except InvalidParameterError:  # a horizon below the bang-bang time: refused as it should be
        return
    if p.T < 1.05 * bang_bang_time(p.start, p.goal, (a, a)):  # every bound active: dependent rows, the
        return  # banded system is singular and the polish's general solve decides (test_qp's bang-bang cases)
    ref = AccelQP(p).solve(structured=False)
    if ref.status is not Status.OPTIMAL:
        return
    h = p.h
    for j, qp in enumerate(joint_qps(p)):
        y_ref = np.concatenate([ref.x[:, j], h * ref.x[:, 2 + j], h * h * ref.u[:, j]])
        y = active_set_solve(qp, y_ref)
        assert y is not None
        np.testing.assert_allclose(y, y_ref, atol=1e-9 * max(1.0, np.max(np.abs(y_ref))))
        chk = kkt_residual(qp, y)
        assert max(chk.stationarity, chk.sign, chk.complementarity, chk.gap) <= 1e-9


def test_the_banded_equality_solve_meets_its_equations() -> None:
    """On a random active set: the dynamics rows, the fixed values and the free variables'
    stationarity hold to round-off (the band matrix is the KKT matrix)."""
    p = preset("accel", N=60, constraints=Constraints(amax=(2.0, 2.0), vmax=(1.0, 1.0)))
    qp = joint_qps(p)[1]
    rng = np.random.default_rng(3)
    n = qp.n
    fixed = np.zeros(qp.size, dtype=bool)
    fixed[2 * n + 2 + rng.choice(n, 10, replace=False)] = True
    ends, vals = qp.ends()
    fixed[ends] = True
    values = np.where(fixed, rng.uniform(-1e-3, 1e-3, qp.size), 0.0)
    values[ends] = vals
    y, grad = equality_solve(qp, fixed, values)
    th, v, w = y[:n + 1], y[n + 1:2 * n + 2], y[2 * n + 2:]
    assert np.max(np.abs(th[1:] - th[:-1] - v[:-1] - 0.5 * w)) <= 1e-14
    assert np.max(np.abs(v[1:] - v[:-1] - w)) <= 1e-14
    assert np.max(np.abs(y[fixed] - values[fixed])) <= 1e-15
    assert np.max(np.abs(grad[~fixed])) <= 1e-12 * np.max(np.abs(grad))


def test_the_banded_kkt_check_refuses_a_perturbed_optimum() -> None:
    p = preset("accel", constraints=BOUND)
    r = solve(p)
    h = p.h
    qp = joint_qps(p)[1]
    y = np.concatenate([r.x[:, 1], h * r.x[:, 3], h * h * r.u[:, 1]])
    assert kkt_residual(qp, y).stationarity <= 1e-10
    n = p.N
    w = y[2 * n + 2:]
    k = int(np.argmax(np.abs(w) * (np.abs(np.abs(w) - qp.hi[2 * n + 2:]) > 1e-9)))  # a free, nonzero θ̈
    bumped = y.copy()
    bumped[2 * n + 2 + k] *= 0.999  # moved off the optimum (and off the dynamics: the check sees it either way)
    assert kkt_residual(qp, bumped).stationarity > 1e-6


# ------------------------------------------------------------------------------- many moves at once
def _random_moves(count: int, seed: int = 0) -> list[tuple[JointBC, JointBC]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        a, b = rng.uniform(-0.6, 0.6, 2), rng.uniform(-0.6, 0.6, 2)  # rest to rest within 1.2 rad per joint
        out.append((JointBC((float(a[0]), float(a[1])), label="theta0"), JointBC((float(b[0]), float(b[1])),
                                                                                  label="thetaf")))
    return out


@pytest.mark.parametrize("constraints", [Constraints(), BOUND], ids=["theta2 only", "binding limits"])
def test_many_moves_equal_their_single_solves(constraints) -> None:
    base = preset("accel", constraints=constraints)
    problems = [base.replace(start=a, goal=b) for a, b in _random_moves(60)]
    together = solve_convex_many(problems)
    for p, r in zip(problems, together):
        single = solve(p)
        assert r.problem == p and r.status is single.status
        if single.status is Status.OPTIMAL:
            assert r.objective == pytest.approx(single.objective, rel=1e-12)
            assert r.solver == single.solver and r.verification.passed


def test_solve_many_batches_the_convex_problems_and_keeps_the_order() -> None:
    from scp_arm.outputs.sweep import solve_many

    torque = preset("torque", N=20)
    accel = [preset("accel", constraints=BOUND).replace(goal=b) for _, b in _random_moves(5, seed=1)]
    mixed = [accel[0], torque, *accel[1:]]
    out = solve_many(mixed, jobs=1)
    assert [r.problem for i, r in enumerate(out) if i != 1] == [accel[0], *accel[1:]]
    assert out[1].problem.replace(substeps=1) == torque  # (the resolved grid of the torque move)
    assert out[1].method == "scp" and all(r.method == "convex QP" for i, r in enumerate(out) if i != 1)


@pytest.mark.slow
def test_a_thousand_moves_equal_their_single_solves() -> None:
    """Issue 36's batch: 1000 random moves at N = 100 with the same constraints."""
    base = preset("accel", N=100)
    problems = [base.replace(start=a, goal=b) for a, b in _random_moves(1000, seed=2)]
    together = solve_convex_many(problems)
    for p, r in zip(problems, together):
        single = solve(p)
        assert r.status is single.status
        if single.status is Status.OPTIMAL:
            assert r.objective == pytest.approx(single.objective, rel=1e-12)


@pytest.mark.slow
def test_binding_limits_on_long_grids_are_polished_and_certified() -> None:
    """N = 5000 and 20000 with both limits binding: Clarabel, then the banded polish from its
    active set read at 1e-8 (at 1e-4 it took in near-active bounds and did not settle at N = 20000)."""
    out = {}
    for n in (5000, 20000):
        r = solve(preset("accel", N=n, constraints=BOUND))
        assert r.status is Status.OPTIMAL and "polished" in r.message, r.message
        assert r.verification.kkt_residual <= 1e-9 and r.verification.max_dynamics_defect <= 1e-12
        out[n] = r.objective
    assert out[5000] > out[20000] > 2.1236  # towards the continuous limit from above, as the grid refines
