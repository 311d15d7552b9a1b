"""A result back from its JSON (:meth:`~scp_arm.results.result.Result.to_json`): the problem it
solved, its trajectory and every record, so that ``load(path)`` round-trips what ``--json`` wrote.

JSON has no NaN or infinity (``to_json`` writes null): a float field read back as null is NaN
unless the field may be None.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..model.arm import Arm
from ..problem.definition import Constraints, ControlMode, JointBC, Objective, PoseBC, Problem
from .result import (
    SCHEMA_VERSION,
    Branch,
    Certificate,
    EnergyBound,
    Infeasibility,
    IterationRecord,
    LocalOptimum,
    Result,
    StartRecord,
    Status,
    Verification,
)

__all__ = ["DEMOTED", "arm_from_dict", "load", "problem_from_dict", "recheck", "result_from_dict"]


#: the message of a result that claimed to be optimal and whose claim does not hold on re-checking
DEMOTED = "loaded as optimal, but re-checked it is not"


def load(source: str | Path) -> Result:
    """The result in the JSON file ``source`` (a path), as :meth:`Result.to_json` wrote it, its claim
    re-checked (:func:`recheck`): an ``optimal`` whose numbers do not hold comes back ``solver_error``
    with the reason. Raises :class:`~scp_arm.errors.InvalidParameterError` when it is not a result
    (or its arrays have the wrong shapes)."""
    path = Path(source)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise InvalidParameterError("source", str(source), f"is not a result JSON of scp_arm ({type(exc).__name__}: "
                                    f"{str(exc)[:100]})") from None
    return recheck(result_from_dict(data))


def recheck(result: Result) -> Result:
    """``result`` as it is when its claim holds, else demoted to ``solver_error`` with the reason.

    Refused (:class:`~scp_arm.errors.InvalidParameterError`): t, x, u whose shapes are not (N+1,),
    (N+1, 4), (N, 2) for its N and its problem's N. Re-checked for an ``optimal`` result: finite
    trajectory and objective, times from 0 increasing to T, T the problem's (fixed final time), the
    objective recomputed from u (or T), and the verification again on the problem's transcription —
    the dynamics defect and the node violations within their tolerances and, on a resolved problem,
    the exact flow within ``flow_tol``.

    Parameters
    ----------
    result : Result
        A result read from outside (a file).

    Returns
    -------
    Result
        ``result`` itself, or a copy with status ``solver_error``, the reason after :data:`DEMOTED` in
        its message and the verification recomputed from its trajectory.

    Raises
    ------
    InvalidParameterError
        Arrays of the wrong shape for N, or an N other than the problem's."""
    n, p = result.N, result.problem
    want = {"t": (n + 1,), "x": (n + 1, 4), "u": (n, 2)}
    for name, shape in want.items():
        got = getattr(result, name).shape
        if got != shape:
            raise InvalidParameterError(name, f"shape {got}", f"must be {shape} for N = {n}")
    if n != p.N:
        raise InvalidParameterError("N", n, f"must be the problem's N = {p.N}")
    if result.status is not Status.OPTIMAL:
        return result
    why, ver = _claim_fails(result)
    if why is None:
        return result
    return dataclasses.replace(result, status=Status.SOLVER_ERROR, optimality="", message=f"{DEMOTED}: {why}",
                               verification=ver if ver is not None else result.verification)


def _claim_fails(r: Result) -> tuple[str | None, Verification | None]:
    """Why an optimal result's numbers do not hold (None: they do), and the verification recomputed
    from its trajectory (None where it has none to verify: not finite, or no valid horizon)."""
    from .result import DEFECT_TOL, VIOLATION_TOL
    from .verify import energy_objective, verify

    p = r.problem
    if not (np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.u))):
        return "its trajectory has NaN or infinite values", None
    if not (math.isfinite(r.objective) and math.isfinite(r.T) and r.T > 0):
        return f"its objective {r.objective} or horizon T = {r.T} is not a finite number (T > 0)", None
    with np.errstate(all="ignore"):
        v = verify(p, r.x, r.u, r.T, continuous=p.resolved, kkt=False)
        j = r.T if p.free_time else energy_objective(np.asarray(r.u))
    if not (r.t[0] == 0.0 and np.all(np.diff(r.t) > 0) and math.isclose(r.t[-1], r.T, rel_tol=1e-12)):
        return "its times do not increase from 0 to T", v
    if not p.free_time and not math.isclose(r.T, p.T, rel_tol=1e-12):
        return f"its horizon T = {r.T:.12g} s is not its problem's T = {p.T:.12g} s", v
    if not math.isclose(j, r.objective, rel_tol=1e-9, abs_tol=1e-300):
        return f"its objective {r.objective:.10g} is not the one its controls give ({j:.10g})", v
    if not v.max_dynamics_defect <= DEFECT_TOL:
        return f"its dynamics defect is {v.max_dynamics_defect:.3g} (tol {DEFECT_TOL:g})", v
    if not v.max_constraint_violation <= VIOLATION_TOL:
        return f"its constraint violation is {v.max_constraint_violation:.3g} (tol {VIOLATION_TOL:g})", v
    if p.resolved and p.flow_tol is not None and not v.max_flow_defect <= p.flow_tol:
        return f"the exact flow misses a node by {v.max_flow_defect:.3g} > flow_tol = {p.flow_tol:g}", v
    return None, None


def arm_from_dict(d: dict[str, Any]) -> Arm:
    """The :class:`~scp_arm.model.arm.Arm` of :meth:`Arm.to_dict` (a user's own model cannot be read
    back from its name: :class:`~scp_arm.errors.InvalidParameterError` says so)."""
    if not isinstance(d, dict):
        raise InvalidParameterError("arm", d, "must be the arm's parameters (an object)")
    if d.get("kind") == "custom":
        raise InvalidParameterError("arm", d.get("class"), "is a user's own model: a result JSON keeps its class "
                                    "name only; solve the problem again with that model")
    kw = dict(d)
    if isinstance(kw.get("actuated"), list):
        kw["actuated"] = tuple(kw["actuated"])
    try:
        return Arm(**kw)
    except TypeError as exc:
        raise InvalidParameterError("arm", sorted(d), f"has keys Arm does not take ({exc})") from None


def problem_from_dict(d: dict[str, Any]) -> Problem:
    """The :class:`~scp_arm.problem.definition.Problem` of ``dataclasses.asdict(problem)`` read back
    from JSON (lists for tuples, enum values for enums); validated as any Problem."""
    c: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d["constraints"].items()}
    substeps = d.get("substeps", 1)
    return Problem(name=d["name"], arm=arm_from_dict(d["arm"]), control=ControlMode(d["control"]),
                   objective=Objective(d["objective"]), start=_boundary(d["start"]), goal=_boundary(d["goal"]),
                   T=float(d["T"]), N=int(d["N"]), constraints=Constraints(**c),
                   substeps=tuple(substeps) if isinstance(substeps, list) else int(substeps),
                   flow_tol=d.get("flow_tol"))


def result_from_dict(d: dict[str, Any]) -> Result:
    """The :class:`~scp_arm.results.result.Result` of :meth:`Result.to_dict`. Raises
    :class:`~scp_arm.errors.InvalidParameterError` for another layout or missing keys."""
    if not isinstance(d, dict) or d.get("schema_version") != SCHEMA_VERSION:
        version = d.get("schema_version") if isinstance(d, dict) else type(d).__name__
        raise InvalidParameterError("schema_version", version, f"must be {SCHEMA_VERSION} (a result JSON of this "
                                    "version of scp_arm)")
    try:
        problem = problem_from_dict(d["problem_definition"])
        infeasibility = d.get("infeasibility", [])
        return Result(
            problem=problem, status=Status(d["status"]), message=d["message"],
            t=_array(d["t"]), x=_array(d["x"]), u=_array(d["u"]), objective=_float(d["objective"]),
            T=_float(d["T"]), N=int(d["N"]), solver=d["solver"], iterations=int(d["iterations"]),
            solve_time_s=_float(d["solve_time_s"]),
            verification=_build(Verification, d["verification"]) if d.get("verification") else None,
            history=tuple(_build(IterationRecord, h) for h in d.get("history", [])),
            method=d.get("method", ""), optimality=d.get("optimality", ""),
            initial_guess=d.get("initial_guess", ""),
            timings={k: _float(v) for k, v in d.get("timings_s", {}).items()},
            nonconvex_parts=tuple(d.get("nonconvex_parts", [])),
            certificate=_build(Certificate, d["certificate"]) if d.get("certificate") else None,
            energy_bound=_build(EnergyBound, d["energy_bound"]) if d.get("energy_bound") else None,
            starts=tuple(_build(StartRecord, s) for s in d.get("starts", [])),
            local_optima=tuple(_build(LocalOptimum, o) for o in d.get("local_optima", [])),
            branches=tuple(_build(Branch, b) for b in d.get("branches", [])),
            infeasibility=tuple(_build(Infeasibility, i) for i in
                                (infeasibility if isinstance(infeasibility, list) else [infeasibility])))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidParameterError("result", f"{type(exc).__name__}: {str(exc)[:80]}",
                                    "must be a result JSON of scp_arm (Result.to_json)") from None


def _boundary(d: dict[str, Any]) -> JointBC | PoseBC:
    if "theta" in d:
        return JointBC(tuple(d["theta"]), tuple(d.get("dtheta", (0.0, 0.0))), d.get("label", "theta"))
    return PoseBC(d["x"], d["y"], d.get("yaw"), tuple(d.get("dtheta", (0.0, 0.0))), d.get("label", "pose"))


def _array(v: Any) -> np.ndarray:
    return np.array([[math.nan if e is None else e for e in row] if isinstance(row, list) else
                     (math.nan if row is None else row) for row in v], dtype=float)


def _float(v: Any) -> float:
    return math.nan if v is None else float(v)


def _build(cls: type, data: dict[str, Any]) -> Any:
    """A record dataclass from its ``asdict`` form, field by field by its type hints."""
    hints = typing.get_type_hints(cls)
    kwargs = {f.name: _value(hints[f.name], data[f.name]) for f in dataclasses.fields(cls) if f.name in data}
    return cls(**kwargs)


def _value(tp: Any, v: Any) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        return _value(next(a for a in args if a is not type(None)), v)
    if tp is float:
        return _float(v)
    if isinstance(tp, type) and issubclass(tp, Enum):
        return tp(v)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _build(tp, v)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(args[0], e) for e in v)
        return tuple(_value(a, e) for a, e in zip(args, v))
    if origin is dict:
        return {k: _value(args[1], e) for k, e in v.items()}
    return v
