"""The ``scp-arm`` command line (``docs/problem.md`` states the problems).

Exit status: 0 optimal, 1 infeasible (reason on stderr), 2 bad input (one line,
no traceback), 3 solver failure, 130 interrupted (Ctrl-C), 141 stdout closed by its reader,
143 terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from collections.abc import Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from .errors import InvalidParameterError, ScpArmError
from .model import Arm
from .presets import PRESETS, preset
from .problem import ControlMode, JointBC, Objective, PoseBC, Problem
from .result import Branch, LocalOptimum, Status

EXIT_OK, EXIT_INFEASIBLE, EXIT_BAD_INPUT, EXIT_SOLVER = 0, 1, 2, 3
EXIT_IO = 4  # could not read or write a file (disk full, a closed or unwritable stream, a corrupt file)
#: a --guess file larger than this is no result of ours
GUESS_MAX_BYTES = 256 * 2**20
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT)
EXIT_TERMINATED = 143  # SIGTERM (128 + 15)
EXIT_BROKEN_PIPE = 141  # stdout closed by its reader (128 + SIGPIPE)


class Terminated(BaseException):
    """Raised in the main process on SIGTERM, so that cleanup runs as for Ctrl-C."""


def _on_sigterm(_signum: int, _frame: object) -> None:
    raise Terminated
_EXIT = {Status.OPTIMAL: EXIT_OK, Status.INFEASIBLE: EXIT_INFEASIBLE,
         Status.MAX_ITERATIONS: EXIT_SOLVER, Status.SOLVER_ERROR: EXIT_SOLVER}


#: what a negative number looks like (argparse's own test misses -1e5, -inf and -nan, and then
#: takes them for options: "expected one argument")
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*([eE][-+]?\d+)?|\.\d+([eE][-+]?\d+)?|inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit status 2; negative numbers are values."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _margin(text: str) -> float | None:
    if text.lower() in ("none", "off"):
        return None
    return float(text)


def _add_problem_args(s: argparse.ArgumentParser) -> None:
    """The flags that define a problem (the preset's fields they override)."""
    g = s.add_argument_group("grid and boundary conditions")
    g.add_argument("--N", type=int, help="number of intervals (>= 2)")
    g.add_argument("--T", type=float, help="horizon [s] (> 0); initial guess for --objective time")
    g.add_argument("--theta0", type=float, nargs=2, metavar=("TH1", "TH2"), help="start angles [rad]")
    g.add_argument("--thetaf", type=float, nargs=2, metavar=("TH1", "TH2"), help="goal angles [rad]")
    g.add_argument("--pose0", type=float, nargs="+", metavar="V", help="start pose x y [yaw] [m, m, rad]")
    g.add_argument("--posef", type=float, nargs="+", metavar="V", help="goal pose x y [yaw] [m, m, rad]")
    g = s.add_argument_group("problem structure")
    g.add_argument("--control", choices=[m.value for m in ControlMode])
    g.add_argument("--objective", choices=[m.value for m in Objective])
    g.add_argument("--substeps", type=int, help="RK4 steps per interval for torque dynamics (>= 1)")
    g = s.add_argument_group("constraints")
    g.add_argument("--amax", type=float, nargs="+", metavar="A", help="|θ̈_i| <= A [rad/s²] (1 or 2 values)")
    g.add_argument("--tau-max", type=float, nargs="+", metavar="TAU", help="|τ_i| <= TAU [N·m] (1 or 2 values)")
    g.add_argument("--vmax", type=float, nargs="+", metavar="V", help="|θ̇_i| <= V [rad/s] (1 or 2 values)")
    grp = g.add_mutually_exclusive_group()
    grp.add_argument("--ground", dest="ground", action="store_true", default=None,
                     help="elbow and end effector at y >= ground margin")
    grp.add_argument("--no-ground", dest="ground", action="store_false", help="drop the ground constraints")
    g.add_argument("--ground-margin", type=float, help="ground margin [m] (>= 0)")
    g.add_argument("--theta2-margin", type=_margin, default=argparse.SUPPRESS,
                   help="self-collision margin [rad]: -π+m <= θ2 <= π-m; 'none' drops it")
    g = s.add_argument_group("arm parameters")
    for name, unit in (("m1", "kg"), ("m2", "kg"), ("l1", "m"), ("l2", "m"), ("g", "m/s²")):
        g.add_argument(f"--{name}", type=float, help=f"[{unit}]")


def _add_solver_arg(g: Any) -> None:
    g.add_argument("--solver", choices=["clarabel", "osqp"], default="clarabel",
                   help="solver of the convex QP (acceleration control, energy; refused for SCP problems)")


def _progress_or_log() -> tuple[bool, Any]:
    """(a progress bar?, a line logger or None): the bar on a terminal outside CI, lines otherwise."""
    from .progress import interactive

    bar = interactive()
    return bar, (None if bar else (lambda line: print(line, file=sys.stderr)))


class _BenchRows:
    """The bench's row names for ``--presets``, read from :mod:`scp_arm.bench` only when argparse
    checks or lists them (the bench module is not loaded by the other commands)."""

    def _rows(self) -> list[str]:
        from .bench import ROWS

        return list(ROWS)

    def __contains__(self, name: object) -> bool:
        return name in self._rows()

    def __iter__(self) -> Iterator[str]:
        return iter(self._rows())


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="scp-arm", description="Optimal control of a planar 2R arm by convex optimisation "
                "(the problems: docs/problem.md).")
    p.add_argument("--version", action="version", version=f"scp-arm {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("solve", help="solve one problem (a preset of docs/problem.md; flags override it)")
    s.add_argument("problem", choices=sorted(PRESETS), help="the preset to start from")
    _add_problem_args(s)
    g = s.add_argument_group("solver and output")
    _add_solver_arg(g)
    g.add_argument("--json", metavar="FILE", help="write the result as JSON ('-' for stdout)")
    g.add_argument("--plot", metavar="FILE", help="write θ, θ̇ and the control against t (PNG, PDF, SVG)")
    g.add_argument("--convergence-plot", metavar="FILE", help="write the SCP convergence history (SCP problems)")
    g.add_argument("--verbose", action="store_true", help="one line per SCP iteration on stderr")
    g.add_argument("--starts", type=int, metavar="K",
                   help="initial guesses per nonconvex joint problem (default: the global search over every "
                        "path class; 1: one local solve from the straight-line guess)")
    g.add_argument("--jobs", type=int, metavar="J", help="worker processes for the starts (default: all cores)")
    g.add_argument("--single-start", action="store_true", help="the same as --starts 1")
    g.add_argument("--no-shortcut", action="store_true",
                   help="time-optimal: run SCP even when the relaxation's optimum is feasible")
    g.add_argument("--no-continuous-check", action="store_true",
                   help="skip the continuous-time part of the verification")
    g.add_argument("--flow-tol", type=_flow_tol, metavar="TOL|none", default=_NOT_GIVEN,
                   help="torque control: integrate each interval by the RK4 substeps its error estimate asks for, "
                        "so that the exact flow from each node lands within TOL of the next (default 1e-6); "
                        "'none': the raw grid of --substeps RK4 steps per interval")
    g.add_argument("--guess", metavar="RESULT.json",
                   help="start one local solve from a previous result's trajectory (its --json output)")
    rp = sub.add_parser("report", help="regenerate the report folder: every figure, table and number")
    rp.add_argument("--out", default="report", help="output folder (replaced atomically at the end)")
    rp.add_argument("--N", type=int, default=100, help="intervals of the presets (>= 2)")
    rp.add_argument("--no-gif", action="store_true", help="skip the animations")
    sw = sub.add_parser("sweep", help="solve the cartesian product of varied parameters into DIR/results.parquet "
                        "(resumable)")
    sw.add_argument("problem", choices=sorted(PRESETS), help="the preset to start from")
    _add_problem_args(sw)
    g = sw.add_argument_group("sweep")
    g.add_argument("--vary", action="append", required=True, metavar="NAME=V1,V2,...",
                   help="a problem flag (without --) and its values, comma-separated; a value of several numbers "
                        "joins them with ':' (theta0=0.1:0.5,0.2:0.6); ground=yes,no. Repeat for a product")
    grp = g.add_mutually_exclusive_group()
    grp.add_argument("--jobs", type=int, metavar="J", help="local worker processes (default: all cores)")
    grp.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask.distributed scheduler, "
                     "e.g. tcp://127.0.0.1:8786")
    g.add_argument("--starts", type=int, metavar="K", help="starts per problem, as for solve (default: the search)")
    _add_solver_arg(g)
    g.add_argument("--no-continuous-check", action="store_true",
                   help="skip the continuous-time part of the verification")
    g.add_argument("--no-progress", action="store_true",
                   help="no progress bar (shown only when stderr is a terminal, outside CI)")
    g.add_argument("--out", required=True, metavar="DIR", help="output folder (new, empty, or this sweep's own)")
    pf = sub.add_parser("pareto", help="the time-energy front: minimum energy against T from the minimum time")
    pf.add_argument("problem", choices=["accel", "torque"], help="the energy preset to start from")
    _add_problem_args(pf)
    g = pf.add_argument_group("front")
    g.add_argument("--points", type=int, default=10, metavar="K", help="horizons on the front (>= 1)")
    g.add_argument("--T-max", dest="T_max", type=float, metavar="S",
                   help="largest horizon [s] (default: the preset's T, or 3 T* when T <= T*)")
    g.add_argument("--starts", type=int, default=1, metavar="K",
                   help="torque: starts per point (default 1: continuation from the previous point)")
    g.add_argument("--jobs", type=int, metavar="J", help="worker processes for the starts")
    g.add_argument("--out", default="pareto", metavar="DIR", help="folder for pareto.md, pareto.csv, pareto.png")
    bp = sub.add_parser("bench", help="time our solves against CasADi peers (IPOPT, SQP + qrqp, FATROP) on the same "
                                      "transcription")
    bp.add_argument("--N", type=int, nargs="+", default=None,
                    help="grid sizes (default: 50 100 200 400 800; the torque-search row 60 100)")
    bp.add_argument("--reps", type=int, default=5, help="repetitions after a warm-up (median)")
    bp.add_argument("--presets", nargs="+", default=None, choices=_BenchRows(), metavar="ROW",
                    help="rows: the four presets against IPOPT, torque-sqp and torque-fatrop (one local "
                         "solve against SQP + qrqp and FATROP), torque-search (our search against IPOPT x40), "
                         "time-scp (SCP without the relaxation shortcut), ee-pose-1 (one guess per IK branch; "
                         "-serial: one branch after the other)")
    bp.add_argument("--out", default="report", help="folder for bench.md and bench_scaling.png")
    return p


class _NotGiven:
    def __repr__(self) -> str:
        return "the problem's own"


_NOT_GIVEN = _NotGiven()


def _flow_tol(text: str) -> float | None:
    """--flow-tol: a number, or 'none' for the raw grid."""
    if text.strip().lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or 'none'") from None


def build_problem(args: argparse.Namespace) -> Problem:
    """The problem named by the CLI flags: the preset with overrides. Contradictory flags (a joint
    and a pose goal for the same end, a ground margin without the ground) are refused."""
    for joint, pose in (("theta0", "pose0"), ("thetaf", "posef")):
        if getattr(args, joint) is not None and getattr(args, pose) is not None:
            raise _bad(f"--{joint}/--{pose}", (getattr(args, joint), getattr(args, pose)),
                       "give one of the two: the same end cannot be both a joint state and a pose")
    arm_kw = {k: getattr(args, k) for k in ("m1", "m2", "l1", "l2", "g") if getattr(args, k) is not None}
    base = preset(args.problem, Arm(**arm_kw))
    changes: dict[str, Any] = {}
    for key in ("N", "T", "substeps"):
        if getattr(args, key) is not None:
            changes[key] = getattr(args, key)
    if getattr(args, "flow_tol", _NOT_GIVEN) is not _NOT_GIVEN:
        changes["flow_tol"] = args.flow_tol
    if args.control is not None:
        changes["control"] = ControlMode(args.control)
    if args.objective is not None:
        changes["objective"] = Objective(args.objective)
    if args.theta0 is not None:
        changes["start"] = JointBC(tuple(args.theta0), label="theta0")
    if args.thetaf is not None:
        changes["goal"] = JointBC(tuple(args.thetaf), label="thetaf")
    for flag, key in (("pose0", "start"), ("posef", "goal")):
        vals = getattr(args, flag)
        if vals is not None:
            if len(vals) not in (2, 3):
                raise _bad(f"--{flag}", vals, "takes x y [yaw]: 2 or 3 numbers")
            changes[key] = PoseBC(vals[0], vals[1], vals[2] if len(vals) == 3 else None, label=flag)
    cons = base.constraints
    control = changes.get("control", base.control)
    objective = changes.get("objective", base.objective)
    ckw: dict[str, Any] = {}
    if control is ControlMode.TORQUE and objective is Objective.TIME and base.control is ControlMode.ACCEL:
        ckw["amax"] = None  # the time preset under torque control needs --tau-max instead
    for flag in ("amax", "tau_max", "vmax"):
        vals = getattr(args, flag)
        if vals is not None:
            if len(vals) not in (1, 2):
                raise _bad(f"--{flag.replace('_', '-')}", vals, "takes one value or two (one per joint)")
            ckw[flag] = tuple(vals) if len(vals) == 2 else (vals[0], vals[0])
    if args.ground is not None:
        ckw["ground"] = args.ground
    if args.ground_margin is not None:
        ckw["ground_margin"] = args.ground_margin
    if hasattr(args, "theta2_margin"):
        ckw["theta2_margin"] = args.theta2_margin
    if ckw:
        changes["constraints"] = replace(cons, **ckw)
    problem = base.replace(**changes) if changes else base
    if args.ground_margin is not None and not problem.constraints.ground:
        raise _bad("--ground-margin", args.ground_margin, "needs the ground constraints (--ground): without "
                   "them the margin has no effect")
    return problem


def _check_counts(args: argparse.Namespace) -> None:
    """--starts and --jobs, where given, are integers >= 1."""
    for flag in ("starts", "jobs"):
        if getattr(args, flag, None) is not None and getattr(args, flag) < 1:
            raise InvalidParameterError(f"--{flag}", getattr(args, flag), "must be an integer >= 1")


def _bad(name: str, value: Any, allowed: str) -> ScpArmError:
    return InvalidParameterError(name, value, allowed)


#: the figure formats --plot and --convergence-plot write
FIGURE_FORMATS = ("png", "pdf", "svg", "eps", "ps", "jpg", "jpeg")


def check_distinct(paths: dict[str, str | None]) -> None:
    """Every file a command writes is another file (also through links); exit 2 otherwise."""
    seen: dict[str, str] = {}
    for flag, value in paths.items():
        if value is None or value == "-":
            continue
        real = os.path.realpath(value)
        if real in seen:
            raise InvalidParameterError(flag, value,
                                        f"is the file {seen[real]} writes too: give each output its own path")
        seen[real] = flag


def check_output(flag: str, value: str | None, figure: bool) -> None:
    """Refuse an output path before any work: a folder, a missing or unwritable parent folder, or
    (figures) an unknown format. ``-`` (stdout) is accepted for --json."""
    if value is None or (value == "-" and not figure):
        return
    path = Path(value)
    if value == "" or path.is_dir():
        raise InvalidParameterError(flag, value, "must be a file name, not a folder")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InvalidParameterError(flag, value, f"its folder {str(parent)!r} does not exist")
    if path.exists() and not path.is_file():  # a device (/dev/full), a socket: never replaced by a rename
        raise InvalidParameterError(flag, value, "exists and is not a regular file")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise InvalidParameterError(flag, value, "is not writable")
    if figure and path.suffix.lower().lstrip(".") not in FIGURE_FORMATS:
        raise InvalidParameterError(flag, value, f"must end in one of .{', .'.join(FIGURE_FORMATS)}")
    _probe_write(flag, value, parent)


def _probe_write(flag: str, value: str, parent: Path) -> None:
    """Create and remove a small file where the output will be written: the permission bits do
    not tell (root, /proc, a read-only mount, a full disk)."""
    import tempfile

    try:
        fd, tmp = tempfile.mkstemp(prefix=".scp-arm-probe-", dir=parent)
    except OSError as exc:
        raise InvalidParameterError(flag, value, f"cannot be written in its folder ({exc.strerror})") from None
    try:
        os.write(fd, b"0" * 4096)
        os.fsync(fd)
    except OSError as exc:
        raise InvalidParameterError(flag, value, f"cannot be written in its folder ({exc.strerror})") from None
    finally:
        os.close(fd)
        os.unlink(tmp)


#: above this flow defect [state units] or open-loop drift [rad, rad/s] an optimal result gets a
#: warning naming --flow-tol
FLOW_WARNING = 1e-3
DRIFT_WARNING = 0.1


def _read_guess(path: str, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """(x, u) of a previous result's JSON on the problem's grid (linear in the states, held
    controls when its N differs); exit 2 when it cannot be one."""
    import json

    p = Path(path)
    if not p.is_file():  # a folder, a device (/dev/zero never ends), a missing file
        raise InvalidParameterError("--guess", path, "is not a file: give a result JSON of scp-arm (--json)")
    if p.stat().st_size > GUESS_MAX_BYTES:
        raise InvalidParameterError("--guess", path, f"is larger than {GUESS_MAX_BYTES // 2**20} MB: not a result "
                                    "JSON of scp-arm")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
        x = np.asarray(d["x"], dtype=float)
        u = np.asarray(d["u"], dtype=float)
        T = float(d["T"])
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
        raise InvalidParameterError("--guess", path, f"is not a result JSON of scp-arm ({type(exc).__name__}: "
                                    f"{str(exc)[:100]})") from None
    if d.get("control") != problem.control.value:
        raise InvalidParameterError("--guess", path, f"is a {d.get('control')}-controlled result; the problem is "
                                    f"{problem.control.value}-controlled")
    if x.ndim != 2 or x.shape[1] != 4 or u.shape != (x.shape[0] - 1, 2) or not np.all(np.isfinite(x)):
        raise InvalidParameterError("--guess", path, "has no finite trajectory (x (N+1, 4), u (N, 2))")
    n_old, n = u.shape[0], problem.N
    if n_old == n:
        return x, u
    s_old, s_new = np.linspace(0.0, 1.0, n_old + 1), np.linspace(0.0, 1.0, n + 1)
    xi = np.stack([np.interp(s_new, s_old, x[:, i]) for i in range(4)], axis=1)
    xi[:, 2:] *= T / problem.T if problem.T > 0 else 1.0  # the same path over the new horizon
    k = np.minimum((s_new[:-1] * n_old).astype(int), n_old - 1)
    return xi, u[k]


def _branch_line(b: Branch) -> str:
    obj = "—" if b.objective is None else f"{b.objective:.10g}"
    return (f"  branch start {b.start_branch:>8} → goal {b.goal_branch:>8}: {b.status.value}, J = {obj}, "
            f"{len({s.guess for s in b.starts})} starts, {b.reason or b.path_class}")


def _optimum_line(k: int, o: LocalOptimum, free_time: bool) -> str:
    what = "T" if free_time else "J"
    # an optimum the search explored but did not resolve: its value is of the looser grid's accuracy
    value = f"{what} = {o.objective:.10g}" if o.resolved else f"{what} ≈ {o.objective:.5g} (not resolved)"
    return (f"  local optimum {k}: {value}, {o.path_class}, "
            f"reached by {len(o.starts)} local solve{'s' if len(o.starts) != 1 else ''}")


def _solve(args: argparse.Namespace) -> int:
    from .scp import SCPSettings
    from .solve import solve

    problem = build_problem(args)
    check_output("--json", args.json, figure=False)
    check_output("--plot", args.plot, figure=True)
    check_output("--convergence-plot", args.convergence_plot, figure=True)
    check_distinct({"--json": args.json, "--plot": args.plot, "--convergence-plot": args.convergence_plot})
    _check_counts(args)
    guess = _read_guess(args.guess, problem) if args.guess else None
    starts = 1 if args.single_start else args.starts
    search_st = None
    if starts != 1 and guess is None:  # (one local solve loads no search module)
        from .search import SearchSettings

        search_st = SearchSettings(progress=None if not args.verbose else False)
    result = solve(problem, starts=starts, jobs=args.jobs,
                   relaxation_first=not args.no_shortcut,
                   solver=args.solver, verify_continuous=not args.no_continuous_check, guess=guess,
                   scp_settings=SCPSettings(verbose=args.verbose), log=lambda line: print(line, file=sys.stderr),
                   search_settings=search_st)
    out = sys.stderr if args.json == "-" else sys.stdout
    print(result.summary(), file=out)
    v = result.verification
    if (result.status is Status.OPTIMAL and v is not None and not result.problem.resolved
            and result.problem.control is ControlMode.TORQUE and not math.isnan(v.max_flow_defect)
            and (v.max_flow_defect > FLOW_WARNING or v.open_loop_drift > DRIFT_WARNING)):
        large = [what for what, value, limit in (
            (f"the flow defect {v.max_flow_defect:.1e} (the exact flow against the RK4 step over one interval; "
             f"above {FLOW_WARNING:g})", v.max_flow_defect, FLOW_WARNING),
            (f"the open-loop drift {v.open_loop_drift:.2g} (above {DRIFT_WARNING:g})", v.open_loop_drift,
             DRIFT_WARNING)) if value > limit]
        print(f"scp-arm: warning: {' and '.join(large)} at N = {result.N}, {result.problem.substeps} RK4 step(s) per "
              f"interval (the raw grid): this is the integrator's motion, not the arm's; without --flow-tol none "
              f"the transcription is resolved to 1e-6", file=sys.stderr)
    if result.status is not Status.OPTIMAL:
        print(f"scp-arm: {result.status.value}: {result.message}", file=sys.stderr)
    if args.json == "-":
        sys.stdout.write(result.to_json() + "\n")
    elif args.json:
        from ._io import atomic_write_text

        atomic_write_text(args.json, result.to_json() + "\n")
    for b in result.branches:
        print(_branch_line(b), file=out)
    for k, o in enumerate(result.local_optima[:5], 1):
        print(_optimum_line(k, o, result.problem.free_time), file=out)
    if len(result.local_optima) > 5:
        print(f"  ... {len(result.local_optima) - 5} more distinct local optima in the JSON", file=out)
    if args.plot and result.status is Status.OPTIMAL:
        from .plotting import plot_trajectory, save_figure

        save_figure(plot_trajectory(result, problem), args.plot)
    if args.convergence_plot and result.history:
        from .plotting import plot_convergence, save_figure

        save_figure(plot_convergence(result), args.convergence_plot)
    return _EXIT[result.status]


def _bench(args: argparse.Namespace) -> int:
    if (args.N is not None and any(n < 2 for n in args.N)) or args.reps < 1:
        raise InvalidParameterError("--N/--reps", (args.N, args.reps), "N >= 2 and reps >= 1")
    try:
        import casadi  # noqa: F401
    except ImportError:
        raise InvalidParameterError("bench", "casadi", "needs CasADi: pip install '.[bench]'") from None
    from .bench import run_bench, table, write
    bar, log = _progress_or_log()
    presets = tuple(args.presets) if args.presets else tuple(_BenchRows())
    rows = run_bench(tuple(args.N) if args.N else None, args.reps, presets, progress=bar, log=log)
    for path in write(rows, args.out):  # the files first: the table may go to a closed pipe
        print(f"wrote {path}", file=sys.stderr)
    print(table(rows))
    return EXIT_OK


def _vary_flags() -> tuple[argparse.ArgumentParser, dict[str, str]]:
    """A parser of the problem flags alone, and the names --vary accepts (flag name → dest)."""
    pp = _Parser(prog="scp-arm sweep --vary", add_help=False)
    _add_problem_args(pp)
    names = {}
    for action in pp._actions:
        for opt in action.option_strings:
            if opt.startswith("--") and opt != "--no-ground":
                names[opt[2:]] = action.dest
    return pp, names


def _vary_tokens(name: str, value: str) -> list[str]:
    if name == "ground":
        word = value.strip().lower()
        if word not in ("yes", "no", "on", "off", "true", "false"):
            raise InvalidParameterError("--vary ground", value, "takes yes or no")
        return ["--ground"] if word in ("yes", "on", "true") else ["--no-ground"]
    parts = value.replace(":", " ").split()
    if not parts:
        raise InvalidParameterError(f"--vary {name}", value, "has an empty value")
    return [f"--{name}", *parts]


def sweep_points(args: argparse.Namespace) -> tuple[list[Any], dict[str, Any]]:
    """The points of a sweep (every combination of the --vary values, the first flag outermost)
    and the spec that names the sweep."""
    import copy
    import itertools

    from .sweep import SweepPoint

    pp, names = _vary_flags()
    varied: list[tuple[str, list[str]]] = []
    for item in args.vary:
        name, sep, values = item.partition("=")
        name = name.strip().lstrip("-")
        if not sep:
            raise InvalidParameterError("--vary", item, "takes NAME=V1,V2,...")
        if name not in names:
            raise InvalidParameterError("--vary", name, f"must be one of {', '.join(sorted(names))}")
        if any(name == n for n, _ in varied):
            raise InvalidParameterError("--vary", name, "is given twice")
        vals = [v.strip() for v in values.split(",")]
        if not vals or any(v == "" for v in vals):
            raise InvalidParameterError(f"--vary {name}", values, "takes comma-separated values")
        varied.append((name, vals))
    points = []
    for combo in itertools.product(*(vals for _, vals in varied)):
        tokens = [tok for (name, _), v in zip(varied, combo) for tok in _vary_tokens(name, v)]
        ns = pp.parse_args(tokens, namespace=copy.copy(args))
        params = {names[name].replace("-", "_"): getattr(ns, names[name]) for name, _ in varied}
        points.append(SweepPoint(params, build_problem(ns)))
    base = {dest: getattr(args, dest, None) for dest in sorted(set(names.values()))}
    spec = {"preset": args.problem, "base": base, "vary": [[n, v] for n, v in varied]}
    return points, spec


def _dask_client(address: str) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise InvalidParameterError("--scheduler", address, "needs dask.distributed: pip install '.[sweep]'") from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InvalidParameterError("--scheduler", address, f"cannot be reached ({exc})") from None


def _sweep(args: argparse.Namespace) -> int:
    from .solve import check_solver
    from .sweep import run_sweep

    _check_counts(args)
    points, spec = sweep_points(args)
    for point in points:
        check_solver(point.problem, args.solver)
    names = list(points[0].params)
    client = _dask_client(args.scheduler) if args.scheduler else None

    def figure(rows: list[dict[str, Any]], out: Path) -> Path:
        from .plotting import plot_sweep, save_figure

        return save_figure(plot_sweep(rows, names), out / "summary.png")

    try:
        outcome = run_sweep(points, args.out, spec=spec, executor=client, jobs=args.jobs,
                            solve_options={"starts": args.starts, "solver": args.solver,
                                           "verify_continuous": not args.no_continuous_check},
                            progress=None if not args.no_progress else False, figure=figure)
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


def _pareto(args: argparse.Namespace) -> int:
    from ._io import atomic_write_text
    from .pareto import pareto_front
    from .plotting import plot_pareto, save_figure

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InvalidParameterError("--out", args.out, "must be a folder, not a file")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise InvalidParameterError("--out", args.out, f"its folder {str(parent)!r} does not exist")
    _check_counts(args)
    front = pareto_front(build_problem(args), points=args.points, T_max=args.T_max, starts=args.starts,
                         jobs=args.jobs)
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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    args = _parser().parse_args(argv)
    if sys.stdout is None:  # started with stdout closed (`>&-`): nowhere to print the answer
        if sys.stderr is not None:
            print("scp-arm: could not read or write: stdout is closed", file=sys.stderr)
        return EXIT_IO
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        if args.command == "solve":
            return _solve(args)
        if args.command == "report":
            from .report import build_report

            bar, log = _progress_or_log()
            summary = build_report(args.out, N=args.N, gif=not args.no_gif, progress=bar, log=log)
            print(f"report written to {summary.out} ({len(summary.files)} files, {summary.seconds:.1f} s)")
            return EXIT_OK
        if args.command == "bench":
            return _bench(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "pareto":
            return _pareto(args)
    except ScpArmError as exc:
        print(f"scp-arm: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # stdout piped into a reader that left (`| head`): no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except OSError as exc:  # disk full, a closed stream, a file that cannot be read or written
        try:
            print(f"scp-arm: could not read or write: {exc}", file=sys.stderr)
        except OSError:  # stderr itself is gone
            pass
        return EXIT_IO
    except KeyboardInterrupt:
        print("scp-arm: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated:
        print("scp-arm: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return EXIT_BAD_INPUT  # pragma: no cover - argparse requires a command


def run() -> NoReturn:
    """The console script: :func:`main` in a process that ends with it. Every object alive after
    the imports, and again after the command, is moved to the collector's permanent generation
    (``gc.freeze``): no collection passes over the modules during the run, and the interpreter's
    last collections at exit skip them — measured on ``solve torque --starts 1``: the exit 61 →
    15 ms, the process 577 → 523 ms (the bare numpy + scipy + clarabel import's own exit is 49 ms).
    A one-shot process loses nothing by it: its memory goes back to the system at exit."""
    import gc

    gc.freeze()
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
