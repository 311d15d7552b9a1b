"""scp_arm — optimal control of a planar 2R arm by convex optimisation.

The accel problem is one convex QP; nonconvex problems are solved by sequential
convex programming. The package is built in wings, each importing only those below it:

* ``scp_arm.scp`` — the SCP engine (knows no arm);
* ``scp_arm.model`` — the arm: the :class:`Manipulator` protocol and the rigid two-link :class:`Arm`
  (knows no solver);
* ``scp_arm.problem`` — problem definitions, presets, constraints, the transcription;
* ``scp_arm.results`` — the Result, its sampling, the verification;
* ``scp_arm.methods`` — the accel QP, time-optimal, poses, guesses, the local solve;
* ``scp_arm.search`` — the global search over starts;
* ``scp_arm.solve`` — :func:`solve`: the method follows from the problem;
* ``scp_arm.outputs`` — report, figures (``scp_arm.outputs.plotting``, imported on demand
  only), convexity verdicts, bench and peers, the Pareto front, sweeps;
* ``scp_arm.cli`` — the ``scp-arm`` command.
"""

from typing import TYPE_CHECKING, Any

from .errors import AccuracyWarning, InvalidParameterError, MissingDependencyError, ScpArmError, UnsupportedProblemError
from .model.arm import Arm, IKResult, IKSolution
from .model.base import Manipulator
from .problem.definition import Constraints, ControlMode, JointBC, Objective, PoseBC, Problem
from .problem.presets import preset
from .problem.state_space import AccelModel, TorqueModel
from .results.closed_loop import Simulation, simulate
from .results.export import TrajectoryExport, replay
from .results.json_io import load
from .results.result import (
    Branch,
    Certificate,
    EnergyBound,
    Infeasibility,
    IterationRecord,
    Result,
    StartRecord,
    Status,
    Verification,
)
from .results.tracking import TrackingController
from .scp import SCPSettings
from .solve import solve, solve_accel, solve_ee_pose, solve_time, solve_torque

if TYPE_CHECKING:
    from .outputs.pareto import ParetoFront, pareto_front
    from .outputs.sweep import solve_many

#: names whose modules load on first use (a solve needs neither: start-up time)
_LAZY = {"ParetoFront": "outputs.pareto", "pareto_front": "outputs.pareto", "solve_many": "outputs.sweep"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__version__ = "0.1.0"

__all__ = [
    "AccelModel",
    "AccuracyWarning",
    "Arm",
    "Branch",
    "Certificate",
    "Constraints",
    "ControlMode",
    "EnergyBound",
    "IKResult",
    "IKSolution",
    "Infeasibility",
    "InvalidParameterError",
    "IterationRecord",
    "JointBC",
    "Manipulator",
    "MissingDependencyError",
    "Objective",
    "ParetoFront",
    "PoseBC",
    "Problem",
    "Result",
    "SCPSettings",
    "ScpArmError",
    "Simulation",
    "StartRecord",
    "Status",
    "TorqueModel",
    "TrackingController",
    "TrajectoryExport",
    "UnsupportedProblemError",
    "Verification",
    "load",
    "pareto_front",
    "preset",
    "replay",
    "simulate",
    "solve",
    "solve_accel",
    "solve_ee_pose",
    "solve_many",
    "solve_time",
    "solve_torque",
]
