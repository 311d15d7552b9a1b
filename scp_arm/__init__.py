"""scp_arm — optimal control of a planar 2R arm by convex optimisation.

The accel problem is one convex QP; nonconvex problems are solved by sequential
convex programming. Plotting (``scp_arm.plotting``) is imported on demand only.
"""

from typing import TYPE_CHECKING, Any

from .errors import InvalidParameterError, ScpArmError, UnsupportedProblemError
from .model import AccelModel, Arm, IKResult, IKSolution, TorqueModel
from .presets import preset
from .problem import Constraints, ControlMode, JointBC, Objective, PoseBC, Problem
from .result import Branch, Certificate, Infeasibility, IterationRecord, Result, StartRecord, Status, Verification
from .scp import SCPSettings
from .solve import solve, solve_accel, solve_ee_pose, solve_time, solve_torque

if TYPE_CHECKING:
    from .pareto import ParetoFront, pareto_front
    from .sweep import solve_many

#: names whose modules load on first use (a solve needs neither: start-up time, issue 11)
_LAZY = {"ParetoFront": "pareto", "pareto_front": "pareto", "solve_many": "sweep"}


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
    "Arm",
    "Branch",
    "Certificate",
    "Constraints",
    "ControlMode",
    "IKResult",
    "IKSolution",
    "Infeasibility",
    "InvalidParameterError",
    "IterationRecord",
    "JointBC",
    "Objective",
    "ParetoFront",
    "PoseBC",
    "Problem",
    "Result",
    "SCPSettings",
    "ScpArmError",
    "StartRecord",
    "Status",
    "TorqueModel",
    "UnsupportedProblemError",
    "Verification",
    "pareto_front",
    "preset",
    "solve",
    "solve_accel",
    "solve_ee_pose",
    "solve_many",
    "solve_time",
    "solve_torque",
]
