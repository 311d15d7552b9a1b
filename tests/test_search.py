"""The search above the local solver: deterministic starts, the best kept, every start recorded."""

from __future__ import annotations

import numpy as np
import pytest

from scp_arm import InvalidParameterError, JointBC, Status, preset, solve
from scp_arm.guesses import starting_guesses


def test_starting_guesses_are_deterministic_and_meet_the_boundary_conditions():
    problem = preset("torque", N=30)
    a, b = starting_guesses(problem), starting_guesses(problem)
    assert [g.name for g in a] == ["direct", "folded", "raised"]
    for g, h in zip(a, b):
        np.testing.assert_array_equal(g.x, h.x)
        np.testing.assert_allclose(g.x[0], problem.start.state, atol=1e-12)
        np.testing.assert_allclose(g.x[-1], problem.goal.state, atol=1e-9)
        assert g.x.shape == (31, 4) and g.u.shape == (30, 2)
    assert [g.name for g in starting_guesses(problem, limit=1)] == ["direct"]


def test_best_of_starts_keeps_the_best_and_records_every_start():
    problem = preset("torque", N=30, start=JointBC((-0.5, 1.0), label="theta0"),
                     goal=JointBC((0.8, 0.2), label="thetaf"))
    one = solve(problem, verify_continuous=False)
    three = solve(problem, starts=3, verify_continuous=False)
    assert [s.guess for s in one.starts] == ["direct"] and one.optimality == "local (one start)"
    assert [s.guess for s in three.starts] == ["direct", "folded", "raised"]
    assert three.optimality == "local (best of 3 starts)"
    found = [s.objective for s in three.starts if s.status is Status.OPTIMAL]
    assert three.objective == pytest.approx(min(found), rel=1e-14)
    assert three.objective <= one.objective * (1 + 1e-12)
    assert three.iterations == sum(s.iterations for s in three.starts)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_starts_must_be_a_positive_integer(bad):
    with pytest.raises(InvalidParameterError, match="starts"):
        solve(preset("torque", N=10), starts=bad)
