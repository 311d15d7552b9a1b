"""The search's unscreened stage: when the screen's ranking cannot be trusted (an unresolved
transcription's flow gap, or on a resolved problem a best optimum below the cheapest screened
cost), SCP from the raw guesses themselves — in batches, then probed in stages by capped runs and
the survivors solved in full. Why and what it found: ``scp_arm/docs/search.md`` (step 4)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from ..methods.guesses import Guess, probe_guesses, resampled, starting_guesses
from ..problem.definition import ControlMode, Problem
from ..results.result import Result, Status
from .screen import Screened
from .settings import SearchSettings
from .tasks import SolveLocal, explore

__all__ = ["Distrust", "flow_gap", "screen_distrusted", "screen_trust", "unscreened_guesses", "unscreened_stage"]


class Distrust(NamedTuple):
    """Why the screen's ranking is not trusted on a move, and what the unscreened stage does then."""

    reason: str  # for the search's log
    probe: bool  # the probes run too
    light: bool  # ... by ``distrust_probe_stages``, with no unscreened batches (a resolved problem)


def flow_gap(problem: Problem, r: Result, factor: int = 8) -> float:
    """Largest gap [state units] between each node x_{k+1} of ``r`` and the flow from x_k under
    u_k integrated by RK4 with ``factor`` times the problem's substeps: how far the transcription is
    from resolving the motion (0 for acceleration control, whose steps are exact)."""
    if problem.control is not ControlMode.TORQUE or r.x is None or r.u is None:
        return 0.0
    from ..problem.transcription import RK4

    grid = r.problem.substeps if r.problem.N == problem.N else problem.substeps  # (the grid r was solved on)
    fine = RK4(problem.model, r.T / problem.N, tuple(factor * np.broadcast_to(grid, (problem.N,))))(r.x[:-1], r.u)
    gap = float(np.max(np.abs(fine - r.x[1:])))
    return gap if math.isfinite(gap) else math.inf


def screen_trust(best: Result, screened: Sequence[Screened]) -> float:
    """The best optimum's objective over the cheapest screened cost (inf when nothing was screened):
    the screen's quadrature lets a smooth path look somewhat cheaper than it is, so on a move whose
    optima the splines can follow this is about 1 or above; well below 1, the cheapest optima move
    faster than the spline grids can follow, and the screen's ranking of the starts is not to be
    trusted."""
    cheapest = min((s.cost for s in screened if math.isfinite(s.cost)), default=math.inf)
    return best.objective / cheapest if cheapest > 0 and math.isfinite(cheapest) else math.inf


def screen_distrusted(problem: Problem, best: Result, screened: Sequence[Screened],
                       st: SearchSettings) -> Distrust | None:
    """Why the screen's ranking is not to be trusted on this move, whether to probe as well, and
    whether by the lighter ``distrust_probe_stages`` — the best optimum's flow gap (an unresolved
    transcription, :func:`flow_gap`) above ``unresolved_flow`` (probes above ``probe_flow``), or, on
    a resolved problem, the best optimum below ``screen_trust`` × the cheapest screened cost
    (:func:`screen_trust`; the lighter probes too) — or None."""
    gap = flow_gap(problem, best)
    if gap > st.unresolved_flow:
        return Distrust(f"the best optimum's flow gap {gap:.2g} > {st.unresolved_flow:g}", gap > st.probe_flow, False)
    if problem.resolved and (ratio := screen_trust(best, screened)) < st.screen_trust:
        return Distrust(f"the best optimum at {ratio:.3g} × the cheapest screened cost (< {st.screen_trust:g}): "
                        f"the screen's splines do not follow its optima", bool(st.distrust_probe_stages), True)
    return None


def unscreened_guesses(problem: Problem, screened: Sequence[Screened], count: int) -> list[Guess]:
    """The raw guesses (on the problem's grid, not screened) of the ``count`` best-screened starts
    other than the default guess: every grid's ranks interleaved (first of each grid, then second …),
    each name once."""
    by_name = {g.name: g for g in starting_guesses(problem)[1:]}
    grids: dict[int, list[Screened]] = {}
    for s in screened:
        grids.setdefault(s.intervals, []).append(s)
    ranked = [sorted(g, key=lambda s: s.cost) for _, g in sorted(grids.items())]
    out: list[Guess] = []
    for rank in range(max((len(g) for g in ranked), default=0)):
        for g in ranked:
            if rank < len(g) and g[rank].name in by_name and len(out) < count:
                out.append(by_name.pop(g[rank].name))
    return out


def unscreened_stage(problem: Problem, screened: Sequence[Screened], raw_local: SolveLocal,
                      probe_local: Callable[[int], SolveLocal] | None, incumbent: float, executor: Any,
                      st: SearchSettings) -> tuple[list[tuple[str, Result]], list[tuple[str, Result]], int]:
    """SCP from the raw guesses of the best-screened starts, ``unscreened`` at a time; a further
    batch (up to ``unscreened_batches``) while the last one lowered the best optimum by at least
    ``unscreened_gain`` (relative): the raw guesses hold basins the screen cannot rank. Then, unless
    ``probe_local`` (convex solves → the capped local solve) is None, the other raw guesses and
    :func:`~scp_arm.methods.guesses.probe_guesses` are probed in ``probe_stages`` and the last stage's
    survivors solved by ``raw_local``. (finals: the runs solved in full and the probes that
    converged; the last probe of every other guess probed, for the records; the number of
    further random guesses.)"""
    out: list[tuple[str, Result]] = []
    ranked = unscreened_guesses(problem, screened, 10**6)
    done = 0
    for b in range(st.unscreened_batches):
        raw = ranked[b * st.unscreened:(b + 1) * st.unscreened]
        if not raw:
            break
        done += len(raw)
        fine = explore(problem, raw_local, raw, executor, st)
        out += [(f"{g.name} (unscreened)", r) for g, r in zip(raw, fine)]
        found = min((r.objective for r in fine if r.status is Status.OPTIMAL), default=math.inf)
        if not found < incumbent * (1.0 - st.unscreened_gain):
            break
        incumbent = found
    if probe_local is None or not st.probe_stages:
        return out, [], 0
    coarse = _probe_problem(problem, st)
    probed_on = problem if coarse is None else coarse
    extra = probe_guesses(probed_on, st.probe_random)
    if coarse is None:
        pool = ranked[done:] + extra
    else:  # the same guesses, made on the coarse grid
        by_name = {g.name: g for g in starting_guesses(coarse)}
        pool = [by_name[g.name] for g in ranked[done:] if g.name in by_name] + extra
    alive = list(range(len(pool)))
    last: dict[int, Result] = {}  # each guess's last probe
    converged: list[tuple[float, int, Result]] = []
    for cap, keep in st.probe_stages:
        probes = explore(probed_on, probe_local(cap), [pool[k] for k in alive], executor, st)
        last.update(zip(alive, probes))
        done_now = [(k, r) for k, r in zip(alive, probes) if r.status is Status.OPTIMAL]
        if coarse is None:
            out += [(f"{pool[k].name} (probe)", r) for k, r in done_now]
        converged += [(r.objective, k, r) for k, r in done_now]
        running = sorted((_probe_cost(r), k) for k, r in zip(alive, probes) if r.status is Status.MAX_ITERATIONS)
        alive = [k for _, k in running[:keep]]
    if coarse is None:
        full = explore(problem, raw_local, [pool[k] for k in alive], executor, st)
        out += [(f"{pool[k].name} (unscreened)", r) for k, r in zip(alive, full)]
    else:  # the cheapest converged probes and the survivors, from their last iterates on the problem's grid
        keep = st.probe_stages[-1][1]
        picks = [k for _, k, _ in sorted(converged, key=lambda c: c[:2])[:keep]] + alive
        warm = [Guess(pool[k].name, *resampled(last[k].x, last[k].u, problem.N), problem.T,
                      how=f"a probe's last iterate on {coarse.N} intervals") for k in picks]
        full = explore(problem, raw_local, warm, executor, st)
        out += [(f"{g.name} (probe)", r) for g, r in zip(warm, full)]
    return (out, [(f"{pool[k].name} (probe)", r) for k, r in sorted(last.items()) if r.status is not Status.OPTIMAL],
            len(extra))


def _probe_problem(problem: Problem, st: SearchSettings) -> Problem | None:
    """The coarser grid the probes run on (``probe_intervals`` intervals over the same horizon), or
    None: on the problem's own grid (``probe_intervals`` None, or not below ``problem.N``)."""
    m = st.probe_intervals
    if m is None or m >= problem.N:
        return None
    return problem.replace(N=m)


def _probe_cost(r: Result) -> float:
    """A probe's cost at its last iterate (inf when not finite): after some tens of convex solves
    the cheaper probes are the likelier to end in cheap basins."""
    c = r.history[-1].cost if r.history else math.inf
    return c if math.isfinite(c) else math.inf
