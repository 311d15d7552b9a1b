"""The commands of ``scp-arm`` (``scp-arm docs problem`` states the problems).

Exit status: 0 optimal, 1 infeasible (reason on stderr), 2 bad input (one line,
no traceback), 3 solver failure, 130 interrupted (Ctrl-C), 141 stdout closed by its reader,
143 terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..errors import AccuracyWarning, InvalidParameterError, MissingDependencyError
from ..problem.definition import ControlMode
from ..results.result import Branch, LocalOptimum, Status
from .exits import EXIT_CODES, EXIT_OK, EXIT_SOLVER
from .inputs import build_problem, check_counts, check_distinct, check_output, dask_client, read_guess, sweep_points
from .parser import PARETO_DEFAULT_LIMITS, BenchRows


def progress_or_log() -> tuple[bool, Any]:
    """(a progress bar?, a line logger or None): the bar on a terminal outside CI, lines otherwise."""
    from ..progress import interactive

    bar = interactive()
    return bar, (None if bar else (lambda line: print(line, file=sys.stderr)))




def _branch_line(b: Branch) -> str:
    obj = "—" if b.objective is None else f"{b.objective:.10g}"
    return (f"  branch start {b.start_branch:>8} → goal {b.goal_branch:>8}: {b.status.value}, J = {obj}, "
            f"{b.start_count} starts ({b.solved_count} solved by SCP), {b.reason or b.path_class}")


def _optimum_line(k: int, o: LocalOptimum, free_time: bool) -> str:
    what = "T" if free_time else "J"
    # an optimum the search explored but did not resolve: its value is of the looser grid's accuracy
    value = f"{what} = {o.objective:.10g}" if o.resolved else f"{what} ≈ {o.objective:.5g} (not resolved)"
    return (f"  local optimum {k}: {value}, {o.path_class}, "
            f"reached by {len(o.starts)} local solve{'s' if len(o.starts) != 1 else ''}")


def solve_command(args: argparse.Namespace) -> int:
    from ..scp import SCPSettings
    from ..solve import solve

    problem = build_problem(args)
    check_output("--json", args.json, figure=False)
    check_output("--plot", args.plot, figure=True)
    check_output("--convergence-plot", args.convergence_plot, figure=True)
    check_distinct({"--json": args.json, "--plot": args.plot, "--convergence-plot": args.convergence_plot})
    check_counts(args)
    guess = read_guess(args.guess, problem) if args.guess else None
    if args.single_start and args.starts not in (None, 1):
        raise InvalidParameterError("--single-start", f"with --starts {args.starts}", "is --starts 1: give one of "
                                    "the two")
    if args.convergence_plot and not problem.nonconvex_parts():
        raise InvalidParameterError("--convergence-plot", args.convergence_plot, "applies to problems solved by SCP; "
                                    "this one is one convex QP (no iterations to plot)")
    starts = 1 if args.single_start else args.starts
    search_st = None
    if starts != 1 and guess is None:  # (one local solve loads no search module)
        from ..search.settings import SearchSettings

        search_st = SearchSettings(progress=None if not args.verbose else False)
    with warnings.catch_warnings(record=True) as caught:  # said once, after the summary line
        warnings.simplefilter("always", AccuracyWarning)
        result = solve(problem, starts=starts, jobs=args.jobs,
                       relaxation_first=not args.no_shortcut,
                       solver=args.solver, verify_continuous=not args.no_continuous_check, guess=guess,
                       scp_settings=SCPSettings(verbose=args.verbose, work_limits=not args.force),
                       log=lambda line: print(line, file=sys.stderr),
                       search_settings=search_st)
    caught = [w for w in caught if issubclass(w.category, AccuracyWarning)]
    out = sys.stderr if args.json == "-" else sys.stdout
    print(result.summary(), file=out)
    for w in caught:
        print(f"scp-arm: warning: {w.message}", file=sys.stderr)
    if result.status is not Status.OPTIMAL:
        print(f"scp-arm: {result.status.value}: {result.message}", file=sys.stderr)
    if args.json == "-":
        sys.stdout.write(result.to_json() + "\n")
    elif args.json:
        from .._io import atomic_write_text

        atomic_write_text(args.json, result.to_json() + "\n")
    for b in result.branches:
        print(_branch_line(b), file=out)
    for k, o in enumerate(result.local_optima[:5], 1):
        print(_optimum_line(k, o, result.problem.free_time), file=out)
    if len(result.local_optima) > 5:
        print(f"  ... {len(result.local_optima) - 5} more distinct local optima in the JSON", file=out)
    if args.plot and result.status is Status.OPTIMAL:
        from ..outputs.plotting import plot_trajectory, save_figure

        save_figure(plot_trajectory(result, problem), args.plot)
    if args.convergence_plot and result.history:
        from ..outputs.plotting import plot_convergence, save_figure

        save_figure(plot_convergence(result), args.convergence_plot)
    elif args.convergence_plot:
        print(f"scp-arm: note: no SCP iterations ({result.method or result.solver}): --convergence-plot "
              f"{args.convergence_plot} not written", file=sys.stderr)
    return EXIT_CODES[result.status]


def bench_command(args: argparse.Namespace) -> int:
    if (args.N is not None and any(n < 2 for n in args.N)) or args.reps < 1:
        raise InvalidParameterError("--N/--reps", (args.N, args.reps), "N >= 2 and reps >= 1")
    try:
        import casadi  # noqa: F401
    except ImportError:
        raise MissingDependencyError("scp-arm bench", "CasADi", "bench") from None
    from ..outputs.bench import run_bench, table, write
    bar, log = progress_or_log()
    presets = tuple(args.presets) if args.presets else tuple(BenchRows())
    rows = run_bench(tuple(args.N) if args.N else None, args.reps, presets, progress=bar, log=log)
    for path in write(rows, args.out):  # the files first: the table may go to a closed pipe
        print(f"wrote {path}", file=sys.stderr)
    print(table(rows))
    return EXIT_OK


def sweep_command(args: argparse.Namespace) -> int:
    from ..outputs.sweep import run_sweep
    from ..solve import check_solver

    check_counts(args)
    points, spec = sweep_points(args)
    for point in points:
        check_solver(point.problem, args.solver)
    names = list(points[0].params)
    client = dask_client(args.scheduler) if args.scheduler else None

    def figure(rows: list[dict[str, Any]], out: Path) -> Path:
        from ..outputs.plotting import plot_sweep, save_figure

        return save_figure(plot_sweep(rows, names), out / "summary.png")

    try:
        outcome = run_sweep(points, args.out, spec=spec, executor=client, jobs=args.jobs,
                            solve_options={"starts": args.starts, "solver": args.solver,
                                           "verify_continuous": not args.no_continuous_check},
                            progress=None if not args.no_progress else False, figure=figure, restart=args.restart)
    finally:
        if client is not None:
            client.close()
    counts: dict[str, int] = {}
    for r in outcome.rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    tally = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    print(f"sweep: {len(outcome.rows)} rows ({outcome.solved} solved now, {outcome.reused} found saved): {tally}; "
          f"{outcome.seconds:.1f} s")
    for path in outcome.files:
        print(f"wrote {path}", file=sys.stderr)
    return EXIT_OK


def pareto_command(args: argparse.Namespace) -> int:
    from .._io import atomic_write_text
    from ..outputs.pareto import pareto_front
    from ..outputs.plotting import plot_pareto, save_figure

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InvalidParameterError("--out", args.out, "must be a folder, not a file")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise InvalidParameterError("--out", args.out, f"its folder {str(parent)!r} does not exist")
    check_counts(args)
    problem = build_problem(args)
    c = problem.constraints
    if c.amax is None and c.tau_max is None and c.vmax is None:  # a front needs a limit: the documented one
        accel = problem.control is ControlMode.ACCEL
        flag, value = ("--amax" if accel else "--tau-max"), PARETO_DEFAULT_LIMITS[problem.control.value]
        problem = problem.replace(constraints=replace(c, amax=(value, value)) if accel
                                  else replace(c, tau_max=(value, value)))
        print(f"pareto: no limit given: {flag} {value:g} (the default; give {flag} for another)", file=sys.stderr)
    bar, _ = progress_or_log()
    front = pareto_front(problem, points=args.points, T_max=args.T_max, starts=args.starts, jobs=args.jobs,
                         progress=bar)
    cert = ("certified globally minimal" if front.t_min_certified
            else "the best found, not certified")
    head = (f"# Time–energy front: {front.problem.name}\n\nMinimum time T* = {front.t_min:.10g} s ({cert}). "
            f"J is the mean squared control over the move, (1/N) Σ_k ‖u_k‖².\n\n")
    csv = ["T_s,objective,status,optimality,iterations,verified"]
    csv += [f"{p.T!r},{p.objective!r},{p.status.value},\"{p.optimality}\",{p.iterations},{p.verified}"
            for p in front.points]
    out.mkdir(exist_ok=True)
    files = [atomic_write_text(out / "pareto.md", head + front.table() + "\n"),
             atomic_write_text(out / "pareto.csv", "\n".join(csv) + "\n"),
             save_figure(plot_pareto(front), out / "pareto.png")]
    print(f"pareto: T* = {front.t_min:.10g} s ({cert}); {len(front.points)} points")
    print(front.table())
    for path in files:
        print(f"wrote {path}", file=sys.stderr)
    return EXIT_OK


def report_command(args: argparse.Namespace) -> int:
    from ..outputs.report import build_report

    bar, log = progress_or_log()
    summary = build_report(args.out, N=args.N, gif=not args.no_gif, progress=bar, log=log)
    print(f"report written to {summary.out} ({len(summary.files)} files, {summary.seconds:.1f} s)")
    return EXIT_OK


def track_command(args: argparse.Namespace) -> int:
    """``scp-arm track``: the result's motion open loop and closed loop, in the named cases and the
    random trials; exit 0 when every closed-loop run arrives within --tol, 3 otherwise."""
    import json

    from ..outputs.following import given_cases, random_cases, run_cases, table
    from ..results.json_io import load

    check_output("--json", args.json, figure=False)
    check_output("--plot", args.plot, figure=True)
    check_distinct({"--json": args.json, "--plot": args.plot})
    check_counts(args)
    masses = mass_errors(args.mass_error)
    for flag, value in (("--x0-error", args.x0_error), ("--torque-noise", args.torque_noise), ("--tol", args.tol)):
        if not (math.isfinite(value) and value >= 0.0) or (flag == "--tol" and value == 0.0):
            raise InvalidParameterError(flag, value, "must be a finite number " +
                                        ("> 0" if flag == "--tol" else ">= 0"))
    if args.trials < 0:
        raise InvalidParameterError("--trials", args.trials, "must be an integer >= 0")
    if not Path(args.result).is_file():
        raise InvalidParameterError("RESULT.json", args.result, "is not a file: give a result JSON of scp-arm solve")
    result = load(args.result)
    controller = result.tracking(Q=args.Q, R=args.R)
    cases = given_cases(masses, args.x0_error, args.torque_noise, args.seed)
    cases += random_cases(args.trials, masses, args.x0_error, args.torque_noise, args.seed)
    outcomes = run_cases(result, controller, cases, jobs=args.jobs)
    arrived = all(o.closed_loop.arrived(args.tol) for o in outcomes)
    out = sys.stderr if args.json == "-" else sys.stdout
    within = sum(o.closed_loop.arrived(args.tol) for o in outcomes)
    print(f"track: {result.name}, N = {result.N}, J = {result.objective:.10g}: the closed loop ends within "
          f"{args.tol:g} of the goal state in {within} of {len(outcomes)} runs"
          f"{'' if arrived else ' (exit 3)'}", file=out)
    print(table(outcomes, result.objective), file=out)
    if args.json:
        text = json.dumps(_track_json(args, result, controller, outcomes, arrived), indent=2, allow_nan=False)
        if args.json == "-":
            sys.stdout.write(text + "\n")
        else:
            from .._io import atomic_write_text

            atomic_write_text(args.json, text + "\n")
    if args.plot:
        from ..outputs.plotting import plot_tracking, save_figure

        shown = outcomes[1] if len(outcomes) > 1 and not outcomes[1].case.random else outcomes[0]
        title = (f"{result.name}, {shown.case.name}:\nfinal error open loop {shown.open_loop.final_error:.2g}, "
                 f"closed loop {shown.closed_loop.final_error:.2g} [rad, rad/s]")
        save_figure(plot_tracking(result, shown.open_loop, shown.closed_loop, title=title), args.plot)
    return EXIT_OK if arrived else EXIT_SOLVER


def export_command(args: argparse.Namespace) -> int:
    """``scp-arm export``: the result's motion at ``--rate`` in ``--format``, written atomically (nothing
    half-written); a result that is not a verified optimum is refused (exit 2)."""
    from ..results.export import export_trajectory
    from ..results.json_io import load

    check_output("--out", args.out, figure=False)
    if not Path(args.result).is_file():
        raise InvalidParameterError("RESULT.json", args.result, "is not a file: give a result JSON of scp-arm solve")
    stream = export_trajectory(load(args.result), args.rate, gains=args.gains)
    text = stream.text(args.format)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        from .._io import atomic_write_text

        atomic_write_text(args.out, text)
        print(f"{len(stream.t)} rows ({stream.rate_hz:g} Hz and every node, 0 to {stream.T:.6g} s"
              f"{', with gains' if stream.K is not None else ''}) written to {args.out}")
    return EXIT_OK


def mass_errors(items: list[str]) -> dict[str, float]:
    """--mass-error NAME=E, each once, NAME m1 or m2, E a number > -1."""
    from ..outputs.following import MASSES

    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in MASSES:
            raise InvalidParameterError("--mass-error", item, f"takes NAME=E with NAME one of {', '.join(MASSES)}")
        if name in out:
            raise InvalidParameterError("--mass-error", name, "is given twice")
        try:
            e = float(value)
        except ValueError:
            raise InvalidParameterError("--mass-error", item, "takes a number after =") from None
        if not (math.isfinite(e) and -1.0 < e < 10.0):
            raise InvalidParameterError("--mass-error", item, "must be a relative error in (-1, 10)")
        out[name] = e
    return out


def _track_json(args: argparse.Namespace, result: Any, controller: Any, outcomes: list[Any],
                arrived: bool) -> dict[str, Any]:
    from ..results.result import jsonable

    def run(s: Any) -> dict[str, Any]:
        return {"final_error": s.final_error, "final_angle_error": s.final_angle_error,
                "max_deviation": s.max_deviation, "objective": s.objective,
                "violations": s.violations, "saturated": s.saturated, "x": s.x, "u": s.u}

    return jsonable({
        "result": args.result, "problem": result.name, "N": result.N, "objective": result.objective,
        "tol": args.tol, "arrived": arrived, "Q": controller.Q, "R": controller.R, "Qf": controller.Qf,
        "cases": [{"name": o.case.name, "mass_error": dict(o.case.mass_error), "x0_error": o.case.x0_error,
                   "torque_noise": o.case.torque_noise, "seed": o.case.seed, "random": o.case.random,
                   "open_loop": run(o.open_loop), "closed_loop": run(o.closed_loop)} for o in outcomes]})


def docs_command(args: argparse.Namespace) -> int:
    """``scp-arm docs [TOPIC]``: the package's own document on stdout."""
    from importlib.resources import files

    sys.stdout.write(files("scp_arm").joinpath("docs").joinpath(f"{args.topic}.md").read_text(encoding="utf-8"))
    return EXIT_OK
