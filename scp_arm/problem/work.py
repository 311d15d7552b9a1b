"""How much memory and time a solve will take, before it starts: an estimate from the grid, and the
limits a solve is refused above (unless forced).

Measured on the reference machine (2 cores, 24 GiB; `/usr/bin/time` of `scp-arm solve torque`): the
default search holds 109 MB at N = 400 and 147 MB at N = 800 after 45 s and 93 s; one local solve
159 MB and 1.4 s at N = 2000. So about :data:`BASE_BYTES` plus :data:`BYTES_PER_INTERVAL` per
interval (per worker), and :data:`SEARCH_SECONDS_PER_INTERVAL` (the search) or
:data:`LOCAL_SECONDS_PER_INTERVAL` (one start) per interval. The estimate is for a nonconvex problem
(SCP); a convex one is one QP in O(N) and is never refused.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..errors import WorkLimitError
from .definition import Problem

__all__ = ["MAX_BYTES", "MAX_SECONDS", "WorkEstimate", "check_work", "estimate_work"]

BASE_BYTES = 70e6  # [B] a process with the solvers loaded
BYTES_PER_INTERVAL = 100e3  # [B] per interval of a nonconvex problem, per worker
SEARCH_SECONDS_PER_INTERVAL = 0.12  # [s] the default search, per interval (2 cores)
LOCAL_SECONDS_PER_INTERVAL = 7e-4  # [s] one local solve, per interval
#: the limits: memory at most half the machine's (and 8 GB), time at most an hour
MAX_SECONDS = 3600.0


def _machine_bytes() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 16e9


MAX_BYTES = min(8e9, 0.5 * _machine_bytes())


@dataclass(frozen=True)
class WorkEstimate:
    """What a solve is expected to take: peak memory [B] and wall time [s]."""

    memory_bytes: float
    seconds: float

    def describe(self) -> str:
        return f"about {self.memory_bytes / 1e9:.2g} GB and {_duration(self.seconds)}"


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.0f} min" if s < 7200 else f"{s / 3600:.1f} h"


def estimate_work(problem: Problem, starts: int | None = None, workers: int = 1) -> WorkEstimate:
    """The estimate for ``problem`` (module docstring).

    Parameters
    ----------
    problem : Problem
        The problem to be solved.
    starts : int or None
        None: the default search; else that many local solves.
    workers : int, default 1
        Worker processes (each holds its own copy of the transcription).

    Returns
    -------
    WorkEstimate
        Peak memory [B] and wall time [s]; near zero for a convex problem (one QP in O(N))."""
    if not problem.nonconvex_parts():
        return WorkEstimate(BASE_BYTES + 2e3 * problem.N, 1e-5 * problem.N)
    substeps = problem.max_substeps if problem.flow_tol is None else 1
    per = BYTES_PER_INTERVAL * problem.N * max(1.0, substeps / 4)
    seconds = (SEARCH_SECONDS_PER_INTERVAL if starts is None else LOCAL_SECONDS_PER_INTERVAL * starts) * problem.N
    return WorkEstimate(BASE_BYTES + per * max(1, workers), seconds * max(1.0, substeps / 4) / max(1, min(workers, 2)))


def check_work(problem: Problem, starts: int | None = None, workers: int = 1) -> WorkEstimate:
    """The estimate, or :class:`~scp_arm.errors.WorkLimitError` when it is above :data:`MAX_BYTES` or
    :data:`MAX_SECONDS` (lift with ``SCPSettings(work_limits=False)``, CLI ``--force``)."""
    est = estimate_work(problem, starts, workers)
    if est.memory_bytes > MAX_BYTES or est.seconds > MAX_SECONDS:
        what = "the default search" if starts is None else f"{starts} local solve{'s' * (starts > 1)}"
        raise WorkLimitError(
            f"N = {problem.N}: {what} of this nonconvex problem would take {est.describe()} (estimated from the "
            f"grid), above the limits of {MAX_BYTES / 1e9:.2g} GB and {_duration(MAX_SECONDS)}; use fewer intervals "
            "or --starts 1, or --force (API: scp_settings=SCPSettings(work_limits=False)) to run it anyway")
    return est
