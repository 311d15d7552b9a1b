"""What the command line's flags name, checked before any work: the problem, the output paths,
a guess file, the points of a sweep."""

from __future__ import annotations

import argparse
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidParameterError, MissingDependencyError, ScpArmError
from ..model.arm import Arm
from ..problem.definition import ControlMode, JointBC, Objective, PoseBC, Problem
from ..problem.presets import preset
from .parser import NOT_GIVEN, vary_flags, vary_tokens

__all__ = ["ARM_FLAGS", "build_arm", "build_problem", "check_counts", "check_distinct", "check_output", "dask_client",
           "read_guess", "sweep_points"]


#: a --guess file larger than this is no result of ours
GUESS_MAX_BYTES = 256 * 2**20


def build_problem(args: argparse.Namespace) -> Problem:
    """The problem named by the CLI flags: the preset with overrides. Contradictory flags (a joint
    and a pose goal for the same end, a ground margin without the ground) are refused."""
    for joint, pose in (("theta0", "pose0"), ("thetaf", "posef")):
        if getattr(args, joint) is not None and getattr(args, pose) is not None:
            raise _bad(f"--{joint}/--{pose}", (getattr(args, joint), getattr(args, pose)),
                       "give one of the two: the same end cannot be both a joint state and a pose")
    arm = build_arm(args)
    # the preset's defaults for this arm (its ground follows the arm's gravity); an underactuated arm is put in
    # with the other changes, so that it is refused under acceleration control only if --control leaves it so
    base = preset(args.problem, arm if arm.fully_actuated else arm.with_actuation("both"))
    changes: dict[str, Any] = {"arm": arm}
    for key in ("N", "T", "substeps"):
        if getattr(args, key) is not None:
            changes[key] = getattr(args, key)
    if getattr(args, "flow_tol", NOT_GIVEN) is not NOT_GIVEN:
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
    for flag in ("theta1_limits", "theta2_limits"):
        if getattr(args, flag, None) is not None:
            ckw[flag] = tuple(getattr(args, flag))
    if ckw:
        changes["constraints"] = replace(cons, **ckw)
    problem = base.replace(**changes)
    if args.ground_margin is not None and not problem.constraints.ground:
        raise _bad("--ground-margin", args.ground_margin, "needs the ground constraints (--ground): without "
                   "them the margin has no effect")
    return problem


#: the Arm parameters that have a flag of their own
ARM_FLAGS = ("m1", "m2", "l1", "l2", "g", "lc1", "lc2", "I1", "I2", "b1", "b2", "J1", "J2", "payload", "actuated")


def build_arm(args: argparse.Namespace) -> Arm:
    """The arm of ``--arm`` (the seed's by default) with every parameter flag over it."""
    spec = getattr(args, "arm", None)
    arm = Arm() if spec is None else Arm.resolve(spec)
    kw = {k: getattr(args, k) for k in ARM_FLAGS if getattr(args, k, None) is not None}
    return replace(arm, **kw) if kw else arm


def check_counts(args: argparse.Namespace) -> None:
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


def read_guess(path: str, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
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
    if (x.ndim != 2 or x.shape[1] != 4 or u.shape != (x.shape[0] - 1, 2) or not np.all(np.isfinite(x))
            or not np.all(np.isfinite(u))):
        raise InvalidParameterError("--guess", path, "has no finite trajectory (x (N+1, 4), u (N, 2))")
    if d.get("status") == "optimal" and "schema_version" in d:  # a result that claims an optimum: re-checked
        from ..results.json_io import DEMOTED, recheck, result_from_dict

        try:
            checked = recheck(result_from_dict(d))
        except InvalidParameterError as exc:
            raise InvalidParameterError("--guess", path, f"is not a valid result ({exc})") from None
        if checked.message.startswith(DEMOTED):
            raise InvalidParameterError("--guess", path, checked.message)
    from ..methods.guesses import resampled

    if u.shape[0] == problem.N:
        return x, u
    return resampled(x, u, problem.N, T / problem.T if problem.T > 0 else 1.0)  # the same path over the new horizon


def sweep_points(args: argparse.Namespace) -> tuple[list[Any], dict[str, Any]]:
    """The points of a sweep (every combination of the --vary values, the first flag outermost)
    and the spec that names the sweep."""
    import copy
    import itertools

    from ..outputs.sweep import SweepPoint

    pp, names = vary_flags()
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
        tokens = [tok for (name, _), v in zip(varied, combo) for tok in vary_tokens(name, v)]
        ns = pp.parse_args(tokens, namespace=copy.copy(args))
        params = {names[name].replace("-", "_"): getattr(ns, names[name]) for name, _ in varied}
        points.append(SweepPoint(params, build_problem(ns)))
    base = {dest: getattr(args, dest, None) for dest in sorted(set(names.values()))}
    spec = {"preset": args.problem, "base": base, "vary": [[n, v] for n, v in varied]}
    return points, spec


def dask_client(address: str) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise MissingDependencyError("--scheduler", "dask.distributed", "sweep") from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InvalidParameterError("--scheduler", address, f"cannot be reached ({exc})") from None
