"""The search above the local solver: deterministic starts, the best kept, every start recorded."""

from __future__ import annotations

import numpy as np
import pytest

from scp_arm import Constraints, InvalidParameterError, JointBC, Status, preset, solve
from scp_arm.guesses import starting_guesses


def test_starting_guesses_are_deterministic_and_meet_the_boundary_conditions():
    problem = preset("torque", N=30)
    a, b = starting_guesses(problem), starting_guesses(problem)
    assert [g.name for g in a[:3]] == ["direct", "folded", "raised"]
    assert len(a) == 3 + 13 * 6 + 40  # path classes: 13 upper-arm vias × 6 elbow profiles; 20 + 20 random
    for g, h in zip(a, b):
        np.testing.assert_array_equal(g.x, h.x)
        np.testing.assert_allclose(g.x[0], problem.start.state, atol=1e-12)
        np.testing.assert_allclose(g.x[-1], problem.goal.state, atol=1e-9)
        assert g.x.shape == (31, 4) and g.u.shape == (30, 2)
    assert [g.name for g in starting_guesses(problem, limit=1)] == ["direct"]


def test_best_of_starts_keeps_the_best_and_records_every_start():
    problem = preset("torque", N=30, start=JointBC((-0.5, 1.0), label="theta0"),
                     goal=JointBC((0.8, 0.2), label="thetaf"))
    three = solve(problem, starts=3, verify_continuous=False)
    one = solve(problem, starts=1, verify_continuous=False)
    assert [s.guess for s in one.starts] == ["direct"] and one.optimality == "local (one start)"
    screened = [s for s in three.starts if s.stage == "screen"]
    solved = [s for s in three.starts if s.stage == "scp"]
    assert [(s.guess, s.N) for s in screened] == [(g, M) for M in (24, 32) for g in ("direct", "folded", "raised")]
    assert solved[0].guess == "direct" and 2 <= len(solved) <= 7  # the default guess and the refined paths
    assert all(s.N == 30 for s in solved) and all("spline M = " in s.guess for s in solved[1:])
    assert three.optimality == "local (best of 3 starts)"
    found = [s.objective for s in solved if s.status is Status.OPTIMAL]
    assert three.objective == pytest.approx(min(found), rel=1e-14)
    assert three.objective <= one.objective * (1 + 1e-12)
    assert three.iterations == sum(s.iterations for s in solved)  # convex solves; the screen's are Newton steps


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_starts_must_be_a_positive_integer(bad):
    with pytest.raises(InvalidParameterError, match="starts"):
        solve(preset("torque", N=10), starts=bad)


# moves where the straight-line start leads to a poor local optimum and the search finds the swing
# past hanging (J from 84–162 down to ≈ 1); the first is the seed report's own move
PINNED = [
    ((0.1, 0.5), (1.0, 1.9), 1.37809, 147.45),
    ((2.87893308615486, -2.7846643990471707), (3.0510192530715483, -2.6119207782893996), 1.17810, 161.7),
    ((2.339235646652613, 0.842571947099771), (2.351265921720517, -0.6220400257170189), 1.04465, 84.27),
]


@pytest.mark.slow
@pytest.mark.parametrize("a,b,j_best,j_straight", PINNED)
def test_search_finds_the_swing_that_the_straight_line_misses(a, b, j_best, j_straight):
    problem = preset("torque", N=40, start=JointBC(a, label="theta0"), goal=JointBC(b, label="thetaf"))
    straight = solve(problem, starts=1, verify_continuous=False)
    found = solve(problem, starts=30)
    assert straight.objective == pytest.approx(j_straight, rel=2e-3)
    assert found.status is Status.OPTIMAL and found.verification.passed
    assert found.objective == pytest.approx(j_best, rel=1e-3) and found.objective < straight.objective / 50
    assert found.optimality == "local (best of 30 starts)"
    assert "swings past hanging" in found.local_optima[0].path_class
    objs = [o.objective for o in found.local_optima]
    assert objs == sorted(objs) and objs[0] == found.objective
    assert sum(len(o.starts) for o in found.local_optima) == sum(s.status is Status.OPTIMAL for s in found.starts
                                                                if s.stage == "scp")


def test_the_answer_does_not_depend_on_the_workers():
    from concurrent.futures import ThreadPoolExecutor

    problem = preset("torque", N=24)
    serial = solve(problem, starts=8, jobs=1, verify_continuous=False)
    forked = solve(problem, starts=8, jobs=2, verify_continuous=False)
    with ThreadPoolExecutor(max_workers=3) as pool:
        threaded = solve(problem, starts=8, executor=pool, verify_continuous=False)
    for other in (forked, threaded):
        assert other.objective == serial.objective
        np.testing.assert_array_equal(other.x, serial.x)
        assert [s.objective for s in other.starts] == [s.objective for s in serial.starts]


def test_search_finds_the_swing_under_a_torque_limit_the_straight_line_cannot_meet():
    # |τ| ≤ 5 N·m cannot even hold the arm at the start, so the straight line stalls; the swing past
    # hanging needs at most 1.82 N·m and stays the optimum (J = 1.37809 at N = 40, as without the
    # limit). The screen's torque penalty carries its second-order term, or its Newton steps stall.
    problem = preset("torque", N=40, constraints=Constraints(tau_max=5.0))
    assert solve(problem, starts=1, verify_continuous=False).status is not Status.OPTIMAL
    found = solve(problem)
    assert found.status is Status.OPTIMAL and found.verification.passed
    assert found.objective == pytest.approx(1.37809, rel=1e-4)
    assert np.abs(found.u).max() <= 5.0 + 1e-8


def _square(x: int) -> int:
    if x < 0:
        raise ValueError("negative")
    return x * x


@pytest.mark.parametrize("threads", [0, 2])
def test_dynamic_collects_tasks_submitted_while_others_run(threads):
    from concurrent.futures import ThreadPoolExecutor

    from scp_arm.executors import Dynamic

    pool = ThreadPoolExecutor(threads) if threads else None
    run = Dynamic(pool)
    assert [run.submit(_square, i) for i in range(3)] == [0, 1, 2]
    got: dict[int, int] = {}
    while run.busy:
        for key, value in run.finished():
            got[key] = value
            if value == 4:  # a task that depends on a finished one
                run.submit(_square, 10)
    assert got == {0: 0, 1: 1, 2: 4, 3: 100} and not run.busy
    run.submit(_square, -1)
    with pytest.raises(ValueError, match="negative"):
        run.finished()
    if pool is not None:
        pool.shutdown()


class _Recorder:
    """A local solve that records its guesses (serial search only)."""

    def __init__(self) -> None:
        self.guesses: list = []

    def __call__(self, problem, guess):
        from scp_arm.local import solve_local
        from scp_arm.scp.settings import SCPSettings

        self.guesses.append(guess)
        return solve_local(problem, guess, settings=SCPSettings(max_iterations=10), verify_continuous=False)


def test_refined_paths_are_distinct_across_grids():
    # on the seed's move both spline grids find the swing past hanging: the finer grid's copy of a
    # coarser grid's pick (within same_pick at every node) is not refined a second time
    from scp_arm.search import SearchSettings, search

    problem = preset("torque", N=40)
    st = SearchSettings(jobs=1)
    rec = _Recorder()
    res = search(problem, rec, rec, None, st)
    refined = rec.guesses[1:]
    assert rec.guesses[0].name == "direct" and len(refined) == len(res.local_solves) - 1
    assert 2 <= len(refined) < st.refine * len(st.screen_intervals)
    grids = [int(g.name.rsplit("M = ", 1)[1].rstrip(")")) for g in refined]
    assert grids == sorted(grids) and set(grids) <= set(st.screen_intervals)
    for i, a in enumerate(refined):
        for b in refined[:i]:
            assert np.abs(a.x[:, :2] - b.x[:, :2]).max() > st.same_pick
