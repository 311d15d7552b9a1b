"""The search above the local solver: deterministic starts, the best kept, every start recorded."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from scp_arm import Arm, Constraints, InvalidParameterError, JointBC, Status, preset, solve
from scp_arm.methods.guesses import starting_guesses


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
    # the default guess, the refined paths — the best two picks of each grid twice (the second on the
    # exact Hessian, refine_exact_picks), the others once — and any unscreened stage's runs
    refined = [s for s in solved[1:] if "spline M = " in s.guess]
    twins = [s for s in refined if s.guess.endswith(" (exact Hessian)")]
    plain = [s.guess for s in refined if not s.guess.endswith(" (exact Hessian)")]
    assert solved[0].guess == "direct" and 2 <= len(refined) <= 12 and 1 <= len(twins) <= 4
    assert all(t.guess.removesuffix(" (exact Hessian)") in plain for t in twins)
    assert all(s.N == 30 for s in solved) and all(s in refined or s.guess.endswith(("(unscreened)", "(probe)"))
                                                  for s in solved[1:])
    assert three.optimality == "local (best of 3 starts)"
    resolved = [s for s in three.starts if s.stage == "resolve"]  # explored at flow_tol 1e-3, then resolved
    found = [s.objective for s in resolved if s.status is Status.OPTIMAL]
    assert three.objective == pytest.approx(min(found), rel=1e-14)
    assert three.objective <= one.objective * (1 + 1e-9)
    # convex solves; the screen's are Newton steps
    assert three.iterations == sum(s.iterations for s in solved + resolved)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_starts_must_be_a_positive_integer(bad):
    with pytest.raises(InvalidParameterError, match="starts"):
        solve(preset("torque", N=10), starts=bad)


# moves where the straight-line start leads to a poor local optimum and the search finds the swing
# past hanging (J from 84–162 down to ≈ 1); the first is the seed report's own move
# (resolved J: the default flow_tol; on one RK4 step per interval 1.37809, 1.17810, 1.04465)
PINNED = [
    ((0.1, 0.5), (1.0, 1.9), 1.374990, 147.45),
    ((2.87893308615486, -2.7846643990471707), (3.0510192530715483, -2.6119207782893996), 1.182262, 161.7),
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
    assert "swings past hanging" in found.local_optima[0].path_class and found.local_optima[0].resolved
    resolved = [o.objective for o in found.local_optima if o.resolved]
    assert resolved == sorted(resolved) and resolved[0] == found.objective
    # every resolved optimum is one of the resolve stage's optimal runs
    runs = [s.objective for s in found.starts if s.stage == "resolve" and s.status is Status.OPTIMAL]
    assert all(any(abs(j - o) <= 1e-9 * o for o in runs) for j in resolved)


@pytest.mark.slow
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
    # hanging needs at most 1.82 N·m and stays the optimum (resolved J = 1.374990 at N = 40, as
    # without the limit; 1.37809 on one RK4 step per interval). The screen's torque penalty carries
    # its second-order term, or its Newton steps stall.
    problem = preset("torque", N=40, constraints=Constraints(tau_max=5.0))
    assert solve(problem, starts=1, verify_continuous=False).status is not Status.OPTIMAL
    found = solve(problem)
    assert found.status is Status.OPTIMAL and found.verification.passed
    assert found.objective == pytest.approx(1.374990, rel=1e-5)
    assert np.abs(found.u).max() <= 5.0 + 1e-8


def _square(x: int) -> int:
    if x < 0:
        raise ValueError("negative")
    return x * x


@pytest.mark.parametrize("threads", [0, 2])
def test_dynamic_collects_tasks_submitted_while_others_run(threads):
    from concurrent.futures import ThreadPoolExecutor

    from scp_arm.executors import RollingTasks

    pool = ThreadPoolExecutor(threads) if threads else None
    run = RollingTasks(pool)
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
        from scp_arm.methods.local_solve import solve_local
        from scp_arm.scp.settings import SCPSettings

        self.guesses.append(guess)
        return solve_local(problem, guess, settings=SCPSettings(max_iterations=10), verify_continuous=False)


def test_refined_paths_are_distinct_across_grids():
    # on the seed's move both spline grids find the swing past hanging: the finer grid's copy of a
    # coarser grid's pick (within same_pick at every node) is not refined a second time
    from scp_arm.search.global_search import search
    from scp_arm.search.settings import SearchSettings

    problem = preset("torque", N=40)
    st = SearchSettings(jobs=1, unscreened=0)  # the screened picks only (N = 40 is not resolved: flow gap 0.06)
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


# The search's stages that unresolved optima trigger (the unscreened stage, the probes, the exact
# Hessian refinements), on the raw grid (flow_tol=None) whose one-step artifacts they were built on.
# a light arm at a coarse grid (seed 5's move 28 of the study): the cheapest optimum whips the elbow
# through ±2 rad in a few intervals (|θ̇2| ≈ 20 rad/s at h = 0.049 s), which one RK4 step per interval
# does not resolve (flow defect 0.68) and the screen's smooth paths rank poorly: the screened
# refinements end at 0.68293 (flow defect 0.095), the unscreened stage finds 0.54528
UNRESOLVED = preset("torque", Arm(m1=2.4957179446767146, m2=0.9320279525384421, l1=0.3233458076859624,
                                  l2=0.2066707353082284), N=41,
                    start=JointBC((0.5219290462363535, 2.0230701806015414), label="theta0"),
                    goal=JointBC((0.17795453297755282, 1.061886561058769), label="thetaf")).replace(flow_tol=None)


@pytest.mark.slow
def test_an_unresolved_move_gets_theunscreened_stage():
    from scp_arm.search.settings import SearchSettings

    found = solve(UNRESOLVED)
    assert found.status is Status.OPTIMAL and found.verification.passed
    assert found.objective == pytest.approx(0.5452794340, rel=1e-8)
    unscreened = [s for s in found.starts if s.guess.endswith("(unscreened)")]
    # the first batch lowered the best by 20 %, so a second ran (and found nothing lower): two batches
    assert len(unscreened) == 2 * SearchSettings().unscreened and all(s.N == 41 for s in unscreened)
    without = solve(UNRESOLVED, verify_continuous=False, search_settings=SearchSettings(unscreened=0))
    assert without.objective == pytest.approx(0.6829309175, rel=1e-8)
    assert not any(s.guess.endswith("(unscreened)") for s in without.starts)
    # a resolved move (the seed's at N = 60: flow gap 0.009) does not pay for it
    seed = solve(preset("torque", N=60).replace(flow_tol=None), verify_continuous=False)
    assert not any(s.guess.endswith("(unscreened)") for s in seed.starts)


# a heavy forearm at a coarse grid (seed 5's move 26 of the study, flow defect 0.4): on the cost Hessian
# until their defect is small, the refinements and the unscreened runs end at 6.21595 at best (IPOPT×40's
# best is 11.73); the unscreened stage's runs on the exact Hessian from the start find 5.66374 ("random
# single 5", 44–45 convex solves), a pick refined on the exact Hessian 2.64952, the probes 2.7059 or 1.3858
HEAVY_FOREARM = preset("torque", Arm(m1=0.5905517806065239, m2=1.7592746699553408, l1=0.5453185521742412,
                                     l2=0.439198855020263), N=42,
                       start=JointBC((2.5216174699035334, 0.13854740929846), label="theta0"),
                       goal=JointBC((1.8318749571182202, -0.0460102741925863), label="thetaf")).replace(flow_tol=None)


def _best_run(r):
    return min((s for s in r.starts if s.stage == "scp" and s.objective is not None), key=lambda s: s.objective)


@pytest.mark.slow
def test_the_unscreened_runs_take_the_exact_hessian_from_the_start():
    # on an unresolved transcription (flow defect 0.4) which basin a stage ends in past the first is
    # partly round-off (on one machine the probes end at 2.7059 and the default at the twins' 2.6495,
    # on another both at 1.3858): the pins are what the stages reproduce across machines, the rest
    # what each stage must give
    from scp_arm.search.settings import SearchSettings

    twins = solve(HEAVY_FOREARM, verify_continuous=False, search_settings=SearchSettings(unscreened=0))
    assert twins.objective == pytest.approx(2.649523397, rel=1e-8)
    assert _best_run(twins).guess == "θ1 via +4.53, elbow flips − to + (spline M = 32) (exact Hessian)"
    # the unscreened batches alone (no twin refinements, no probes): exact Hessian against the cost one
    raw = solve(HEAVY_FOREARM, verify_continuous=False,
                search_settings=SearchSettings(refine_exact=False, probe_stages=()))
    assert raw.objective == pytest.approx(5.663741800, rel=1e-8)
    assert _best_run(raw).guess == "random single 5 (unscreened)" and 40 <= _best_run(raw).iterations <= 50
    old = solve(HEAVY_FOREARM, verify_continuous=False,
                search_settings=SearchSettings(refine_exact=False, unscreened_exact=False, probe_stages=()))
    assert old.objective == pytest.approx(6.215950, rel=1e-6)
    # the probes instead of the twins: below the unscreened batches' best; every stage together: no
    # worse than the twins
    probed = solve(HEAVY_FOREARM, verify_continuous=False, search_settings=SearchSettings(refine_exact=False))
    assert probed.status is Status.OPTIMAL and probed.objective < 0.5 * raw.objective
    found = solve(HEAVY_FOREARM, verify_continuous=False)
    assert found.status is Status.OPTIMAL and found.objective <= twins.objective * (1 + 1e-9)


# a light arm at N = 99 (seed 5's move 20 of the study): the refinements on the cost Hessian until the
# defect is small all end at 22.0417 or above (IPOPT×40's best too); "random pair 12" refined on the
# exact Hessian from its first iterate reaches 12.9066 in 45 convex solves (re-solved with 4 RK4
# substeps the two cost 12.918 and 22.043: the better motion in continuous time as well); its flow gap
# is 0.12, and the probes then find 12.1651 from one of their own random guesses
LIGHT_ARM = preset("torque", Arm(m1=1.754133435654404, m2=1.451945300408245, l1=0.32862929835787436,
                                 l2=0.20109808256329514), N=99,
                   start=JointBC((0.3082712409241768, -0.8866189689372923), label="theta0"),
                   goal=JointBC((3.343867726172049, 2.182478415653465), label="thetaf")).replace(flow_tol=None)


@pytest.mark.slow
def test_each_pick_is_refined_on_both_hessians():
    from dataclasses import replace

    from scp_arm.search.settings import SearchSettings

    no_probes = SearchSettings(probe_stages=())
    found = solve(LIGHT_ARM, verify_continuous=False, search_settings=no_probes)
    assert found.status is Status.OPTIMAL and found.objective == pytest.approx(12.906602951, rel=1e-8)
    scp = [s for s in found.starts if s.stage == "scp"]
    exact = [s for s in scp if s.guess.endswith("(exact Hessian)")]
    assert len(exact) >= 1 and {s.guess.removesuffix(" (exact Hessian)") for s in exact} <= {s.guess for s in scp}
    best = _best_run(found)
    assert best.guess == "random pair 12 (spline M = 24) (exact Hessian)" and best.iterations == 45
    once = solve(LIGHT_ARM, verify_continuous=False, search_settings=replace(no_probes, refine_exact=False))
    assert once.objective == pytest.approx(22.041680845, rel=1e-8)
    assert not any(s.guess.endswith("(exact Hessian)") for s in once.starts)
    probed = solve(LIGHT_ARM, verify_continuous=False)  # the default: probed, the flow gap being 0.12
    assert probed.objective == pytest.approx(12.165060981, rel=1e-8)
    assert _best_run(probed).guess == "probe triple 23 (unscreened)"


def test_the_flow_gap_is_the_verifications_flow_defect():
    from scp_arm.search.global_search import flow_gap

    r = solve(UNRESOLVED, guess=None, starts=1)
    assert flow_gap(UNRESOLVED, r) == pytest.approx(r.verification.max_flow_defect, rel=1e-3)
    accel = solve(preset("accel", N=20))
    assert flow_gap(preset("accel", N=20), accel) == 0.0  # exact steps


def test_unscreened_guesses_interleave_the_grids_ranks():
    from scp_arm.search.global_search import unscreened_guesses
    from scp_arm.search.screen import Screened

    problem = preset("torque", N=30)
    names = [g.name for g in starting_guesses(problem)]
    cp = {M: np.zeros((M + 3, 2)) for M in (24, 32)}
    screened = [Screened(names[i], cost, cp[24], 0.0, 1, True) for i, cost in ((0, 0.5), (5, 1.0), (7, 2.0), (9, 3.0))]
    screened += [Screened(names[i], cost, cp[32], 0.0, 1, True) for i, cost in ((7, 0.1), (11, 0.2), (5, 0.3))]
    got = [g.name for g in unscreened_guesses(problem, screened, 4)]
    # grid 24 ranks: direct (the default guess, solved anyway), 5, 7, 9; grid 32: 7, 11, 5
    assert got == [names[7], names[5], names[11], names[9]]
    assert all(g.x.shape == (31, 4) for g in unscreened_guesses(problem, screened, 2))


def test_a_run_out_of_convex_solves_resumes_from_its_last_iterate():
    # the seed's move, cut after 3 convex solves: MAX_ITERATIONS, its last iterate kept; solved
    # again from that iterate it reaches the optimum of the uninterrupted run
    from scp_arm.scp.settings import SCPSettings

    problem = preset("torque", N=50)
    full = solve(problem, starts=1, verify_continuous=False)
    cut = solve(problem, starts=1, verify_continuous=False, scp_settings=SCPSettings(max_iterations=3))
    assert cut.status is Status.MAX_ITERATIONS and cut.history[-1].cost == pytest.approx(cut.objective, rel=1e-12)
    again = solve(problem, guess=(cut.x, cut.u), verify_continuous=False)
    assert again.status is Status.OPTIMAL
    assert again.objective == pytest.approx(full.objective, rel=1e-9)  # 147.2104506
    assert again.iterations < full.iterations  # it went on from where it stopped (3 more solves, not 6)


def test_resumable_runs_are_cheaper_than_the_best_optimum_and_nearly_feasible():
    from dataclasses import replace

    from scp_arm.search.global_search import resumable
    from scp_arm.search.settings import SearchSettings
    from scp_arm.status import IterationRecord

    problem = preset("torque", N=20)
    r = solve(problem, starts=1, verify_continuous=False)  # optimal, J ≈ 150

    def run_out(objective: float, defect: float):
        rec = IterationRecord(100, objective, 0.0, defect, 1e-2, 0.5, True, 0.0, 100)
        return replace(r, status=Status.MAX_ITERATIONS, objective=objective, history=(rec,))

    finals = [("best", r), ("cheap, nearly feasible", run_out(0.5 * r.objective, 0.05)),
              ("cheaper, nearly feasible", run_out(0.4 * r.objective, 0.09)),
              ("cheapest, far from feasible", run_out(0.1 * r.objective, 2.0)),
              ("nearly feasible, dearer", run_out(1.1 * r.objective, 1e-3)),
              ("cheap too", run_out(0.6 * r.objective, 1e-3))]
    st = SearchSettings()
    got = resumable(finals, st)
    assert [g.name for g in got] == ["cheaper, nearly feasible (resumed)", "cheap, nearly feasible (resumed)"]
    assert len(got) == st.resume and got[0].x is finals[2][1].x
    assert [g.name for g in resumable(finals, replace(st, resume_defect=0.06, resume=5))] == [
        "cheap, nearly feasible (resumed)", "cheap too (resumed)"]
    # no optimum at all: every nearly feasible run out of solves is a candidate
    assert len(resumable(finals[1:], replace(st, resume=5))) == 4


def test_unscreened_batches_go_on_while_they_lower_the_best_by_one_percent():
    from dataclasses import replace

    from scp_arm.search.screen import Screened
    from scp_arm.search.settings import SearchSettings
    from scp_arm.search.unscreened import unscreened_guesses, unscreened_stage

    problem = preset("torque", N=30)
    base = solve(problem, starts=1, verify_continuous=False)
    names = [g.name for g in starting_guesses(problem)]
    cp = np.zeros((27, 2))
    screened = [Screened(n, float(k), cp, 0.0, 1, True) for k, n in enumerate(names[:20])]
    order = [g.name for g in unscreened_guesses(problem, screened, 19)]

    def stage(objectives: dict[int, float], st: SearchSettings) -> list[str]:
        calls: list[str] = []

        def explore(p, g):  # the k-th raw guess gets objectives.get(k, 100)
            calls.append(g.name)
            return replace(base, objective=objectives.get(order.index(g.name), 100.0))

        out, probed, _ = unscreened_stage(problem, screened, explore, None, 100.0, None, replace(st, jobs=1))
        assert [n for n, _ in out] == [f"{c} (unscreened)" for c in calls] and probed == []
        return calls

    st = SearchSettings(unscreened=2, unscreened_batches=3)
    assert len(stage({}, st)) == 2  # the first batch found nothing better: no second
    assert len(stage({1: 50.0}, st)) == 4  # better by half: one more batch, which found nothing
    assert len(stage({1: 50.0, 2: 49.8}, st)) == 4  # 0.4 % lower is not enough for a third
    assert len(stage({1: 50.0, 2: 49.0, 5: 10.0}, st)) == 6  # at most three batches
    assert stage({1: 50.0}, st) == order[:4]  # in the interleaved rank order


def test_the_other_raw_guesses_are_probed_in_stages_and_the_survivors_solved_in_full():
    from dataclasses import replace

    from scp_arm.search.screen import Screened
    from scp_arm.search.settings import SearchSettings
    from scp_arm.search.unscreened import unscreened_guesses, unscreened_stage
    from scp_arm.status import IterationRecord

    problem = preset("torque", N=30)
    base = solve(problem, starts=1, verify_continuous=False)
    names = [g.name for g in starting_guesses(problem)]
    screened = [Screened(n, float(k), np.zeros((27, 2)), 0.0, 1, True) for k, n in enumerate(names[:12])]
    order = [g.name for g in unscreened_guesses(problem, screened, 11)]
    full: list[str] = []
    caps: list[tuple[int, str]] = []

    def index(name):  # the k-th raw guess; the random probe guesses count as the 11th
        return order.index(name) if name in order else 11

    def explore(p, g):
        full.append(g.name)
        return replace(base, objective=50.0 + index(g.name))

    def probe_local(cap):
        def probe(p, g):  # raw guess k: converged when k is 4, failed when 5, else running at a cost
            k = index(g.name)  # that falls with k after 10 solves and rises with k after 40
            caps.append((cap, g.name))
            status = {4: Status.OPTIMAL, 5: Status.SOLVER_ERROR}.get(k, Status.MAX_ITERATIONS)
            rec = IterationRecord(cap, 100.0 - k if cap == 10 else 100.0 + k, 1.0, 0.5, 1.0, 0.5, True, 0.0, cap)
            return replace(base, status=status, objective=7.0 if k == 4 else 1e3, history=(rec,))
        return probe

    st = SearchSettings(unscreened=2, unscreened_batches=1, probe_random=0, probe_stages=((10, 4), (40, 2)), jobs=1)
    out, probed, extra = unscreened_stage(problem, screened, explore, probe_local, 100.0, None, st)
    # the first batch in full; all 9 others probed by 10 solves; the converged one is a final, the
    # failed one only recorded; the 4 cheapest still running (guesses 10, 9, 8, 7) probed by 40
    # solves, where 7 and 8 are the cheapest: those two solved in full
    assert caps == [(10, order[k]) for k in range(2, 11)] + [(40, order[k]) for k in (10, 9, 8, 7)]
    assert full == order[:2] + [order[7], order[8]]
    assert [n for n, _ in out] == [f"{n} (unscreened)" for n in order[:2]] + [f"{order[4]} (probe)"] + [
        f"{order[k]} (unscreened)" for k in (7, 8)]
    assert [n for n, _ in probed] == [f"{order[k]} (probe)" for k in range(2, 11) if k != 4]
    assert [r.history[-1].solves for _, r in probed] == [10, 10, 10, 10, 40, 40, 40, 40]
    assert out[2][1].objective == 7.0 and extra == 0
    none, none_probed, none_extra = unscreened_stage(problem, screened, explore, None, 100.0, None, st)
    assert len(none) == 2 and none_probed == [] and none_extra == 0
    caps.clear()
    _, _, extra = unscreened_stage(problem, screened, explore, probe_local, 100.0, None, replace(st, probe_random=2))
    assert extra == 6 and [n for c, n in caps if c == 10][-6:] == [
        f"probe {kind} {k}" for kind in ("single", "pair", "triple") for k in range(2)]


def test_probe_guesses_are_seeded_admissible_and_new():
    from scp_arm.methods.guesses import probe_guesses

    problem = preset("torque", N=30)
    a, b = probe_guesses(problem, 5), probe_guesses(problem, 5)
    assert [g.name for g in a] == [f"probe {kind} {k}" for kind in ("single", "pair", "triple") for k in range(5)]
    own = starting_guesses(problem)
    for g, h in zip(a, b):
        np.testing.assert_array_equal(g.x, h.x)
        np.testing.assert_allclose(g.x[0], problem.start.state, atol=1e-12)
        np.testing.assert_allclose(g.x[-1], problem.goal.state, atol=1e-9)
        assert min(float(np.max(np.abs(g.x - o.x))) for o in own) > 0.1
    assert probe_guesses(problem, 0) == []


# a heavy forearm at N = 42 (seed 0's move 20 of the study), unresolved by one RK4 step (flow gap 16):
# every pick, the first batch of raw guesses and its resumptions end at 12.606 or above (IPOPT×40's best
# is 4.666); the probes find 5.35–5.61 from "random pair 0" (rank 48 of the screen) and 2.34–4.91 from one
# of their own random guesses, "probe single 3"
PROBED = preset("torque", Arm(m1=0.5719627828560738, m2=2.322262806597999, l1=0.5563793616310391,
                              l2=0.5716416883188025), N=42,
                start=JointBC((-0.2263132170367005, 1.9113767658293463), label="theta0"),
                goal=JointBC((-0.22379714962233394, -0.871864118696899), label="thetaf")).replace(flow_tol=None)


@pytest.mark.slow
def test_probing_the_raw_guesses_finds_what_the_screen_ranks_last():
    # which basin the probes' survivors end in is partly round-off on this unresolved grid (2.3412 on
    # one machine, 4.9069 on another, both from "probe single 3"): the test asks for what the stage must
    # give, well below everything before it
    from scp_arm.search.settings import SearchSettings

    found = solve(PROBED, verify_continuous=False)
    before = solve(PROBED, verify_continuous=False, search_settings=SearchSettings(probe_stages=()))
    assert before.objective == pytest.approx(12.606215229, rel=1e-8)
    assert found.status is Status.OPTIMAL and found.objective < 0.5 * before.objective
    assert _best_run(found).guess.endswith("(unscreened)")  # a probe's survivor, solved in full
    probes = [s for s in found.starts if s.guess.endswith("(probe)")]
    assert len(probes) >= 150 and {s.iterations for s in probes if s.status is Status.MAX_ITERATIONS} <= {10, 40}
    assert found.iterations == sum(s.iterations for s in found.starts if s.stage == "scp")
    assert found.optimality == "local (best of 211 starts)"  # 121 screened, 90 more random ones probed


@pytest.mark.parametrize(("field", "value", "allowed"), [
    ("refine", -1, "integer >= 0"), ("jobs", 0, "integer >= 1, or None"), ("explore_safety", 1.5, "<= 1"),
    ("screen_intervals", (2, 32), "spline grids M >= 4"), ("probe_stages", ((10,),), "pairs"),
    ("same_path", math.nan, "number >= 0"), ("progress", "yes", "True or False or None"),
    ("explore_flow_tol", 0.0, "> 0"), ("refine_exact", 1, "True or False"),
])
def test_search_settings_refuse_a_bad_field_by_name(field, value, allowed):
    from scp_arm.search.settings import SearchSettings

    with pytest.raises(InvalidParameterError, match=rf"{field} = .* is invalid: .*{re.escape(allowed)}"):
        SearchSettings(**{field: value})


def test_search_settings_accept_their_documented_off_switches():
    from scp_arm.search.settings import SearchSettings

    st = SearchSettings(screen_intervals=(), probe_stages=(), unresolved_flow=math.inf, refine_exact_picks=None,
                        unscreened=0, resume=0, jobs=None, progress=None)
    assert st.screen_intervals == () and st.unresolved_flow == math.inf


def test_verbose_reports_the_search_stage_by_stage():
    # --verbose on the search path: a line per stage and per start, and the winner, in order
    from scp_arm import SCPSettings
    from scp_arm.search.settings import SearchSettings

    lines: list[str] = []
    r = solve(preset("torque", N=20), scp_settings=SCPSettings(verbose=True), log=lines.append,
              search_settings=SearchSettings(jobs=1))
    search = [ln for ln in lines if ln.startswith("search: ")]
    assert search[0].startswith("search: screened ") and search[-1].startswith("search: best: optimal, J = ")
    assert f"J = {r.objective:.10g}" in search[-1] and f"{len(r.local_optima)} distinct optima" in search[-1]
    runs = [ln for ln in search if ln.startswith("search:   ")]
    assert runs[0].startswith("search:   direct: ") and len(runs) >= len(r.local_solves)


def test_the_search_progress_bar_ends_at_its_total(monkeypatch):
    # issue 34: the bar stopped at 9/15 before clearing: its total now follows the picks made
    import scp_arm.search.global_search as gs
    from scp_arm.search.settings import SearchSettings

    bars = []

    class Recorder:
        def __init__(self, total, *_args, **_kwargs):
            self.total, self.n = total, 0
            bars.append(self)

        def update(self, k=1):
            self.n += k

        def set_total(self, total):
            self.total = total

        def set_postfix_str(self, text):
            pass

        def close(self):
            pass

    monkeypatch.setattr(gs, "progress_bar", Recorder)
    solve(preset("torque", N=20), search_settings=SearchSettings(jobs=1, progress=True))
    assert bars and all(b.n == b.total for b in bars), [(b.n, b.total) for b in bars]


def test_a_resolved_move_whose_optimum_the_screen_cannot_follow_is_probed():
    # the screen's quadrature lets a smooth path look somewhat cheaper than it is: a best optimum well
    # below the cheapest screened cost says the splines do not follow the cheapest optima
    from dataclasses import replace

    from scp_arm.search.screen import Screened
    from scp_arm.search.settings import SearchSettings
    from scp_arm.search.unscreened import screen_distrusted, screen_trust

    problem = preset("torque", N=60)
    best = solve(problem, starts=1, verify_continuous=False)
    cp = np.zeros((27, 2))

    def screened(cheapest):
        return [Screened("a", cheapest, cp, 0.0, 1, True), Screened("b", 2 * cheapest, cp, 0.0, 1, True),
                Screened("c", math.inf, cp, 0.0, 150, False)]

    st = SearchSettings()
    assert screen_trust(best, screened(best.objective / 0.9)) == pytest.approx(0.9, rel=1e-12)
    assert screen_trust(best, []) == math.inf
    why = screen_distrusted(problem, best, screened(best.objective / 0.9), st)
    assert why is not None and why[1:] == (True, True) and "0.9 × the cheapest screened cost" in why[0]
    assert screen_distrusted(problem, best, screened(best.objective / 0.96), st) is None  # above 0.95
    assert screen_distrusted(problem, best, screened(best.objective / 0.9), replace(st, screen_trust=0.0)) is None
    lone = screen_distrusted(problem, best, screened(best.objective / 0.9), replace(st, distrust_probe_stages=()))
    assert lone is not None and lone[1:] == (False, True)
    # the raw grid's trigger is its flow gap alone (the seed's move at N = 60: 0.009, resolved enough)
    raw = problem.replace(flow_tol=None)
    raw_best = solve(raw, starts=1, verify_continuous=False)
    assert screen_distrusted(raw, raw_best, screened(raw_best.objective / 0.5), st) is None


# the resolved study's move 4 (the default arm, N = 58, T = 2.432 s): the screen's cheapest path costs
# 0.986, the picks refine to 0.8674 — the optimum at 0.88 × the cheapest screened cost; every one of the
# 121 raw guesses solved as it is finds 0.43679 from two of them (screen ranks 17 and 29, where they had
# joined cheaper basins), IPOPT×40 from three of its 40
SWING_BELOW = preset("torque", N=58, T=2.4319871666157264,
                     start=JointBC((0.9631205444163509, 0.5129337021146436), label="theta0"),
                     goal=JointBC((0.4745218524550816, 1.6923350291595076), label="thetaf"))


@pytest.mark.slow
def test_the_probes_find_the_resolved_optimum_the_screen_ranks_low():
    from scp_arm.search.settings import SearchSettings

    found = solve(SWING_BELOW)
    assert found.status is Status.OPTIMAL and found.objective == pytest.approx(0.436790563, rel=1e-7)
    assert found.verification.max_flow_defect <= 1e-6
    probes = [s for s in found.starts if s.guess.endswith("(probe)") and s.status is Status.MAX_ITERATIONS]
    assert probes and {s.iterations for s in probes} <= {5, 20}  # the lighter stages
    trusted = solve(SWING_BELOW, search_settings=SearchSettings(screen_trust=0.0))
    assert trusted.objective == pytest.approx(0.867417686, rel=1e-7)
    assert not any(s.guess.endswith("(probe)") for s in trusted.starts)


def test_probes_on_a_coarser_grid_hand_their_best_to_the_problems_grid():
    # probe_intervals: the probes run on fewer intervals over the same horizon; the cheapest
    # converged probes and the survivors are then solved on the problem's grid from their last
    # iterates, resampled (a coarse optimum is not an answer)
    from dataclasses import replace

    from scp_arm.search.screen import Screened
    from scp_arm.search.settings import SearchSettings
    from scp_arm.search.unscreened import unscreened_stage
    from scp_arm.status import IterationRecord

    problem = preset("torque", N=40)
    coarse_base = solve(problem.replace(N=20), starts=1, verify_continuous=False)
    fine_base = solve(problem, starts=1, verify_continuous=False)
    names = [g.name for g in starting_guesses(problem)][1:9]
    screened = [Screened(n, float(k), np.zeros((27, 2)), 0.0, 1, True) for k, n in enumerate(names)]
    probed_n: list[int] = []
    full: list[tuple[int, str, tuple[int, ...]]] = []

    def probe_local(cap):
        def probe(p, g):  # guess k converges when k is 1 or 3 (J = 10 − k), else runs at a cost 100 + k
            probed_n.append(p.N)
            k = names.index(g.name)
            rec = IterationRecord(cap, 100.0 + k, 1.0, 0.5, 1.0, 0.5, True, 0.0, cap)
            status = Status.OPTIMAL if k in (1, 3) else Status.MAX_ITERATIONS
            return replace(coarse_base, status=status, objective=10.0 - k, history=(rec,))
        return probe

    def explore(p, g):
        full.append((p.N, g.name, g.x.shape))
        return replace(fine_base, objective=50.0 + names.index(g.name))

    st = SearchSettings(unscreened=0, unscreened_batches=1, probe_random=0, probe_stages=((10, 3),),
                        probe_intervals=20, jobs=1)
    out, probed, extra = unscreened_stage(problem, screened, explore, probe_local, 100.0, None, st)
    assert set(probed_n) == {20} and len(probed_n) == len(names)
    # the two converged (cheapest first), then the three cheapest still running, on N = 40
    assert full == [(40, names[k], (41, 4)) for k in (3, 1, 0, 2, 4)]
    assert [n for n, _ in out] == [f"{names[k]} (probe)" for k in (3, 1, 0, 2, 4)]
    assert all(r.problem.N == 40 for _, r in out) and extra == 0
    assert len(probed) == len(names) - 2  # the records: every probe that did not converge
    # not below the problem's N: on the problem's grid, as before
    probed_n.clear()
    unscreened_stage(problem, screened, explore, probe_local, 100.0, None, replace(st, probe_intervals=40))
    assert set(probed_n) == {40}


def test_resampled_keeps_the_path_and_holds_each_control():
    from scp_arm.methods.guesses import resampled

    x = np.stack([np.linspace(0, 1, 5)] * 4, axis=1)
    u = np.arange(8.0).reshape(4, 2)
    xi, ui = resampled(x, u, 8)
    np.testing.assert_allclose(xi[:, 0], np.linspace(0, 1, 9))
    np.testing.assert_array_equal(ui, np.repeat(u, 2, axis=0))
    xs, _ = resampled(x, u, 4, scale=2.0)  # the same path over half the horizon: twice the speed
    np.testing.assert_allclose(xs[:, 2:], 2 * x[:, 2:])
    np.testing.assert_allclose(xs[:, :2], x[:, :2])
