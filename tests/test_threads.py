"""Solves from threads (issue 44): every problem kind from 4 threads gives the serial answers, bit for
bit — the accel QP's cached Clarabel solver is updated under a lock, the RK4 sweep kept per thread."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from scp_arm import Constraints, JointBC, PoseBC, preset, solve


def _binding_accel_moves(count: int) -> list:
    """Acceleration problems of one structure whose bounds bind (|θ̈| ≤ 2, |θ̇| ≤ 0.8): the canonical QP."""
    rng = np.random.default_rng(4)
    out = []
    for _ in range(count):
        a, b = rng.uniform(-1.0, 1.0, 2), rng.uniform(-1.0, 1.0, 2)
        out.append(preset("accel", N=40, start=JointBC(tuple(a)), goal=JointBC(tuple(a + 1.2 * np.sign(b - a))),
                          constraints=Constraints(amax=2.0, vmax=0.8)))
    return out


def _kinds() -> list:
    return [
        preset("accel"),
        preset("torque", N=24),
        preset("time"),
        preset("time", N=12, control="torque", constraints=Constraints(tau_max=30.0, theta2_margin=0.01)),
        preset("ee-pose", N=24, goal=PoseBC(0.4, 0.4, None, label="posef")),
    ]


def _same(a, b) -> None:
    assert a.status is b.status, (a.status, b.status, a.message)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)
    assert a.objective == b.objective


def test_forty_binding_accel_qps_of_one_structure_from_four_threads_are_the_serial_answers():
    problems = _binding_accel_moves(40)
    serial = [solve(p) for p in problems]
    assert sum(r.solver != "closed form" for r in serial) >= 30  # the bounds bind: the canonical QP answers
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(solve, problems))
    for a, b in zip(serial, threaded):
        _same(a, b)


@pytest.mark.parametrize("k", [0, 1, 2, *(pytest.param(k, marks=pytest.mark.slow) for k in (3, 4))])
def test_every_problem_kind_from_four_threads_is_the_serial_answer(k):
    problem = _kinds()[k]
    serial = solve(problem, starts=1, jobs=1)
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda _: solve(problem, starts=1, jobs=1), range(4)))
    for r in threaded:
        _same(serial, r)
