"""The public names: everything a user imports from ``scp_arm`` is there (the wings moved modules
around it, issue 37), each wing's modules import, and the lazy names load what they say."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import scp_arm

PUBLIC = [
    "AccelModel", "AccuracyWarning", "Arm", "Branch", "Certificate", "Constraints", "ControlMode", "EnergyBound",
    "IKResult", "Manipulator",
    "IKSolution", "Infeasibility", "InvalidParameterError", "IterationRecord", "JointBC", "MissingDependencyError",
    "Objective", "ParetoFront", "PoseBC", "Problem", "Result", "SCPSettings", "ScpArmError", "Simulation",
    "StartRecord", "Status", "TorqueModel", "TrackingController", "TrajectoryExport", "replay",
    "UnsupportedProblemError", "Verification", "load",
    "pareto_front", "preset", "simulate", "solve", "solve_accel", "solve_ee_pose", "solve_many", "solve_time",
    "solve_torque",
]


def test_every_public_name_is_importable_from_the_package() -> None:
    assert sorted(scp_arm.__all__) == sorted(PUBLIC)
    for name in PUBLIC:
        obj = getattr(scp_arm, name)
        assert obj is not None, name
        exec(f"from scp_arm import {name}", {})


@pytest.mark.parametrize("wing", ["scp", "model", "problem", "results", "methods", "search", "outputs", "cli"])
def test_every_module_of_a_wing_imports_and_names_its_exports(wing: str) -> None:
    package = importlib.import_module(f"scp_arm.{wing}")
    modules = [m.name for m in pkgutil.iter_modules(package.__path__) if m.name != "__main__"]
    assert modules, wing
    for name in modules:
        module = importlib.import_module(f"scp_arm.{wing}.{name}")
        for export in getattr(module, "__all__", []):
            assert hasattr(module, export), f"scp_arm.{wing}.{name}.{export}"


def test_the_lazy_names_come_from_the_outputs_wing() -> None:
    assert scp_arm.solve_many.__module__ == "scp_arm.outputs.sweep"
    assert scp_arm.pareto_front.__module__ == "scp_arm.outputs.pareto"
    with pytest.raises(AttributeError, match="no attribute 'plotting'"):
        scp_arm.plotting  # noqa: B018 - the old flat module is gone, and says so
