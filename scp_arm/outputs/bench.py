"""``scp-arm bench``: our solves against CasADi peers on the same transcription, side by side.

For each row and N, in one process: the median wall time over ``reps`` repetitions after a
warm-up of (a) a cold solve, problem building included (interleaved with the peer's repetitions,
so both meet the same machine), and (b) a re-solve with new boundary
conditions reusing what can be reused (the compiled QP for the accel problem; the previous
solution as the initial guess for SCP); the peer from the same initial guess as ours (CasADi SX
expanded, tol 1e-10): IPOPT (MUMPS, default options), CasADi's ``sqpmethod`` with the active-set
QP solver ``qrqp`` and the exact Hessian, or FATROP (the stage-wise form, its Riccati-based
linear solver) — its wall time and its own time from its statistics; objectives and their
relative difference. CasADi is needed (extras ``bench`` or ``test``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..problem.definition import JointBC, PoseBC, Problem
from ..problem.presets import PresetName, preset
from .peers import PEER_NAMES

__all__ = ["ROWS", "BenchRow", "run_bench"]

@dataclass(frozen=True)
class Row:
    """A benchmark row: the preset solved, keyword arguments of our ``solve``, the peer's method
    (:data:`~scp_arm.outputs.peers.PEER_METHODS`) and how many starts it gets (IPOPT's own seeded
    multistart when > 1), and the largest N it runs at."""

    preset: str
    kwargs: dict[str, Any]
    peer_starts: int = 1
    peer: str = "ipopt"
    max_N: int | None = None  # noqa: N815 - the grid size
    default_N: tuple[int, ...] | None = None  # noqa: N815 - its grids unless the caller names grids


#: the bounds of the ``accel-bound`` row: both limits bind on the default move (a QP to solve, not
#: the closed form): J 2.12389 against 2.07771 without them, 52 active bounds at N = 100
ACCEL_BOUNDS = {"amax": (2.0, 2.0), "vmax": (0.6, 1.0)}

ROWS: dict[str, Row] = {
    "accel": Row("accel", {}),  # no bound binds: the closed form
    "accel-bound": Row("accel", {}),  # the QP itself (ACCEL_BOUNDS), beside the raw solver on it
    "torque": Row("torque", {"starts": 1}),  # one local solve from the default guess, as IPOPT gets
    "torque-sqp": Row("torque", {"starts": 1}, peer="sqpmethod"),  # the same against SQP + qrqp ...
    "torque-fatrop": Row("torque", {"starts": 1}, peer="fatrop"),  # ... and against FATROP
    # our default search against IPOPT from 40 starts of its own
    "torque-search": Row("torque", {}, peer_starts=40, default_N=(60, 100)),
    "time": Row("time", {}),
    # SCP even where the relaxation certifies T*, from the default guess (one start, as IPOPT gets)
    "time-scp": Row("time", {"relaxation_first": False, "starts": 1}),
    "ee-pose": Row("ee-pose", {}),  # the default search per IK branch
    "ee-pose-1": Row("ee-pose", {"starts": 1}),  # one guess per IK branch, as IPOPT gets (solve's default:
    # branches side by side from N = POSE_SIDE_BY_SIDE_MIN_N)
    "ee-pose-1-serial": Row("ee-pose", {"starts": 1, "jobs": 1}),  # ... one branch after the other, one core
    # the process `scp-arm solve torque --starts 1 --N n --flow-tol none` against `python -c "import numpy,
    # scipy.sparse, scipy.linalg, clarabel"` (what any such tool must load): start-up included
    "cli": Row("torque", {"starts": 1}, peer="imports", default_N=(100,)),
}


@dataclass(frozen=True)
class BenchRow:
    """One measured row at one N: times [s], iterations (ours: convex solves), objectives."""

    preset: str
    N: int
    ours_cold_s: float
    ours_resolve_s: float
    peer_wall_s: float
    peer_own_s: float
    peer_iterations: int
    ours_objective: float
    peer_objective: float
    ours_iterations: int
    peer: str = "ipopt"
    raw_solver_s: float = math.nan  # accel rows: Clarabel's own setup + solve on the canonical QP (a fresh solver)
    compile_s: float = math.nan  # accel rows: the structure's first compilation (CVXPY, once per process)

    @property
    def rel_diff(self) -> float:
        return abs(self.ours_objective - self.peer_objective) / max(abs(self.peer_objective), 1e-300)

    @property
    def ratio_own(self) -> float:
        """The peer's own time / our cold time (> 1: we are faster)."""
        return self.peer_own_s / self.ours_cold_s


def _problem(name: str, n: int) -> Problem:
    if name == "accel-bound":
        from ..problem.definition import Constraints

        return preset("accel", N=n, constraints=Constraints(theta2_margin=0.1, amax=ACCEL_BOUNDS["amax"],
                                                            vmax=ACCEL_BOUNDS["vmax"]))
    if name == "ee-pose":
        return preset("ee-pose", N=n, goal=PoseBC(0.4, 0.4, None, label="posef"))
    return preset(cast(PresetName, name), N=n).replace(flow_tol=None)  # the peers' (raw) transcription


def _moved(problem: Problem) -> Problem:
    """The same problem with slightly different boundary conditions (for re-solves)."""
    if isinstance(problem.goal, JointBC):
        th = problem.goal.theta
        return problem.replace(goal=JointBC((th[0] + 0.02, th[1] - 0.02), label="thetaf"))
    g = problem.goal
    assert isinstance(g, PoseBC)
    return problem.replace(goal=PoseBC(g.x - 0.01, g.y + 0.01, g.yaw, label="posef"))


def _median(fn: Callable[[], Any], reps: int) -> tuple[float, Any]:
    fn()  # warm-up
    times, last = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        last = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), last


def _peer_runner(problem: Problem, starts: int = 1,
                 method: str = "ipopt") -> Callable[[], tuple[float, float, int, float]]:
    """One repetition of the peer ``method``: (wall, own, iterations, objective), for pose problems
    summed over IK branches (the best objective); every branch from the same initial-guess rule as
    ours, or (``starts`` > 1, IPOPT) from the peer's own seeded multistart."""
    from ..methods.guesses import initial_guess
    from ..methods.poses import compile_pose
    from .peers import IpoptPeer, ipopt_multistart

    if starts > 1:
        def multistart() -> tuple[float, float, int, float]:
            m = ipopt_multistart(problem, starts)
            best = m.best.objective if m.best is not None else math.nan
            return m.build_time_s + m.wall_time_s, m.ipopt_time_s, m.iterations, best

        return multistart

    if problem.joint_space:
        subs = [problem]
    else:
        ends = compile_pose(problem.arm, problem.start, "start").solutions  # type: ignore[arg-type]
        goals = compile_pose(problem.arm, problem.goal, "goal").solutions  # type: ignore[arg-type]
        subs = [problem.replace(start=JointBC(s.theta, label="theta0"), goal=JointBC(g.theta, label="thetaf"))
                for s in ends for g in goals]
    inputs = []
    for sub in subs:
        g = initial_guess(sub)
        inputs.append((sub, g.x, g.u, None if sub.free_time else sub.T))

    def run() -> tuple[float, float, int, float]:
        wall = own = 0.0
        its, best = 0, math.inf
        for sub, x0, u0, t_guess in inputs:
            r = IpoptPeer(sub, method=method).solve(x0, u0, t_guess)
            wall += r.build_time_s + r.solve_time_s
            own += r.ipopt_time_s
            its += r.iterations
            if r.success:
                best = min(best, r.objective)
        return wall, own, its, best

    return run


def _measure(name: str, n: int, reps: int) -> BenchRow:
    """One row at one N: our cold solve interleaved with IPOPT's, then our re-solve."""
    from ..solve import solve

    row = ROWS[name]
    if row.peer == "imports":
        return _measure_process(name, row, n, reps)
    problem, kwargs = _problem(name if name == "accel-bound" else row.preset, n), row.kwargs
    compile_s = _compile_time(problem) if row.preset == "accel" else math.nan
    peer = _peer_runner(problem, row.peer_starts, row.peer)

    def cold_solve() -> Any:
        return solve(problem, verify_continuous=False, **kwargs)

    cold_solve()
    peer()  # warm-up of both
    ours_t, walls, owns = [], [], []
    res: Any = None
    for _ in range(reps):
        t0 = time.perf_counter()
        res = cold_solve()
        ours_t.append(time.perf_counter() - t0)
        wall, own, its, obj = peer()
        walls.append(wall)
        owns.append(own)
    raw = _raw_solver_time(problem, reps) if row.preset == "accel" else math.nan
    return BenchRow(name, n, float(np.median(ours_t)), _resolve_time(row.preset, problem, res, kwargs, reps),
                    float(np.median(walls)), float(np.median(owns)), its, res.objective, obj, res.iterations, row.peer,
                    raw, compile_s)


def _compile_time(problem: Problem) -> float:
    """The structure's first compilation in this process [s] (the cache emptied first)."""
    from ..methods import accel_canonical

    accel_canonical._CACHE.pop(accel_canonical.structure_of(problem), None)
    return accel_canonical.canonical(problem).build_time_s


def _raw_solver_time(problem: Problem, reps: int) -> float:
    """The limit: Clarabel's own setup + solve of the canonical QP [s] (median), its tolerances ours."""
    from ..methods import accel_canonical
    from ..methods.accel_qp import QPSettings

    canon = accel_canonical.canonical(problem)
    b = canon.b(accel_canonical.parameter_values(problem))
    return _median(lambda: canon.solve_raw(b, QPSettings().clarabel_tol), reps)[0]


#: repetitions of a process row at least: a process's wall time varies by ±5 % from one start to the
#: next (measured: medians of 3 pairs 1.45–1.51× apart on the same commit), a pair costs 0.6 s
PROCESS_REPS = 15


def _measure_process(name: str, row: Row, n: int, reps: int) -> BenchRow:
    """The CLI as a process (`scp-arm solve PRESET --starts K --N n` of the row, start-up included)
    against the bare imports, interleaved, at least :data:`PROCESS_REPS` pairs; medians of wall
    times [s]; the objective read from the JSON.
    Both run with bytecode caching on, whatever ``PYTHONDONTWRITEBYTECODE`` says: the warm-up caches
    the package's bytecode as ``pip install`` does (numpy's and scipy's are cached by theirs); an
    editable install otherwise compiles every module of ours on every start (measured: +70 ms)."""
    import json
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}

    ours = [sys.executable, "-m", "scp_arm.cli", "solve", row.preset, "--starts", str(row.kwargs["starts"]),
            "--N", str(n), "--flow-tol", "none", "--json", "-"]  # the raw grid, as the torque row's
    base = [sys.executable, "-c", "import numpy, scipy.sparse, scipy.linalg, clarabel"]

    def wall(cmd: list[str]) -> tuple[float, str]:
        t0 = time.perf_counter()  # (a solve that fails exits 1 and still prints its result)
        out = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env).stdout
        return time.perf_counter() - t0, out

    wall(ours)
    wall(base)  # warm-up of both (the file cache)
    t_ours, t_base, out = [], [], ""
    for _ in range(max(reps, PROCESS_REPS)):
        t, out = wall(ours)
        t_ours.append(t)
        t_base.append(wall(base)[0])
    try:
        objective = float(json.loads(out)["objective"])
    except (ValueError, KeyError, TypeError):  # no result printed
        objective = math.nan
    med = float(np.median(t_base))
    return BenchRow(name, n, float(np.median(t_ours)), math.nan, med, med, 0, objective, math.nan, 0, "imports")


def _resolve_time(name: str, problem: Problem, res: Any, kwargs: dict[str, Any], reps: int) -> float:
    """Median re-solve with moved boundary conditions: the compiled QP (accel), the previous
    solution as the guess (SCP); NaN for pose problems (every branch starts from its own guesses)."""
    from ..methods.accel_qp import AccelQP
    from ..solve import solve

    moved = _moved(problem)
    if name == "accel":
        qp = AccelQP(problem)
        qp.solve(verify_continuous=False)
        goal = moved.goal
        assert isinstance(goal, JointBC)
        return _median(lambda: qp.solve(goal=goal, verify_continuous=False), reps)[0]
    if not problem.joint_space:
        return math.nan
    target = moved.replace(T=res.T) if moved.free_time else moved
    return _median(lambda: solve(target, guess=(res.x, res.u), verify_continuous=False, **kwargs), reps)[0]


#: the grids of a row that does not name its own
DEFAULT_NS = (50, 100, 200, 400, 800)


def run_bench(Ns: tuple[int, ...] | None = None, reps: int = 5,
              presets: tuple[str, ...] = tuple(ROWS), log: Callable[[str], None] | None = None,
              progress: bool | None = False) -> list[BenchRow]:
    """Measure every row at every N (None: each row's own grids, else ``DEFAULT_NS``); see the
    module docstring. Our cold solve and IPOPT are
    interleaved repetition by repetition, so that both see the same state of the machine.
    ``progress``: a bar on stderr (None: when stderr is a terminal); ``log`` a line per row."""
    from ..progress import progress_bar

    todo = [(name, n) for name in presets for n in (Ns or ROWS[name].default_N or DEFAULT_NS)
            if (cap := ROWS[name].max_N) is None or n <= cap]
    bar = progress_bar(len(todo), "bench", "row", enabled=progress)
    rows = []
    try:
        for name, n in todo:
            bar.set_postfix_str(f"{name} N = {n}")
            if log:
                log(f"bench {name} N = {n} ...")
            rows.append(_measure(name, n, reps))
            bar.update(1)
    finally:
        bar.close()
    return rows


def table(rows: list[BenchRow]) -> str:
    """The Markdown table of the measurements."""
    out = ["| row | N | ours cold [ms] | ours re-solve [ms] | raw QP solver [ms] | peer | peer build+solve [ms] | "
           "peer own [ms] | peer it | own / ours | J ours | J peer | rel. diff |", "|---" * 13 + "|"]

    def ms(t: float) -> str:
        return "—" if math.isnan(t) else f"{1e3 * t:.1f}"

    for r in rows:
        out.append(f"| {r.preset} | {r.N} | {1e3 * r.ours_cold_s:.1f} | {ms(r.ours_resolve_s)} | "
                   f"{ms(r.raw_solver_s)} | {PEER_NAMES.get(r.peer, r.peer)} | {1e3 * r.peer_wall_s:.1f} | "
                   f"{1e3 * r.peer_own_s:.1f} | "
                   f"{r.peer_iterations} | {r.ratio_own:.2f} | {r.ours_objective:.10g} | {r.peer_objective:.10g} | "
                   f"{r.rel_diff:.1e} |")
    return "\n".join(out)


def _different_optima(rows: list[BenchRow]) -> str:
    """A sentence naming the rows where the two solvers ended at different local optima."""
    diff = [r for r in rows if r.rel_diff > 1e-6]
    if not diff:
        return "In every row both solvers reached the same optimum (relative difference ≤ 1e-6)."
    return ("Different local optima from the same guess (relative difference > 1e-6; the problem is nonconvex, "
            "neither is wrong): " + ", ".join(f"{r.preset} N = {r.N} (ours {r.ours_objective:.8g}, "
                                              f"{PEER_NAMES.get(r.peer, r.peer)} {r.peer_objective:.8g})"
                                              for r in diff) + ".")


def _accel_sentence(rows: list[BenchRow]) -> str:
    """Our accel re-solve against the raw solver, and the compilation a structure costs once."""
    sel = [r for r in rows if not math.isnan(r.raw_solver_s)]
    if not sel:
        return ""
    return ("\n\nAccel rows, ours re-solve / raw QP solver: " + ", ".join(
        f"{r.preset} N = {r.N}: {r.ours_resolve_s / r.raw_solver_s:.2f}" for r in sel)
        + ". A structure's first compilation (CVXPY build, DCP/QP/DPP check, canonical data; once per process): "
        + ", ".join(f"{r.preset} N = {r.N}: {1e3 * r.compile_s:.0f} ms" for r in sel) + ".")


def exponents(rows: list[BenchRow], lo: int = 100) -> dict[str, tuple[float, float]]:
    """Fitted exponent of time against N (N ≥ lo) per row: (ours cold, the peer's own)."""
    out = {}
    for name in sorted({r.preset for r in rows}):
        sel = [r for r in rows if r.preset == name and r.N >= lo]
        if len(sel) >= 2:
            ln = np.log([r.N for r in sel])
            out[name] = (float(np.polyfit(ln, np.log([r.ours_cold_s for r in sel]), 1)[0]),
                         float(np.polyfit(ln, np.log([r.peer_own_s for r in sel]), 1)[0]))
    return out


def write(rows: list[BenchRow], out: str | Path, note: str = "") -> list[Path]:
    """bench.md, bench_scaling.png and bench.json (the rows) into ``out`` (atomically each);
    ``note``: a paragraph after the description (e.g. which rows come from which run)."""
    import json
    from dataclasses import asdict

    from .._io import atomic_write_text, run_stamp
    from ..solve import POSE_SIDE_BY_SIDE_MIN_N
    from .plotting import plot_bench, save_figure

    out = Path(out)
    fig = plot_bench(rows)
    png = save_figure(fig, out / "bench_scaling.png")
    exps = exponents(rows)
    text = ("# Benchmark: scp_arm against CasADi peers on the same transcription\n\n"
            "Medians after a warm-up, one process per run; our cold solves and the peer's runs alternate "
            "repetition by repetition (the machine's speed drifts by tens of percent between runs). "
            "Ours cold: build + solve. Re-solve: new "
            "boundary conditions, reusing the compiled QP (accel) or the previous solution as the guess "
            "(SCP). Peers (CasADi SX expanded, tol 1e-10, the same initial guess as ours): IPOPT with MUMPS; "
            "`sqpmethod` with the active-set QP solver `qrqp` and the exact Hessian (row `torque-sqp`) and "
            "FATROP (`structure_detection: auto`, row `torque-fatrop`), both on the stage-wise form [x0, u0, "
            "x1, …], gap-closing constraints in stage order, the boundary conditions as bounds (on it qrqp "
            "is 2.9× faster at N = 800 than on [vec(X), vec(U)]); for the pose "
            "problem summed over its IK branches (one guess each). Rows: `accel` is the preset, where no bound "
            "binds (our closed form answers, no QP solver runs); `accel-bound` the same move with "
            f"amax = {ACCEL_BOUNDS['amax'][0]:g} rad/s² and vmax = {ACCEL_BOUNDS['vmax']} rad/s, which bind: the "
            "QP itself (Clarabel on CVXPY's canonical data, compiled once per structure, updated in place), "
            "polished on its banded KKT system; `raw QP solver` is Clarabel's own setup + solve of that "
            "canonical QP with a fresh solver — the least any caller of the QP pays. `torque`, `torque-sqp` and "
            "`torque-fatrop` are one local solve of ours (`starts=1`) against each peer; `time` is our "
            "default, which returns the convex relaxation's optimum when it satisfies every constraint "
            "(then globally optimal, no SCP); `time-scp` forces one SCP run for the same problem from the "
            "default guess (the work IPOPT gets; in dilated time: state (θ, Tθ̇, T²), control T²θ̈, the "
            "same transcription with linear dynamics — IPOPT solves the (h, x, u) form); "
            "`torque-search` is our default global search (screen + SCP refinements, 2 worker processes) "
            "against IPOPT from 40 starts of its own (its own time summed over the starts), at N = 60 and "
            "100; `ee-pose` is our default search per IK branch; `ee-pose-1` one guess per branch, the work "
            "IPOPT gets, as `solve` runs it by default (the branches side by side on 2 worker processes from N = "
            f"{POSE_SIDE_BY_SIDE_MIN_N}, one after the other below it), "
            "and `ee-pose-1-serial` the same one branch after the other in this process (IPOPT's own time "
            "is summed over the branches, one core). `own / ours` > 1 means we are faster than the peer's "
            "own solver time.\n\n" + (note.strip() + "\n\n" if note.strip() else "")
            + table(rows) + "\n\n" + _different_optima(rows) + _accel_sentence(rows)
            + "\n\nFitted exponent of time against N (N ≥ 100): "
            + ", ".join(f"{k}: ours {a:.2f}, peer {b:.2f}" for k, (a, b) in exps.items())
            + "\n\n![scaling](bench_scaling.png)\n")
    md = atomic_write_text(out / "bench.md", text.rstrip("\n") + "\n\n" + run_stamp() + "\n")
    data = atomic_write_text(out / "bench.json", json.dumps([asdict(r) for r in rows], indent=1) + "\n")
    return [md, png, data]
