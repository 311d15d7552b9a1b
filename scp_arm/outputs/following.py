"""Following a motion: open loop against the time-varying LQR, on the nominal arm and on perturbed
ones, in named cases and seeded random trials (what ``scp-arm track`` and the report's
"Following the motion" print).

A case is an arm (mass errors relative to the problem's own), a start error [rad] added to both
joint angles, and torque noise (standard deviation × the largest nominal |u| of each joint); a
random trial draws each mass error and each joint's start error uniformly within ± the given
bounds, and its noise from its own seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, is_dataclass, replace
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..executors import run_tasks
from ..model.base import Manipulator
from ..results.closed_loop import Simulation, simulate
from ..results.result import Result
from ..results.tracking import TrackingController

__all__ = ["MASSES", "REPORT_CASES", "REPORT_TRIALS", "Case", "Outcome", "ReportFollowing", "distribution",
           "following_numbers", "given_cases", "measure_following", "random_cases", "report_markdown", "run_cases",
           "summary_rows", "table"]

#: the arm parameters a mass error may name
MASSES = ("m1", "m2", "I1", "I2", "b1", "b2", "J1", "J2", "payload")


@dataclass(frozen=True)
class Case:
    """One run of the motion: ``mass_error`` {"m1": 0.05, …} (relative), ``x0_error`` ``(2,)``
    [rad] added to the start angles, ``torque_noise`` (× the largest |u|) with its ``seed``."""

    name: str
    mass_error: tuple[tuple[str, float], ...] = ()
    x0_error: tuple[float, float] = (0.0, 0.0)
    torque_noise: float = 0.0
    seed: int | None = None
    random: bool = False

    def arm(self, nominal: Manipulator) -> Manipulator | None:
        """The perturbed arm (None: the nominal one)."""
        if not self.mass_error:
            return None
        if not is_dataclass(nominal):
            raise InvalidParameterError("mass_error", dict(self.mass_error),
                                        "perturbs the parameters of an Arm; this model has none it can name")
        return replace(nominal, **{k: getattr(nominal, k) * (1.0 + e) for k, e in self.mass_error})  # type: ignore[type-var]


@dataclass(frozen=True, eq=False)
class Outcome:
    """A case and its two runs."""

    case: Case
    open_loop: Simulation
    closed_loop: Simulation


def given_cases(mass_error: dict[str, float] | None = None, x0_error: float = 0.0,
                torque_noise: float = 0.0, seed: int = 0) -> list[Case]:
    """"nominal", and "as given" (every given error at its value) when any is given."""
    cases = [Case("nominal")]
    errors = tuple(sorted((mass_error or {}).items()))
    if errors or x0_error or torque_noise:
        what = [f"{k} {100 * e:+g} %" for k, e in errors] + ([f"start {x0_error:+g} rad"] if x0_error else [])
        what += [f"torque noise {100 * torque_noise:g} %"] if torque_noise else []
        cases.append(Case(", ".join(what), errors, (x0_error, x0_error), torque_noise, seed))
    return cases


def random_cases(trials: int, mass_error: dict[str, float], x0_error: float, torque_noise: float,
                 seed: int = 0) -> list[Case]:
    """``trials`` seeded random cases within ± the given bounds (module docstring)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(trials):
        masses = tuple((k, float(rng.uniform(-e, e))) for k, e in sorted(mass_error.items()))
        x0 = tuple(float(v) for v in rng.uniform(-x0_error, x0_error, 2))
        out.append(Case(f"random {i}", masses, (x0[0], x0[1]), torque_noise, seed * 100003 + i, random=True))
    return out


def run_cases(result: Result, controller: TrackingController, cases: list[Case], jobs: int | None = 1,
              executor: Any = None) -> list[Outcome]:
    """Each case open loop and with ``controller``, on ``jobs`` worker processes or ``executor``
    (the answers do not depend on either)."""
    tasks = [(result, controller, c) for c in cases]
    return run_tasks(_run_case, tasks, executor, jobs)


def _run_case(task: tuple[Result, TrackingController, Case]) -> Outcome:
    result, controller, case = task
    x0 = result.x[0] + np.array([*case.x0_error, 0.0, 0.0])
    arm = case.arm(result.problem.arm) if case.mass_error else None
    runs = [simulate(result, c, arm=arm, x0=x0, torque_noise=case.torque_noise, seed=case.seed)
            for c in (None, controller)]
    return Outcome(case, runs[0], runs[1])


def _worst_limit(s: Simulation) -> str:
    worst = max(s.violations.values(), default=0.0)
    return "held" if worst <= 1e-9 else f"{worst:.2g}"


def _case_row(o: Outcome) -> str:
    """A named case as a table row: open- and closed-loop final errors (the angles'), J, the limits."""
    return (f"| {o.case.name} | {o.open_loop.final_error:.3g} | {o.closed_loop.final_error:.3g} "
            f"({o.closed_loop.final_angle_error:.3g}) | {o.closed_loop.objective:.5g} | "
            f"{_worst_limit(o.closed_loop)} |")


@dataclass(frozen=True)
class _Trials:
    """The random runs' figures, each ``(trials,)``: final errors open and closed loop, the closed
    loop's angles alone and J, and the worst limit violation over all of them."""

    open_loop: np.ndarray
    closed_loop: np.ndarray
    angles: np.ndarray
    objective: np.ndarray
    worst: float

    @classmethod
    def of(cls, runs: list[Outcome]) -> _Trials:
        return cls(np.array([o.open_loop.final_error for o in runs]),
                   np.array([o.closed_loop.final_error for o in runs]),
                   np.array([o.closed_loop.final_angle_error for o in runs]),
                   np.array([o.closed_loop.objective for o in runs]),
                   max((max(o.closed_loop.violations.values(), default=0.0) for o in runs), default=0.0))


def table(outcomes: list[Outcome], nominal_objective: float) -> str:
    """A Markdown table: per named case the open- and closed-loop final errors [rad, rad/s], J and
    the limits along the way; the random trials summarised by their distribution."""
    lines = ["| case | open loop: final error | closed loop: final error (angles) | J closed loop (nominal "
             f"{nominal_objective:.5g}) | limits along the way (closed loop) |", "|---|---|---|---|---|"]
    lines += [_case_row(o) for o in outcomes if not o.case.random]
    return "\n".join(lines + summary_rows(outcomes))


def summary_rows(outcomes: list[Outcome]) -> list[str]:
    """The random trials as table rows: median and largest final error, open and closed loop,
    J's median and largest, the limits' worst violation."""
    rnd = [o for o in outcomes if o.case.random]
    if not rnd:
        return []
    s = _Trials.of(rnd)
    return [f"| {len(rnd)} random trials: median / max | "
            f"{np.median(s.open_loop):.3g} / {np.max(s.open_loop):.3g} | "
            f"{np.median(s.closed_loop):.3g} / {np.max(s.closed_loop):.3g} ({np.max(s.angles):.3g}) | "
            f"{np.median(s.objective):.5g} / {np.max(s.objective):.5g} | "
            f"{'held' if s.worst <= 1e-9 else f'{s.worst:.2g}'} |"]


def distribution(outcomes: list[Outcome]) -> dict[str, float]:
    """The random trials' closed-loop final errors: count, median, 95th percentile, max [rad, rad/s],
    and J's largest ratio to the nominal closed-loop J."""
    rnd = [o for o in outcomes if o.case.random]
    if not rnd:
        return {"trials": 0}
    s = _Trials.of(rnd)
    nominal = next((o for o in outcomes if o.case.name == "nominal"), None)
    j0 = nominal.closed_loop.objective if nominal is not None else math.nan
    return {"trials": len(rnd), "median": float(np.median(s.closed_loop)),
            "p95": float(np.percentile(s.closed_loop, 95)), "max": float(np.max(s.closed_loop)),
            "max_angle": float(np.max(s.angles)), "J_ratio_max": float(np.max(s.objective) / j0)}


#: the report's named cases on the best motion: (name, mass errors, start error [rad])
REPORT_CASES = (("nominal", (), 0.0), ("start 0.01 rad off in both joints", (), 0.01),
                ("m2 + 5 %", (("m2", 0.05),), 0.0), ("m2 + 5 % and start 0.01 rad off", (("m2", 0.05),), 0.01),
                ("m1 − 10 %, m2 + 10 %", (("m1", -0.1), ("m2", 0.1)), 0.0))
#: the report's random trials: count, mass bounds, start bound [rad], torque noise, seed
REPORT_TRIALS = (100, {"m1": 0.05, "m2": 0.05}, 0.01, 0.01, 0)


@dataclass(frozen=True, eq=False)
class ReportFollowing:
    """What the report's "Following the motion" states: the named cases on the best motion, the
    random trials on the best and the straight-line motions, and the figure's case."""

    best: Result
    straight: Result
    controller: TrackingController  # the best motion's (default gains)
    named: list[Outcome]
    trials_best: list[Outcome]
    trials_straight: list[Outcome]
    seconds: float

    @property
    def figure_case(self) -> Outcome:
        return self.named[3]


def measure_following(best: Result, straight: Result, jobs: int | None = None) -> ReportFollowing:
    """The report's runs (:data:`REPORT_CASES`, :data:`REPORT_TRIALS`) with the default gains."""
    import time

    t0 = time.perf_counter()
    count, masses, x0, noise, seed = REPORT_TRIALS
    named_cases = [Case(name, m, (e, e)) for name, m, e in REPORT_CASES]
    rnd = random_cases(count, masses, x0, noise, seed)
    controller = best.tracking()
    best_runs = run_cases(best, controller, named_cases + rnd, jobs=jobs)
    straight_runs = run_cases(straight, straight.tracking(), rnd, jobs=jobs)
    return ReportFollowing(best, straight, controller, best_runs[:len(named_cases)], best_runs[len(named_cases):],
                           straight_runs, time.perf_counter() - t0)


_TRIALS_HEAD = ("| motion | open loop: final error median / max | closed loop: median / 95 % / max (angles: max) | "
                "within 0.05 | "
                "J closed loop median / max |\n|---|---|---|---|---|")


def report_markdown(f: ReportFollowing, figure: str) -> str:
    """The report's section "Following the motion"."""
    count, masses, x0, noise, seed = REPORT_TRIALS
    c = f.controller
    rows = [_case_row(o) for o in f.named]

    def dist(runs: list[Outcome], r: Result, label: str) -> str:
        s = _Trials.of(runs)
        cl = s.closed_loop
        return (f"| {label} (J = {r.objective:.6g}) | {np.median(s.open_loop):.3g} / {np.max(s.open_loop):.3g} | "
                f"{np.median(cl):.3g} / {np.percentile(cl, 95):.3g} / {np.max(cl):.3g} ({np.max(s.angles):.3g}) | "
                f"{int(np.sum(cl <= 0.05))} of {len(runs)} | {np.median(s.objective):.5g} / "
                f"{np.max(s.objective):.5g} |")

    return f"""## Following the motion

The best torque motion swings the arm past hanging and rides gravity: open loop it is a knife edge.
Each row runs the held torques on the arm (the exact flow, DOP853, rtol 1e-12), open loop and with
the time-varying LQR along the motion (`result.tracking()`: the Riccati recursion on the
transcription's own exact Jacobians; default weights by Bryson's rule: Q = diag(1/{0.01:g}², 1/{0.01:g}²,
1/{0.1:g}², 1/{0.1:g}²), R = diag(1/max|τ_j|²) = diag({c.R[0, 0]:.3g}, {c.R[1, 1]:.3g}) 1/(N·m)², Q_f = 10 Q;
`u = u_k − K_k (x(t_k) − x_k)` held over interval k). Final error: max |x(T) − x_N| [rad, rad/s] (in
brackets: over the angles alone [rad]); limits: the largest θ2-limit or ground violation along the
closed-loop flow (8 points per interval; "held": none). Best motion: J = {f.best.objective:.10g}, N = {f.best.N}.

| case | open loop: final error | closed loop: final error (angles) | J closed loop | limits along the way |
|---|---|---|---|---|
{chr(10).join(rows)}

![the best motion under m2 + 5 % and a 0.01 rad start error]({figure})

{count} random trials (seed {seed}): each mass uniform within ± {100 * masses['m1']:g} %, each start
angle within ± {x0:g} rad, torque noise {100 * noise:g} % (standard deviation × the largest nominal |τ|
of each joint, per interval), the same trials for both motions:

{_TRIALS_HEAD}
{dist(f.trials_best, f.best, "best: the search's")}
{dist(f.trials_straight, f.straight, "straight line: one start")}

What the loop does not promise: the gains are those of the linearisation, so large errors and model
errors have no guarantee, saturation (applied at the problem's torque limits where it has them) is
not part of the design, and the θ2 and ground limits are checked along the way, not enforced. The
runs took {f.seconds:.1f} s. `scp-arm track RESULT.json` runs the same on any result.
"""


def following_numbers(f: ReportFollowing) -> dict[str, Any]:
    """The report's runs for results.json: per case the final errors, J and the limits."""
    def run(o: Outcome) -> dict[str, Any]:
        return {"case": o.case.name, "mass_error": dict(o.case.mass_error), "x0_error": list(o.case.x0_error),
                "torque_noise": o.case.torque_noise, "open_loop_final_error": o.open_loop.final_error,
                "closed_loop_final_error": o.closed_loop.final_error,
                "closed_loop_final_angle_error": o.closed_loop.final_angle_error,
                "closed_loop_J": o.closed_loop.objective,
                "closed_loop_violations": o.closed_loop.violations}

    return {"best_J": f.best.objective, "straight_J": f.straight.objective, "named": [run(o) for o in f.named],
            "trials_best": [run(o) for o in f.trials_best], "trials_straight": [run(o) for o in f.trials_straight],
            "distribution_best": distribution([*f.named[:1], *f.trials_best]),
            "seconds": f.seconds}
