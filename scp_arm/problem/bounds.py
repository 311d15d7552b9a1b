"""Lower bounds on a problem's optimum that follow from mechanics alone (no solve): certificates of
how far an answer can be from the global optimum.

Damped rest-to-rest moves under torque control (SPEC §1b): the work of the driven joints is the rise
in potential energy plus what the damping dissipates, ∫ τᵀθ̇ dt = ΔV + ∫ Σ b_i θ̇_i² dt ≥ ΔV + b S with
b the smallest damping of a driven joint and S = ∫ Σ_driven θ̇_i² dt; by Cauchy–Schwarz
∫ τᵀθ̇ dt ≤ (∫ ‖τ‖² dt · S)^½. So (∫‖τ‖² · S)^½ ≥ ΔV + b S for every S > 0, whose least right side over
S is at S = ΔV/b: ∫ ‖τ‖² dt ≥ 4 b ΔV (ΔV > 0), and the mean-square effort J = (1/T) ∫ ‖τ‖² dt ≥ 4 b ΔV / T.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .definition import ControlMode, JointBC, Objective, Problem

__all__ = ["EnergyBoundValue", "energy_lower_bound"]


@dataclass(frozen=True)
class EnergyBoundValue:
    """J ≥ ``value`` [N²·m²] for every motion of the problem, with its reason."""

    value: float
    justification: str


def energy_lower_bound(problem: Problem) -> EnergyBoundValue | None:
    """The damping bound J ≥ 4 b ΔV / T (module docstring).

    Parameters
    ----------
    problem : Problem
        Any problem; the bound applies under torque control, the energy objective over a fixed T,
        joint-space ends at rest, a potential rise ΔV > 0 and damping b > 0 on every driven joint.

    Returns
    -------
    EnergyBoundValue or None
        The bound on J [N²·m²] with its justification, or None where it does not apply."""
    a, z = problem.start, problem.goal
    if (problem.control is not ControlMode.TORQUE or problem.objective is not Objective.ENERGY
            or not isinstance(a, JointBC) or not isinstance(z, JointBC) or any(a.dtheta) or any(z.dtheta)):
        return None
    arm = problem.arm
    damping = [getattr(arm, f"b{i + 1}", 0.0) for i in range(2) if arm.actuated[i]]
    b = float(min(damping))
    dv = float(arm.potential(np.asarray(z.theta)) - arm.potential(np.asarray(a.theta)))
    if not (b > 0.0 and dv > 0.0):
        return None
    value = 4.0 * b * dv / problem.T
    return EnergyBoundValue(value, f"damping bound 4 b ΔV / T with b = {b:g} N·m·s (the least damping of a "
                                   f"driven joint), ΔV = {dv:.6g} J, T = {problem.T:g} s: every rest-to-rest motion "
                                   "dissipates at least that much effort")
