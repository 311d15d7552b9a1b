"""The global search's settings: one validated object (the engine's own settings are the
:class:`~scp_arm.scp.SCPSettings` given to :func:`~scp_arm.solve`; the exploring solves derive
theirs from it). Why each default is what it is: ``docs/search.md``."""

from __future__ import annotations

from dataclasses import dataclass, field

from .screen import ScreenSettings

__all__ = ["SearchSettings"]


@dataclass(frozen=True)
class SearchSettings:
    """Options of the global search."""

    screen_intervals: tuple[int, ...] = (24, 32)  # spline grids of the screen (energy objective); () : none
    refine: int = 3  # distinct screened paths of each grid refined by SCP on the problem's grid
    same_pick: float = 0.1  # [rad] a pick this close to an earlier grid's (every angle at every node) is not
    # refined again (measured on 63 moves: 15 % fewer convex solves, the same optima)
    screen: ScreenSettings = field(default_factory=ScreenSettings)
    random_on_every_grid: bool = False  # the seeded random starts on the finer grids too (measured: no optimum
    # gained on the study's 33 moves, 16 % more Newton iterations)
    screen_chunks: int = 1  # screening tasks per grid (fixed, so the answer does not depend on the workers;
    # 2 cost 18 % more CPU: each chunk pays its fixed cost per iteration until its slowest start ends)
    explore_iterations: int = 100  # convex solves allowed per refined or exploring start
    same_objective: float = 1e-6  # two optima are one when their objectives agree to this (relative) ...
    same_path: float = 0.05  # ... and their angles to this [rad] at every node
    unresolved_flow: float = 0.02  # [rad, rad/s] a best optimum whose interval flow (RK4 with 8× the
    # substeps) is this far from its next node is not resolved by the transcription: its cheapest optima
    # may exploit the integrator, which the screen's smooth paths do not see — the unscreened stage runs
    unscreened: int = 6  # unscreened starts then (the raw guesses of the best-screened starts, every grid's
    # ranks interleaved), each solved by SCP on the problem's grid from the guess itself
    unscreened_batches: int = 3  # at most this many batches of ``unscreened`` starts, the next one only
    unscreened_gain: float = 0.01  # ... while the last lowered the best optimum by this much (relative)
    unscreened_exact: bool = True  # those runs on the exact Hessian from their first iterate (``search``'s
    # exact_local; False: as the other explored starts, exact once the defect is below 0.1)
    refine_exact: bool = True  # each pick refined a second time, on the exact Hessian from its first iterate
    refine_exact_picks: int | None = 2  # ... on a resolved problem only the best this many picks of each
    # grid (None: all; on the 36 moves of analysis/resolved_study.py: 2 the same optima as all 3 in 8 %
    # less time, 1 or 0 one optimum 0.14 % worse, in 23 % / 35 % less time; the raw grid, where the
    # twins found five better optima on 240 moves, keeps all)
    probe_flow: float = 0.02  # [rad, rad/s] when the best optimum's flow gap is above this too (by default the
    # unscreened stage's own trigger), every other raw guess and ``probe_random`` more random ones of each
    # of three kinds are then probed ...
    probe_random: int = 30
    probe_stages: tuple[tuple[int, int], ...] = ((10, 60), (40, 6))  # ... by their exact-Hessian runs: each
    # (convex solves, keep) runs the guesses left for that many solves and keeps the ``keep`` cheapest still
    # running (cost at the last iterate) for the next; those left after the last are solved in full (): none)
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
    # (off: on 5 study moves the same optima, up to 20 % fewer convex solves; the resolve stage retries)
    jobs: int | None = None  # worker processes; None: all cores; 1: in this process
    progress: bool | None = False  # a progress bar over the starts on stderr (None: when stderr is a terminal)
