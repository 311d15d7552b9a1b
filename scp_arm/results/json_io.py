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

__all__ = ["arm_from_dict", "load", "problem_from_dict", "result_from_dict"]


def load(source: str | Path) -> Result:
    """The result in the JSON file ``source`` (a path), as :meth:`Result.to_json` wrote it.
    Raises :class:`~scp_arm.errors.InvalidParameterError` when it is not one."""
    path = Path(source)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise InvalidParameterError("source", str(source), f"is not a result JSON of scp_arm ({type(exc).__name__}: "
                                    f"{str(exc)[:100]})") from None
    return result_from_dict(data)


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
