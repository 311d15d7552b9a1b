"""The ``scp-arm`` argument parser: every command and flag, with its help and default."""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator
from typing import Any, NoReturn

from ..errors import InvalidParameterError
from ..problem.definition import ControlMode, Objective
from ..problem.presets import PRESETS
from .exits import EXIT_BAD_INPUT

__all__ = ["DOCS", "NOT_GIVEN", "PARETO_DEFAULT_LIMITS", "build_parser", "vary_flags", "vary_tokens"]

#: the limit ``scp-arm pareto`` takes when none is given (a front needs one: without it the move
#: can be made arbitrarily fast): |θ̈| ≤ 10 rad/s² (the time preset's), |τ| ≤ 30 N·m
PARETO_DEFAULT_LIMITS = {"accel": 10.0, "torque": 30.0}

#: the documents ``scp-arm docs`` prints (files of scp_arm/docs)
DOCS = ("problem", "model", "search", "tracking")


#: what a negative number looks like (argparse's own test misses -1e5, -inf and -nan, and then
#: takes them for options: "expected one argument")
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*([eE][-+]?\d+)?|\.\d+([eE][-+]?\d+)?|inf|infinity|nan)$", re.IGNORECASE)


class _Formatter(argparse.HelpFormatter):
    """Help that states every flag's default where it has one of its own (the problem flags'
    defaults are the preset's, said by their group)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("%(default)" not in text and action.default not in (None, False, [], argparse.SUPPRESS)
                and not isinstance(action.default, _NotGiven) and action.option_strings
                and action.nargs != 0):
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit status 2; negative numbers are values; help with
    the defaults."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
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
    g = s.add_argument_group("grid and boundary conditions", "every problem flag defaults to the preset's value "
                             "(scp-arm docs problem)")
    g.add_argument("--N", type=int, help="number of intervals (>= 2)")
    g.add_argument("--T", type=float, help="horizon [s] (> 0); initial guess for --objective time")
    g.add_argument("--theta0", type=float, nargs=2, metavar=("TH1", "TH2"), help="start angles [rad]")
    g.add_argument("--thetaf", type=float, nargs=2, metavar=("TH1", "TH2"), help="goal angles [rad]")
    g.add_argument("--pose0", type=float, nargs="+", metavar="V", help="start pose x y [yaw] [m, m, rad]")
    g.add_argument("--posef", type=float, nargs="+", metavar="V", help="goal pose x y [yaw] [m, m, rad]")
    g = s.add_argument_group("problem structure")
    g.add_argument("--control", choices=[m.value for m in ControlMode],
                   help="what the control is: the joint accelerations θ̈ or the joint torques τ")
    g.add_argument("--objective", choices=[m.value for m in Objective],
                   help="minimum energy (1/N) Σ‖u_k‖² over the fixed T, or minimum final time (T its first guess)")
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
    g.add_argument("--theta1-limits", type=float, nargs=2, metavar=("LO", "HI"),
                   help="joint limits LO <= θ1 <= HI [rad] at every node")
    g.add_argument("--theta2-limits", type=float, nargs=2, metavar=("LO", "HI"),
                   help="joint limits LO <= θ2 <= HI [rad] at every node (with the self-collision margin)")
    g = s.add_argument_group("arm parameters", "the seed's point-mass arm unless --arm names another; each flag "
                             "overrides one parameter (scp-arm docs problem)")
    g.add_argument("--arm", metavar="NAME|FILE",
                   help="a named arm (seed, uniform-rods, acrobot, pendubot, luus) or a .toml/.json file of Arm's keys")
    for name, unit, what in (("m1", "kg", "link 1's mass"), ("m2", "kg", "link 2's mass"),
                             ("l1", "m", "link 1's length"), ("l2", "m", "link 2's length"),
                             ("g", "m/s²", "gravity along -y (0: a horizontal arm)"),
                             ("lc1", "m", "link 1's centre of mass from the shoulder (default: l1)"),
                             ("lc2", "m", "link 2's centre of mass from the elbow (default: l2)"),
                             ("I1", "kg·m²", "link 1's inertia about its centre of mass"),
                             ("I2", "kg·m²", "link 2's inertia about its centre of mass"),
                             ("b1", "N·m·s/rad", "viscous damping of the shoulder"),
                             ("b2", "N·m·s/rad", "viscous damping of the elbow"),
                             ("J1", "kg·m²", "motor armature (reflected rotor inertia) of the shoulder"),
                             ("J2", "kg·m²", "motor armature of the elbow"),
                             ("payload", "kg", "a point mass at the end effector")):
        g.add_argument(f"--{name}", type=float, help=f"{what} [{unit}]")
    g.add_argument("--actuated", choices=["both", "shoulder", "elbow"],
                   help="the driven joints: both, the shoulder only (pendubot), the elbow only (acrobot)")


def _add_solver_arg(g: Any) -> None:
    g.add_argument("--solver", choices=["clarabel", "osqp"], default="clarabel",
                   help="solver of the convex QP (acceleration control, energy; refused for SCP problems)")


class BenchRows:
    """The bench's row names for ``--presets``, read from :mod:`scp_arm.outputs.bench` only when argparse
    checks or lists them (the bench module is not loaded by the other commands)."""

    def _rows(self) -> list[str]:
        from ..outputs.bench import ROWS

        return list(ROWS)

    def __contains__(self, name: object) -> bool:
        return name in self._rows()

    def __iter__(self) -> Iterator[str]:
        return iter(self._rows())


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    p = _Parser(prog="scp-arm", description="Optimal control of a planar 2R arm by convex optimisation "
                "(the problems: scp-arm docs problem).")
    p.add_argument("--version", action="version", version=f"scp-arm {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_solve(sub)
    _add_report(sub)
    _add_sweep(sub)
    _add_pareto(sub)
    _add_track(sub)
    _add_export(sub)
    _add_docs(sub)
    _add_bench(sub)
    return p


def _add_solve(sub: Any) -> None:
    """``scp-arm solve``: one problem, a preset with flags over it."""
    s = sub.add_parser("solve", help="solve one problem (a preset of `scp-arm docs problem`; flags override it)")
    s.add_argument("problem", choices=sorted(PRESETS), help="the preset to start from")
    _add_problem_args(s)
    g = s.add_argument_group("solver and output")
    _add_solver_arg(g)
    g.add_argument("--json", metavar="FILE", help="write the result as JSON ('-' for stdout)")
    g.add_argument("--plot", metavar="FILE", help="write θ, θ̇ and the control against t (PNG, PDF, SVG)")
    g.add_argument("--convergence-plot", metavar="FILE", help="write the SCP convergence history (SCP problems)")
    g.add_argument("--verbose", action="store_true", help="one line per SCP iteration on stderr")
    g.add_argument("--force", action="store_true", help="solve even when the estimated memory or time of a "
                   "nonconvex problem is above the limits (8 GB or half the machine's memory, 1 h)")
    g.add_argument("--starts", type=int, metavar="K",
                   help="initial guesses per nonconvex joint problem (default: the global search over every "
                        "path class; 1: one local solve from the straight-line guess)")
    g.add_argument("--jobs", type=int, metavar="J", help="worker processes for the starts (default: all cores)")
    g.add_argument("--single-start", action="store_true", help="the same as --starts 1")
    g.add_argument("--no-shortcut", action="store_true",
                   help="time-optimal: run SCP even when the relaxation's optimum is feasible")
    g.add_argument("--no-continuous-check", action="store_true",
                   help="skip the continuous-time part of the verification")
    g.add_argument("--flow-tol", type=_flow_tol, metavar="TOL|none", default=NOT_GIVEN,
                   help="torque control: integrate each interval by the RK4 substeps its error estimate asks for, "
                        "so that the exact flow from each node lands within TOL of the next (default 1e-6); "
                        "'none': the raw grid of --substeps RK4 steps per interval")
    g.add_argument("--guess", metavar="RESULT.json",
                   help="start one local solve from a previous result's trajectory (its --json output)")


def _add_report(sub: Any) -> None:
    """``scp-arm report``: the report folder."""
    rp = sub.add_parser("report", help="regenerate the report folder: every figure, table and number")
    rp.add_argument("--out", default="report", help="output folder (replaced atomically at the end)")
    rp.add_argument("--N", type=int, default=100, help="intervals of the presets (>= 2)")
    rp.add_argument("--no-gif", action="store_true", help="skip the animations")


def _add_sweep(sub: Any) -> None:
    """``scp-arm sweep``: the cartesian product of varied flags."""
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
    g.add_argument("--restart", action="store_true",
                   help="discard this sweep's saved rows and files in DIR and solve every point again")


def _add_pareto(sub: Any) -> None:
    """``scp-arm pareto``: the time–energy front."""
    pf = sub.add_parser("pareto", help="the time-energy front: minimum energy against T from the minimum time "
                        f"(needs a limit; without one: --amax {PARETO_DEFAULT_LIMITS['accel']:g} or --tau-max "
                        f"{PARETO_DEFAULT_LIMITS['torque']:g})")
    pf.add_argument("problem", choices=["accel", "torque"], help="the energy preset to start from")
    _add_problem_args(pf)
    g = pf.add_argument_group("front")
    g.add_argument("--points", type=int, default=10, metavar="K", help="horizons on the front (>= 1)")
    g.add_argument("--T-max", dest="T_max", type=float, metavar="S",
                   help="largest horizon [s] (default: the preset's T, or 3 T* when T <= T*)")
    g.add_argument("--starts", type=int, metavar="K",
                   help="torque: starts of each search (default: the global search at T-max, continuation "
                        "towards T*, the search again where continuation loses the motion; 1: every point one "
                        "local solve, continuation from T* upwards)")
    g.add_argument("--jobs", type=int, metavar="J", help="worker processes for the starts")
    g.add_argument("--out", default="pareto", metavar="DIR", help="folder for pareto.md, pareto.csv, pareto.png")


def _add_track(sub: Any) -> None:
    """``scp-arm track``: a result's motion run on the arm, open and closed loop."""
    tp = sub.add_parser("track", help="run a result's motion on the arm: open loop against the time-varying LQR "
                        "along it, on the nominal arm and under perturbations")
    tp.add_argument("result", metavar="RESULT.json", help="an optimal result of scp-arm solve (its --json output)")
    g = tp.add_argument_group("perturbations")
    g.add_argument("--mass-error", action="append", default=[], metavar="NAME=E",
                   help="a relative mass error, m1 or m2 (m2=0.05: 5 %% heavier); repeat for both; random trials "
                        "draw within ± it")
    g.add_argument("--x0-error", type=float, default=0.0, metavar="RAD",
                   help="start error added to both joint angles [rad] (random trials: within ± it; default 0)")
    g.add_argument("--torque-noise", type=float, default=0.0, metavar="S",
                   help="torque noise per interval, standard deviation × the largest nominal |u| of each joint "
                        "(default 0)")
    g.add_argument("--trials", type=int, default=0, metavar="K",
                   help="random trials besides the nominal and the given case (default 0)")
    g.add_argument("--seed", type=int, default=0, help="seed of the random trials and the noise (default 0)")
    g = tp.add_argument_group("controller and verdict")
    g.add_argument("--Q", type=float, nargs=4, metavar=("QT1", "QT2", "QV1", "QV2"),
                   help="state weights, diagonal [1/rad², 1/(rad/s)²] (default Bryson: 1/0.01², 1/0.1²)")
    g.add_argument("--R", type=float, nargs=2, metavar=("R1", "R2"),
                   help="control weights, diagonal [1/(N·m)² or 1/(rad/s²)²] (default 1/max|u_j|²)")
    g.add_argument("--tol", type=float, default=0.05,
                   help="exit 0 when every closed-loop run ends within this of the nominal end state "
                        "[rad, rad/s] (default 0.05), 3 otherwise")
    g.add_argument("--jobs", type=int, metavar="J", help="worker processes for the runs (default: all cores)")
    g.add_argument("--json", metavar="FILE", help="write the runs as JSON ('-' for stdout)")
    g.add_argument("--plot", metavar="FILE", help="write the nominal, open- and closed-loop paths and the "
                   "controls of the given case (PNG, PDF, SVG)")


def _add_export(sub: Any) -> None:
    """``scp-arm export``: a result's motion at a controller's rate."""
    ep = sub.add_parser("export", help="write a result's motion at a control rate (t, q, q̇, q̈, τ on the exact flow, "
                        "optionally the feedback gains) as CSV, JSON or a ROS JointTrajectory")
    ep.add_argument("result", metavar="RESULT.json", help="an optimal result of scp-arm solve (its --json output)")
    ep.add_argument("--rate", type=float, required=True, metavar="HZ",
                    help="the controller's rate [Hz], at least the grid's N/T (rows at i/HZ and at every node)")
    ep.add_argument("--format", choices=["csv", "json", "joint-trajectory"], default="csv",
                    help="csv: '#' comment lines, then t,q1,q2,qd1,qd2,qdd1,qdd2,tau1,tau2 (default); json; "
                         "joint-trajectory: trajectory_msgs/JointTrajectory's fields as JSON")
    ep.add_argument("--gains", action="store_true", help="add the time-varying LQR's gains K (2 × 4) and the nominal "
                    "state (u = u_ff - K (x - x_nom))")
    ep.add_argument("--out", required=True, metavar="FILE", help="the file to write ('-' for stdout)")


def _add_docs(sub: Any) -> None:
    """``scp-arm docs``: the package's documents."""
    dp = sub.add_parser("docs", help="print a document of the package: the problems, the global search, tracking")
    dp.add_argument("topic", nargs="?", default="problem", choices=list(DOCS),
                    help="problem: the problems, presets and transcription; search: what the global search does "
                         "and why; tracking: the time-varying LQR and the closed loop")


def _add_bench(sub: Any) -> None:
    """``scp-arm bench``: our solves against the CasADi peers."""
    bp = sub.add_parser("bench", help="time our solves against CasADi peers (IPOPT, SQP + qrqp, FATROP) on the same "
                                      "transcription")
    bp.add_argument("--N", type=int, nargs="+", default=None,
                    help="grid sizes (default: 50 100 200 400 800; the torque-search row 60 100)")
    bp.add_argument("--reps", type=int, default=5, help="repetitions after a warm-up (median)")
    bp.add_argument("--presets", nargs="+", default=None, choices=BenchRows(), metavar="ROW",
                    help="rows: the four presets against IPOPT, torque-sqp and torque-fatrop (one local "
                         "solve against SQP + qrqp and FATROP), torque-search (our search against IPOPT x40), "
                         "time-scp (SCP without the relaxation shortcut), ee-pose-1 (one guess per IK branch; "
                         "-serial: one branch after the other)")
    bp.add_argument("--out", default="report", help="folder for bench.md and bench_scaling.png")


class _NotGiven:
    def __repr__(self) -> str:
        return "the problem's own"


NOT_GIVEN = _NotGiven()


def _flow_tol(text: str) -> float | None:
    """--flow-tol: a number, or 'none' for the raw grid."""
    if text.strip().lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or 'none'") from None


def vary_flags() -> tuple[argparse.ArgumentParser, dict[str, str]]:
    """A parser of the problem flags alone, and the names --vary accepts (flag name → dest)."""
    pp = _Parser(prog="scp-arm sweep --vary", add_help=False)
    _add_problem_args(pp)
    names = {}
    for action in pp._actions:
        for opt in action.option_strings:
            if opt.startswith("--") and opt != "--no-ground":
                names[opt[2:]] = action.dest
    return pp, names


def vary_tokens(name: str, value: str) -> list[str]:
    if name == "ground":
        word = value.strip().lower()
        if word not in ("yes", "no", "on", "off", "true", "false"):
            raise InvalidParameterError("--vary ground", value, "takes yes or no")
        return ["--ground"] if word in ("yes", "on", "true") else ["--no-ground"]
    parts = value.replace(":", " ").split()
    if not parts:
        raise InvalidParameterError(f"--vary {name}", value, "has an empty value")
    return [f"--{name}", *parts]
