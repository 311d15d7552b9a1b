"""The report's questions as presets of one problem description (``scp_arm/docs/problem.md``).

``accel`` and ``torque``: the minimum-energy move θ0 = [0.1, 0.5] → θf = [1.0, 1.9] rad, rest to
rest in T = 2 s, under acceleration or torque control, with the θ2 self-collision margin 0.1 rad;
``time``: the same move in minimum time with |θ̈_i| ≤ 10 rad/s², margin 0.01 rad and the ground;
``ee-pose``: the end-effector pose (0.8, 0, 0) → (0.4, 0.4, 1.8) under torque control with the ground.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any, Literal

from ..errors import InvalidParameterError
from ..model.arm import Arm
from ..model.base import Manipulator
from .definition import BoundaryCondition, Constraints, ControlMode, Objective, PoseBC, Problem

__all__ = ["PRESETS", "PresetName", "has_floor", "preset", "title"]

PresetName = Literal["accel", "torque", "time", "ee-pose"]


def _accel(arm: Manipulator) -> Problem:
    return Problem(name="accel", arm=arm)


def _torque(arm: Manipulator) -> Problem:
    return Problem(name="torque", arm=arm, control=ControlMode.TORQUE)


def has_floor(arm: Manipulator) -> bool:
    """Does the arm move in a vertical plane (gravity along −y), so that y = 0 is a floor? A horizontal
    arm (g = 0) has none in its plane: the presets' ground constraints apply under gravity only."""
    return getattr(arm, "g", 1.0) != 0.0


def _time(arm: Manipulator) -> Problem:
    return Problem(
        name="time", arm=arm, objective=Objective.TIME, T=1.0,
        constraints=Constraints(theta2_margin=0.01, ground=has_floor(arm), amax=(10.0, 10.0)))


def _ee_pose(arm: Manipulator) -> Problem:
    return Problem(
        name="ee-pose", arm=arm, control=ControlMode.TORQUE,
        start=PoseBC(0.8, 0.0, 0.0, label="pose0"), goal=PoseBC(0.4, 0.4, 1.8, label="posef"),
        constraints=Constraints(theta2_margin=0.1, ground=has_floor(arm)))


PRESETS: dict[str, Callable[[Manipulator], Problem]] = {"accel": _accel, "torque": _torque, "time": _time,
                                                "ee-pose": _ee_pose}


def preset(name: PresetName, arm: Manipulator | None = None, *, control: ControlMode | str | None = None,
           objective: Objective | str | None = None, start: BoundaryCondition | None = None,
           goal: BoundaryCondition | None = None, T: float | None = None, N: int | None = None,
           constraints: Constraints | None = None, substeps: int | None = None) -> Problem:
    """The problem of one preset (``"accel"``, ``"torque"``, ``"time"``, ``"ee-pose"``; see the module
    docstring), with any :class:`~scp_arm.problem.definition.Problem` field given here replacing the preset's
    (None: the preset's): ``T`` [s] (for a time objective the initial guess of the free final
    time), ``N`` intervals, ``substeps`` RK4 steps per interval, ``start``/``goal`` (a
    :class:`~scp_arm.problem.definition.JointBC` or :class:`~scp_arm.problem.definition.PoseBC`),
    ``constraints`` (replaces the preset's whole set). The result is validated again. Raises
    :class:`~scp_arm.errors.InvalidParameterError` for an unknown name, or a field out of its range
    (naming it and the range)."""
    if not isinstance(name, str) or name not in PRESETS:
        raise InvalidParameterError("problem", name, f"must be one of {', '.join(PRESETS)}")
    if arm is not None and not isinstance(arm, Manipulator):
        raise InvalidParameterError("arm", arm, "must be an Arm (or a scp_arm.Manipulator of your own)")
    base = PRESETS[name](arm if arm is not None else Arm())
    given = {"control": control, "objective": objective, "start": start, "goal": goal, "T": T, "N": N,
             "constraints": constraints, "substeps": substeps}
    changes: dict[str, Any] = {k: v for k, v in given.items() if v is not None}
    return replace(base, **changes) if changes else base


def title(problem: Problem) -> str:
    """The problem's name, with what its flags changed from its preset: "accel (torque control)",
    "time (minimum energy)"; a name that is no preset's as it is."""
    make = PRESETS.get(problem.name)
    if make is None:
        return problem.name
    base = make(problem.arm)
    changed = []
    if problem.control is not base.control:
        changed.append(f"{problem.control.value} control")
    if problem.objective is not base.objective:
        changed.append("minimum time" if problem.objective is Objective.TIME else "minimum energy")
    return f"{problem.name} ({', '.join(changed)})" if changed else problem.name
