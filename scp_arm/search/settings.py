"""The global search's settings: one validated object (the engine's own settings are the
:class:`~scp_arm.scp.SCPSettings` given to :func:`~scp_arm.solve`; the exploring solves derive
theirs from it). Why each default is what it is: ``scp_arm/docs/search.md``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

from ..errors import InvalidParameterError, is_integer
from .screen import ScreenSettings

__all__ = ["SearchSettings"]


@dataclass(frozen=True)
class SearchSettings:
    """Options of the global search, validated when made (a bad value raises
    :class:`~scp_arm.errors.InvalidParameterError` naming the field and its range). Each field's
    comment says what it does and its unit; ``scp_arm/docs/search.md`` the measurements behind the
    defaults. The engine's own settings are not here: the search's local solves take the
    :class:`~scp_arm.scp.SCPSettings` given to :func:`~scp_arm.solve` (on Clarabel unless a
    backend is named), the exploring ones capped at ``explore_iterations`` convex solves."""

    screen_intervals: tuple[int, ...] = (24, 32)  # spline grids of the screen (energy objective); () : none
    refine: int = 3  # distinct screened paths of each grid refined by SCP on the problem's grid
    same_pick: float = 0.1  # [rad] a pick this close to an earlier grid's (every angle at every node) is not
    # refined again
    screen: ScreenSettings = field(default_factory=ScreenSettings)
    random_on_every_grid: bool = False  # the seeded random starts on the finer grids too
    screen_chunks: int = 1  # screening tasks per grid (fixed, so the answer does not depend on the workers)
    explore_iterations: int = 100  # convex solves allowed per refined or exploring start
    same_objective: float = 1e-6  # two optima are one when their objectives agree to this (relative) ...
    same_path: float = 0.05  # ... and their angles to this [rad] at every node
    unresolved_flow: float = 0.02  # [rad, rad/s] a best optimum whose interval flow (RK4 with 8× the
    # substeps) is this far from its next node is not resolved by the transcription: its cheapest optima
    # may exploit the integrator, which the screen's smooth paths do not see — the unscreened stage runs
    screen_trust: float = 0.95  # on a resolved problem, a best optimum below this × the cheapest screened
    # cost says the cheapest optima move faster than the spline grids follow: the screen's ranking is not
    # trusted, the unscreened stage and its probes run (0: never)
    unscreened: int = 6  # unscreened starts then (the raw guesses of the best-screened starts, every grid's
    # ranks interleaved), each solved by SCP on the problem's grid from the guess itself
    unscreened_batches: int = 3  # at most this many batches of ``unscreened`` starts, the next one only
    unscreened_gain: float = 0.01  # ... while the last lowered the best optimum by this much (relative)
    unscreened_exact: bool = True  # those runs on the exact Hessian from their first iterate (``search``'s
    # exact_local; False: as the other explored starts, exact once the defect is below 0.1)
    refine_exact: bool = True  # each pick refined a second time, on the exact Hessian from its first iterate
    refine_exact_picks: int | None = 2  # ... on a resolved problem only the best this many picks of each
    # grid (None: all; the raw grid keeps all)
    probe_flow: float = 0.02  # [rad, rad/s] when the best optimum's flow gap is above this too (by default the
    # unscreened stage's own trigger), every other raw guess and ``probe_random`` more random ones of each
    # of three kinds are then probed ...
    probe_random: int = 30
    probe_stages: tuple[tuple[int, int], ...] = ((10, 60), (40, 6))  # ... by their exact-Hessian runs: each
    # (convex solves, keep) runs the guesses left for that many solves and keeps the ``keep`` cheapest still
    # running (cost at the last iterate) for the next; those left after the last are solved in full (): none)
    distrust_probe_stages: tuple[tuple[int, int], ...] = ((5, 40), (20, 4))  # the probes' stages when the
    # screen is distrusted on a resolved problem (``screen_trust``): lighter, as the probes there are only
    # looking for the basins the splines cannot follow, not a lottery of integrator artifacts
    probe_intervals: int | None = None  # the probes on this many intervals (the same horizon; None or not
    # below N: on the problem's grid), the cheapest converged and surviving ones then solved on the
    # problem's grid from their last iterates
    resume: int = 2  # runs out of convex solves that are cheaper than the best optimum and nearly feasible
    # (dynamics defect <= resume_defect) are resumed from their last iterate, the cheapest this many
    resume_defect: float = 0.1  # [state units]
    explore_flow_tol: float = 1e-3  # [state units] on a resolved problem the starts are explored on this looser
    # accuracy (the substeps from the error estimate at it: a few per interval), where the integrator's
    # artifacts of the raw grid (flow defects up to rad) cannot arise, then ...
    resolve: int = 4  # ... the cheapest this many distinct optima are resolved to the problem's flow_tol from
    # their explored answers, and the search ranks them by their resolved cost
    resolve_within: float = 1.0  # ... those at most this much (relative) above the cheapest explored one
    explore_rounds: int = 4  # an exploring solve re-grids from its answer at most this many times
    explore_safety: float = 0.1  # ... aiming its grid at this × explore_flow_tol
    explore_retry: bool = False  # an exploring solve that does not converge is tried again on twice the counts
    # (free final time always retries; so does the resolve stage)
    jobs: int | None = None  # worker processes; None: all cores; 1: in this process
    progress: bool | None = False  # a progress bar over the starts on stderr (None: when stderr is a terminal)

    def __post_init__(self) -> None:
        for f in fields(self):
            name, value = f.name, getattr(self, f.name)
            if name in _CHECKS:
                ok, allowed = _CHECKS[name]
                if not ok(value):
                    raise InvalidParameterError(name, value, allowed)
        if not isinstance(self.screen, ScreenSettings):
            raise InvalidParameterError("screen", self.screen, "must be a ScreenSettings")


#: a test of a value and the allowed range its error states
_Check = tuple[Callable[[Any], bool], str]


def _count(low: int) -> _Check:
    return (lambda v: is_integer(v) and v >= low), f"must be an integer >= {low}"


def _number(low: float, *, strict: bool = False, high: float = math.inf, inf: bool = False) -> _Check:
    def ok(v: object) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            return False
        if v == math.inf:
            return inf
        return (v > low if strict else v >= low) and v <= high

    bound = f"> {low:g}" if strict else f">= {low:g}"
    upper = f" and <= {high:g}" if high < math.inf else ""
    return ok, f"must be a number {bound}{upper}" + (" (or inf)" if inf else "")


def _flag(none: bool = False) -> _Check:
    return ((lambda v: isinstance(v, bool) or (none and v is None)),
            "must be True or False" + (" or None" if none else ""))


def _optional(check: _Check) -> _Check:
    ok, allowed = check
    return (lambda v: v is None or ok(v)), f"{allowed}, or None"


def _grids(v: object) -> bool:
    return isinstance(v, tuple) and all(isinstance(m, int) and not isinstance(m, bool) and m >= 4 for m in v)


def _stages(v: object) -> bool:
    return isinstance(v, tuple) and all(
        isinstance(s, tuple) and len(s) == 2 and all(isinstance(k, int) and not isinstance(k, bool) and k >= 1
                                                      for k in s) for s in v)


#: field → (test, the allowed range said in the error)
_CHECKS: dict[str, _Check] = {
    "screen_intervals": (_grids, "must be a tuple of spline grids M >= 4, e.g. (24, 32), or () for none"),
    "refine": _count(0), "same_pick": _number(0.0), "random_on_every_grid": _flag(), "screen_chunks": _count(1),
    "explore_iterations": _count(1), "same_objective": _number(0.0), "same_path": _number(0.0),
    "unresolved_flow": _number(0.0, inf=True), "screen_trust": _number(0.0), "unscreened": _count(0),
    "unscreened_batches": _count(1),
    "unscreened_gain": _number(0.0), "unscreened_exact": _flag(), "refine_exact": _flag(),
    "refine_exact_picks": _optional(_count(0)), "probe_flow": _number(0.0, inf=True), "probe_random": _count(0),
    "probe_stages": (_stages, "must be a tuple of (convex solves >= 1, keep >= 1) pairs, or ()"),
    "probe_intervals": _optional(_count(2)),
    "distrust_probe_stages": (_stages, "must be a tuple of (convex solves >= 1, keep >= 1) pairs, or ()"),
    "resume": _count(0), "resume_defect": _number(0.0), "explore_flow_tol": _number(0.0, strict=True),
    "resolve": _count(1), "resolve_within": _number(0.0, inf=True), "explore_rounds": _count(0),
    "explore_safety": _number(0.0, strict=True, high=1.0), "explore_retry": _flag(),
    "jobs": _optional(_count(1)), "progress": _flag(none=True),
}
