"""Many problems at once: :func:`solve_many`, and resumable sweeps written to Parquet.

A sweep is a list of points — the varied parameters and the :class:`~scp_arm.problem.definition.Problem`
they make — solved on worker processes, any ``concurrent.futures.Executor`` or a
``dask.distributed.Client`` (Dask does the scheduling, the retries and the data movement).
Every finished row is saved at once (``DIR/.rows/KEY.json``, written atomically), so a sweep
killed at any moment loses nothing that was solved; rerunning it solves only the missing rows.
When every row is there, ``DIR/results.parquet`` is written (atomically: a partial file never
replaces a whole one) in the points' order. Its rows are a function of the problems alone —
identical whatever the number or kind of workers; the machine-dependent wall times go to
``DIR/timings.parquet``. Parquet needs pyarrow (the ``sweep`` extra).

Columns of ``results.parquet``: ``row`` (position in the sweep), the varied parameters (one
column each, ``vary_`` + the flag's name with ``-`` → ``_``: ``vary_T``, ``vary_tau_max``),
``key`` (hash of the problem definition and the solve options), ``problem`` (the full problem
definition, JSON), ``status``, ``message``, ``objective`` (J, or T [s] for free final time),
``T`` [s], ``N``, ``iterations`` (convex solves), ``optimality``, ``method``, ``solver``,
``verified``, ``max_dynamics_defect``, ``max_constraint_violation``, ``max_flow_defect``,
``open_loop_drift``, ``local_optima`` (distinct optima found), and the trajectory: ``t`` [s]
``(N+1)``, ``x`` ``(N+1)×4`` [rad, rad/s], ``u`` ``N×2`` (θ̈ [rad/s²] or τ [N·m]) as list
columns.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._io import atomic_write, atomic_write_text
from ..errors import InvalidParameterError, MissingDependencyError, count, is_integer
from ..executors import completed
from ..problem.definition import Problem
from ..progress import progress_bar
from ..results.result import Result, jsonable

__all__ = ["SweepOutcome", "SweepPoint", "problem_definition", "read_rows", "run_sweep", "solve_many"]

#: the folder of the saved rows inside a sweep's output folder
ROWS_DIR = ".rows"
#: the file that names the sweep an output folder belongs to
SPEC_FILE = "sweep.json"


def problem_definition(problem: Problem) -> str:
    """The full definition of a problem as canonical JSON (sorted keys)."""
    return json.dumps(jsonable(problem.to_dict()), sort_keys=True, allow_nan=False)


@dataclass(frozen=True)
class _SolveTask:
    problem: Problem
    options: tuple[tuple[str, Any], ...]  # keyword arguments of solve()


def _solve_one(task: _SolveTask) -> tuple[Result, float]:
    """Solve in this process (its own starts serially: workers do not fork workers)."""
    from ..solve import solve

    t0 = time.perf_counter()
    result = solve(task.problem, jobs=1, **dict(task.options))
    return result, time.perf_counter() - t0


def solve_many(problems: Sequence[Problem], *, executor: Any = None, jobs: int | None = None,
               progress: bool | None = False, **solve_options: Any) -> list[Result]:
    """``[solve(p, **solve_options) for p in problems]``, in order, on ``executor`` (a
    concurrent.futures Executor or a dask.distributed Client) or ``jobs`` worker processes
    (None: all cores; 1: in this process). Each problem's own starts run serially in its
    worker, so the results equal single solves; convex acceleration problems (with no option but
    ``solver``, ``qp_settings``, ``verify_continuous``) are solved together in this process by
    :func:`~scp_arm.solve.solve_convex_many` (equal to single solves, one factorisation for the
    moves of a grid). ``progress``: a bar over the problems on stderr
    (None: when stderr is a terminal). Raises :class:`~scp_arm.errors.InvalidParameterError` for
    a ``jobs`` that is not an integer >= 1."""
    jobs = None if jobs is None else count("jobs", jobs)
    opts = tuple(sorted(solve_options.items()))
    out: list[Result | None] = [None] * len(problems)
    bar = progress_bar(len(problems), "solving", "problem", enabled=progress)
    from ..solve import solve_convex_many

    try:
        convex, rest = _convex_batches(problems, solve_options)
        if convex:
            together = solve_convex_many([problems[i] for i in convex], **_convex_options(solve_options))
            for i, r in zip(convex, together):
                out[i] = r
            bar.update(len(convex))
        tasks = [_SolveTask(problems[i], opts) for i in rest]
        for k, (r, _) in completed(_solve_one, tasks, executor, jobs):
            out[rest[k]] = r
            bar.update(1)
    finally:
        bar.close()
    return [r for r in out if r is not None]


#: convex points solved together between two saves of their rows
CONVEX_CHUNK = 64
#: the options of solve() that the batched convex path takes ...
_CONVEX_OPTIONS = frozenset({"solver", "qp_settings", "verify_continuous"})
#: ... and those that do not change a convex problem's answer (one QP, one optimum: no starts)
_CONVEX_IGNORES = frozenset({"starts", "jobs"})


def _convex_options(options: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in options.items() if k in _CONVEX_OPTIONS}


def _convex_batches(problems: Sequence[Problem], options: Mapping[str, Any]) -> tuple[list[int], list[int]]:
    """(the indices solved together in this process by :func:`~scp_arm.solve.solve_convex_many`, the
    rest): convex acceleration problems, unless an option only :func:`~scp_arm.solve.solve` takes is given."""
    from ..solve import convex_batch

    starts = options.get("starts")
    valid_starts = starts is None or (is_integer(starts) and starts >= 1)
    if not set(options) <= _CONVEX_OPTIONS | _CONVEX_IGNORES or not valid_starts:
        return [], list(range(len(problems)))  # (solve() refuses a bad value, by name, for every problem)
    convex = [i for i, p in enumerate(problems) if isinstance(p, Problem) and convex_batch(p) is not None]
    chosen = set(convex)
    return convex, [i for i in range(len(problems)) if i not in chosen]


@dataclass(frozen=True)
class SweepPoint:
    """One row of a sweep: the varied parameters (name → value) and the problem they make."""

    params: Mapping[str, Any]
    problem: Problem


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep run did: the folder, the rows (in the points' order), how many were solved
    now and how many were found saved, and the wall time [s]."""

    out: Path
    rows: list[dict[str, Any]] = field(repr=False)
    solved: int
    reused: int
    seconds: float
    files: tuple[Path, ...] = ()


def _key(problem: Problem, options: Mapping[str, Any]) -> str:
    text = problem_definition(problem) + json.dumps(jsonable(dict(options)), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _row(index: int, point: SweepPoint, key: str, r: Result) -> dict[str, Any]:
    v = r.verification
    row: dict[str, Any] = {"row": index}
    row.update({f"vary_{name}": jsonable(value) for name, value in point.params.items()})
    row.update(
        key=key, problem=problem_definition(point.problem), status=r.status.value, message=r.message,
        objective=float(r.objective), T=float(r.T), N=int(r.N), iterations=int(r.iterations),
        optimality=r.optimality, method=r.method, solver=r.solver,
        verified=bool(v is not None and v.passed),
        **{k: float(getattr(v, k)) if v is not None else math.nan
           for k in ("max_dynamics_defect", "max_constraint_violation", "max_flow_defect", "open_loop_drift")},
        local_optima=len(r.local_optima),
        t=r.t.tolist(), x=r.x.tolist(), u=r.u.tolist())
    return row


def _dump(row: Mapping[str, Any]) -> str:
    """A row as JSON; NaN and ±inf are kept (as JSON's non-standard literals, read back exactly)."""
    return json.dumps(row, sort_keys=True)


def _check_folder(out: Path, spec: Mapping[str, Any]) -> None:
    """The output folder must be new, empty, or this sweep's own (same ``spec``)."""
    if out.exists() and not out.is_dir():
        raise InvalidParameterError("--out", str(out), "must be a folder, not a file")
    if not out.exists():
        parent = out.parent if str(out.parent) else Path(".")
        if not parent.is_dir():
            raise InvalidParameterError("--out", str(out), f"its folder {str(parent)!r} does not exist")
        return
    spec_path = out / SPEC_FILE
    if spec_path.exists():
        try:
            old = json.loads(spec_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            old = None
        if old != jsonable(dict(spec)):
            raise InvalidParameterError("--out", str(out), "holds a different sweep (its sweep.json differs): "
                                        "choose another folder, or delete this one to start over")
    elif any(out.iterdir()):
        raise InvalidParameterError("--out", str(out), "is a folder with other files in it (not a sweep's)")
    if not os.access(out, os.W_OK):
        raise InvalidParameterError("--out", str(out), "is not writable")


def _saved_rows(out: Path) -> dict[str, dict[str, Any]]:
    """The rows saved in ``out`` (pieces of an unfinished run and a finished results.parquet)."""
    rows: dict[str, dict[str, Any]] = {}
    if (out / "results.parquet").exists():
        for r in read_rows(out / "results.parquet"):
            rows[r["key"]] = {"row": r, "timing": None}
    pieces = out / ROWS_DIR
    if pieces.is_dir():
        for path in sorted(pieces.glob("*.json")):
            piece = _read_piece(path)
            rows[piece["row"]["key"]] = piece
    return rows


def _read_piece(path: Path) -> dict[str, Any]:
    """One saved row ({"row": {"key": …, …}, "timing": …}). A file that is not one — unreadable,
    not JSON, or JSON of another layout (``{}``, ``[]``, ``null``) — raises OSError naming it, as a
    truncated results.parquet does: a sweep never resumes on pieces it cannot trust."""
    why = None
    try:
        piece = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        piece, why = None, f"not readable JSON ({type(exc).__name__})"
    if why is None and not (isinstance(piece, dict) and isinstance(piece.get("row"), dict)
                            and isinstance(piece["row"].get("key"), str) and "timing" in piece):
        why = "not a saved row of this sweep"
    if why is not None:
        raise OSError(f"{path} is {why}; solve the sweep again with --restart (or move it away)")
    return piece


def read_rows(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a ``results.parquet`` as dicts (needs pyarrow). A file that is no Parquet (a
    truncated one) raises OSError naming its path: it is never overwritten."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return list(pq.read_table(path).to_pylist())
    except (pa.ArrowInvalid, pa.ArrowIOError) as exc:
        raise OSError(f"{path} is not a readable Parquet file ({exc}); solve the sweep again with --restart "
                      "(or move it away)") from None


def run_sweep(points: Sequence[SweepPoint], out: str | os.PathLike[str], *, spec: Mapping[str, Any] | None = None,
              executor: Any = None, jobs: int | None = None, solve_options: Mapping[str, Any] | None = None,
              progress: bool | None = False, figure: Callable[[list[dict[str, Any]], Path], Path | None] | None = None,
              restart: bool = False) -> SweepOutcome:
    """Solve every point not already saved in ``out``, save each row as it finishes, then write
    ``results.parquet`` and ``timings.parquet`` (see the module docstring) and, if ``figure`` is
    given, ``figure(rows, out)``. ``spec`` names the sweep (kept in ``sweep.json``; a folder of
    another sweep is refused). ``progress``: a progress bar on stderr (tqdm; None: when stderr is
    a terminal outside CI). ``restart``: this sweep's saved rows and files are discarded first (only
    in its own folder) and every point is solved again — the way past a truncated ``results.parquet``."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise MissingDependencyError("a sweep", "pyarrow", "sweep") from None
    if not points:
        raise InvalidParameterError("points", 0, "a sweep needs at least one point")
    t0 = time.perf_counter()
    out = Path(out)
    options = dict(solve_options or {})
    spec = dict(spec or {}) | {"solve_options": jsonable(options)}
    _check_folder(out, spec)
    if restart and out.is_dir():  # (the folder is this sweep's own or empty: _check_folder)
        for name in ("results.parquet", "timings.parquet", "summary.png"):
            (out / name).unlink(missing_ok=True)
        shutil.rmtree(out / ROWS_DIR, ignore_errors=True)
    keys = [_key(p.problem, options) for p in points]
    if len(set(keys)) != len(keys):
        raise InvalidParameterError("--vary", "duplicate values", "two points of the sweep are the same problem")
    (out / ROWS_DIR).mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / SPEC_FILE, json.dumps(jsonable(spec), indent=1, sort_keys=True) + "\n")
    saved = _saved_rows(out)
    todo = [i for i, k in enumerate(keys) if k not in saved]
    opts = tuple(sorted(options.items()))
    bar = progress_bar(len(points), "sweep", "row", initial=len(points) - len(todo), enabled=progress)

    def save(i: int, result: Result, wall: float) -> None:
        row = _row(i, points[i], keys[i], result)
        piece = {"row": row, "timing": {"row": i, "key": keys[i], "solve_time_s": float(result.solve_time_s),
                                        "wall_s": wall}}
        atomic_write_text(out / ROWS_DIR / f"{keys[i]}.json", _dump(piece))
        saved[keys[i]] = json.loads(_dump(piece))  # every row goes through the same JSON round trip
        bar.update(1)

    from ..solve import solve_convex_many

    try:
        convex, rest = _convex_batches([points[i].problem for i in todo], options)
        for start in range(0, len(convex), CONVEX_CHUNK):  # in this process, saved chunk by chunk
            chunk = [todo[k] for k in convex[start:start + CONVEX_CHUNK]]
            t1 = time.perf_counter()
            results = solve_convex_many([points[i].problem for i in chunk], **_convex_options(options))
            wall = (time.perf_counter() - t1) / len(chunk)
            for i, result in zip(chunk, results):
                save(i, result, wall)
        tasks = [_SolveTask(points[todo[k]].problem, opts) for k in rest]
        for j, (result, wall) in completed(_solve_one, tasks, executor, jobs):
            save(todo[rest[j]], result, wall)
    finally:
        bar.close()
    rows = []
    for i, k in enumerate(keys):
        r = dict(saved[k]["row"])
        r["row"] = i
        rows.append(r)
    timings = [dict(saved[k]["timing"]) | {"row": i} for i, k in enumerate(keys) if saved[k]["timing"] is not None]
    varied = [f"vary_{name}" for name in (points[0].params if points else {})]
    files = [_write_parquet(rows, out / "results.parquet", first=["row", *varied, *_LEADING])]
    if timings or not (out / "timings.parquet").exists():
        files.append(_write_parquet(_merge_timings(out, timings, keys), out / "timings.parquet"))
    if figure is not None:
        fig_path = figure(rows, out)
        if fig_path is not None:
            files.append(fig_path)
    shutil.rmtree(out / ROWS_DIR, ignore_errors=True)  # every row is in results.parquet now
    return SweepOutcome(out, rows, solved=len(todo), reused=len(points) - len(todo),
                        seconds=time.perf_counter() - t0, files=tuple(files))


def _merge_timings(out: Path, new: list[dict[str, Any]], keys: Sequence[str]) -> list[dict[str, Any]]:
    """Timings of this run's rows and, for rows solved by an earlier run, the earlier timings."""
    old: dict[str, dict[str, Any]] = {}
    if (out / "timings.parquet").exists():
        old = {r["key"]: r for r in read_rows(out / "timings.parquet")}
    mine = {r["key"]: r for r in new}
    merged = []
    for i, k in enumerate(keys):
        r = mine.get(k) or old.get(k)
        if r is not None:
            merged.append(dict(r) | {"row": i})
    return merged


#: the columns of results.parquet after the row number and the varied parameters, in a reader's
#: order (the trajectories t, x, u last)
_LEADING = ("status", "objective", "T", "N", "iterations", "optimality", "verified", "max_dynamics_defect",
            "max_constraint_violation", "max_flow_defect", "open_loop_drift", "local_optima", "method", "solver",
            "message", "key", "problem")


def _write_parquet(rows: Iterable[Mapping[str, Any]], path: Path, first: Sequence[str] = ()) -> Path:
    """``rows`` as a Parquet file; the columns named in ``first`` lead in that order, the rest follow
    in their own (the rows' JSON lines keep their keys sorted)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = list(rows)
    names = list(rows[0]) if rows else []
    lead = [c for c in first if c in names]
    order = lead + [c for c in names if c not in lead and c not in ("t", "x", "u")] + [
        c for c in ("t", "x", "u") if c in names and c not in lead]
    table = pa.Table.from_pylist([{c: r.get(c) for c in order} for r in rows])

    def write(tmp: str) -> None:
        pq.write_table(table, tmp)

    return atomic_write(path, write, suffix=".parquet")
