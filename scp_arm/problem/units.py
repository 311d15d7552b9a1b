"""The units the solvers measure torques in: the same problem for every mass scale.

Scaling both masses by k scales every torque by k and an energy J = mean ‖τ‖² by k²; the
motions are the same. The engine's and the search's tolerances, floors and penalties are tuned
for arms whose characteristic torque (:func:`characteristic_torque`) is within
:data:`TUNED_TORQUE` N·m, where the default arm (24 N·m) sits. A problem outside that range is
solved in a torque unit of 2^p N·m that brings it to the range's geometric centre: masses and
torque limits divided by the unit — exact in floating point, a power of two — the torques the
solver returns multiplied by it. Within the range the unit is 1 and nothing changes.
"""

from __future__ import annotations

import math
from dataclasses import replace

from ..model.arm import ARM_RANGES
from ..model.base import Manipulator
from .definition import ControlMode, Objective, Problem

__all__ = ["TUNED_TORQUE", "characteristic_torque", "control_unit", "cost_unit", "in_torque_unit", "torque_unit"]

#: [N·m] the characteristic torques the solvers' constants are tuned for (measured: the default
#: arm with both masses scaled by 0.01 … 1000 reproduces J·k² to 1e-10 with one local solve)
TUNED_TORQUE = (1.0, 1000.0)


def characteristic_torque(arm: Manipulator) -> float:
    """|g_1| of the outstretched arm plus M_11 × 1 rad/s² [N·m]: proportional to the masses
    (and nonzero without gravity)."""
    return abs(float(arm.gravity((0.0, 0.0))[0])) + float(arm.mass_matrix((0.0, 0.0))[0, 0])


def torque_unit(problem: Problem) -> float:
    """The torque unit [N·m] the solvers work in for ``problem``: 1 while its arm's characteristic
    torque is within :data:`TUNED_TORQUE`, else the power of two nearest to bringing it to the
    range's geometric centre. Problems without torques (acceleration control, no torque limit): 1."""
    if problem.control is not ControlMode.TORQUE and problem.constraints.tau_max is None:
        return 1.0
    tau = characteristic_torque(problem.arm)
    lo, hi = TUNED_TORQUE
    if lo <= tau <= hi:
        return 1.0
    power = round(math.log2(tau / math.sqrt(lo * hi)))
    # the masses stay within the arm's ranges (a lopsided arm keeps part of its scale)
    m_lo, m_hi = ARM_RANGES["m1"][0], ARM_RANGES["m1"][1]
    if problem.arm.scaled(1.0) is None:  # a model that cannot be rescaled: N·m
        return 1.0
    masses = _masses(problem.arm)
    power = min(power, math.floor(math.log2(min(masses) / m_lo)))
    power = max(power, math.ceil(math.log2(max(masses) / m_hi)))
    return 2.0**power


def _masses(arm: Manipulator) -> tuple[float, ...]:
    """The arm's link masses (those the ranges bound), where it has them."""
    return tuple(float(getattr(arm, n)) for n in ("m1", "m2") if hasattr(arm, n)) or (1.0,)


def in_torque_unit(problem: Problem, unit: float) -> Problem:
    """``problem`` with torques measured in ``unit`` N·m: the arm's masses, inertias, damping and
    armature and the torque limits divided by it (every torque of the motions divided by it, the motions the same)."""
    if unit == 1.0:
        return problem
    arm = problem.arm.scaled(1.0 / unit)
    assert arm is not None
    c = problem.constraints
    if c.tau_max is not None:
        c = replace(c, tau_max=(c.tau_max[0] / unit, c.tau_max[1] / unit))
    return problem.replace(arm=arm, constraints=c)


def control_unit(problem: Problem, unit: float) -> float:
    """The factor from the solver's controls to the problem's: ``unit`` under torque control,
    1 under acceleration control (θ̈ does not scale with the masses)."""
    return unit if problem.control is ControlMode.TORQUE else 1.0


def cost_unit(problem: Problem) -> float:
    """The factor from the solver's objective to the problem's: the control unit squared for an
    energy objective (J = mean ‖u‖²), 1 for minimum time."""
    if problem.objective is not Objective.ENERGY:
        return 1.0
    return control_unit(problem, torque_unit(problem)) ** 2
