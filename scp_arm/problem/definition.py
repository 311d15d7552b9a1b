"""What to solve: small frozen dataclasses, validated on construction (the problems: ``scp_arm/docs/problem.md``).

A :class:`Problem` is control mode × objective × boundary conditions × constraints
on a transcription grid (N intervals over a horizon T). The report's questions are
presets of it (:func:`preset`), not separate programs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from enum import Enum
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..model.arm import Arm, wrap_angle
from ..model.base import Manipulator
from ..model.base import _as_float as _finite
from .state_space import AccelModel, StateSpaceModel, TorqueModel
from .transcription import RK4, LinearStep

__all__ = [
    "DEFAULT_FLOW_TOL",
    "BoundaryCondition",
    "Constraints",
    "ControlMode",
    "JointBC",
    "Objective",
    "PoseBC",
    "Problem",
    "bang_bang_time",
]

#: the default accuracy of the transcription under torque control: the exact flow from each node
#: under its held torque lands within this of the next node [max-norm of the state]
DEFAULT_FLOW_TOL = 1e-6
#: numerical slack for checks of boundary conditions against bounds [rad or m]
BC_TOL = 1e-12
#: the ranges the solvers are built for; outside them numbers overflow, or a solve cannot finish
#: (N: memory and time grow linearly, ≈ 2.5 kB and 1 ms per interval and SCP iteration)
RANGES = {"T": (1e-6, 1e6, "s"), "N": (2, 100_000, "intervals"), "substeps": (1, 1000, "RK4 steps per interval"),
          "angle": (-1e3, 1e3, "rad"), "velocity": (-1e6, 1e6, "rad/s"), "amax": (1e-9, 1e12, "rad/s²"),
          "tau_max": (1e-9, 1e12, "N·m"), "vmax": (1e-9, 1e12, "rad/s"), "position": (-1e6, 1e6, "m"),
          "ground_margin": (0.0, 1e4, "m")}


def _in_range(name: str, value: float, kind: str) -> float:
    lo, hi, unit = RANGES[kind]
    if not lo <= value <= hi:
        raise InvalidParameterError(name, value, f"must be in [{lo:g}, {hi:g}] [{unit}]")
    return value


class ControlMode(str, Enum):
    """What the control u is: joint accelerations θ̈ or joint torques τ."""

    ACCEL = "accel"
    TORQUE = "torque"


class Objective(str, Enum):
    """ENERGY: J = (1/T) Σ h‖u_k‖² (mean-square effort). TIME: J = T."""

    ENERGY = "energy"
    TIME = "time"


def _pair(name: str, value: Any, *, positive: bool = False, scalar: bool = True,
          kind: str | None = None) -> tuple[float, float]:
    """Two finite numbers (one per joint); with ``scalar`` one number stands for both; each in
    the range ``RANGES[kind]`` when given."""
    arr = np.atleast_1d(np.asarray(value, dtype=object))
    if arr.shape == (1,) and scalar:
        arr = np.repeat(arr, 2)
    if arr.shape != (2,):
        raise InvalidParameterError(name, value, "must be one number or two numbers (one per joint)" if scalar
                                    else "must be two numbers (one per joint)")
    out = []
    for v in arr:
        try:
            if isinstance(v, (str, bytes, bool, np.bool_)):
                raise TypeError(type(v).__name__)
            f = float(v)
        except (TypeError, ValueError):
            raise InvalidParameterError(name, value, f"must be finite numbers (given a {type(v).__name__})") from None
        if not math.isfinite(f) or (positive and not f > 0):
            raise InvalidParameterError(
                name, value, "must be finite numbers > 0" if positive else "must be finite numbers")
        if kind is not None:
            lo, hi, unit = RANGES[kind]
            if not lo <= f <= hi:
                raise InvalidParameterError(name, value, f"must be numbers in [{lo:g}, {hi:g}] [{unit}]")
        out.append(f)
    return out[0], out[1]


@dataclass(frozen=True)
class JointBC:
    """A boundary condition in joint space: θ [rad] and θ̇ [rad/s] (rest by default)."""

    theta: tuple[float, float]
    dtheta: tuple[float, float] = (0.0, 0.0)
    label: str = "theta"

    def __post_init__(self) -> None:
        object.__setattr__(self, "theta", _pair(self.label, self.theta, scalar=False, kind="angle"))
        object.__setattr__(self, "dtheta", _pair(f"d{self.label}", self.dtheta, scalar=False, kind="velocity"))

    @property
    def state(self) -> np.ndarray:
        """[θ1, θ2, θ̇1, θ̇2], shape (4,)."""
        return np.array(self.theta + self.dtheta)


@dataclass(frozen=True)
class PoseBC:
    """A boundary condition on the end-effector pose: x, y [m], yaw [rad] or None (free).

    Joint velocities are θ̇ = ``dtheta`` (rest by default).
    """

    x: float
    y: float
    yaw: float | None = None
    dtheta: tuple[float, float] = (0.0, 0.0)
    label: str = "pose"

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", _in_range(f"{self.label}.x", _finite(f"{self.label}.x", self.x), "position"))
        object.__setattr__(self, "y", _in_range(f"{self.label}.y", _finite(f"{self.label}.y", self.y), "position"))
        if self.yaw is not None:
            yaw = _in_range(f"{self.label}.yaw", _finite(f"{self.label}.yaw", self.yaw), "angle")
            object.__setattr__(self, "yaw", float(wrap_angle(yaw)))
        object.__setattr__(self, "dtheta", _pair(f"{self.label}.dtheta", self.dtheta, kind="velocity"))


BoundaryCondition = JointBC | PoseBC


#: a bound on both joints: one value for both, or one per joint
Limit = float | tuple[float, float]


@dataclass(frozen=True, init=False)
class Constraints:
    """Path constraints, each enforced at every node.

    theta2_margin — self-collision: −π + margin ≤ θ2 ≤ π − margin [rad], margin in [0, π); None: off;
    theta1_limits, theta2_limits — joint limits lo ≤ θ_i ≤ hi [rad] (asymmetric; None: off; θ2's are
    intersected with the self-collision bounds);
    ground — elbow and end effector at y ≥ ground_margin [m] (nonconvex);
    amax — |θ̈_i| ≤ amax_i [rad/s²] (one value for both joints, or two); None: off;
    tau_max — |τ_i| ≤ tau_max_i [N·m]; None: off;
    vmax — |θ̇_i| ≤ vmax_i [rad/s]; None: off.
    """

    theta2_margin: float | None = 0.1
    ground: bool = False
    ground_margin: float = 0.0
    amax: tuple[float, float] | None = None
    tau_max: tuple[float, float] | None = None
    vmax: tuple[float, float] | None = None
    theta1_limits: tuple[float, float] | None = None
    theta2_limits: tuple[float, float] | None = None

    def __init__(self, theta2_margin: float | None = 0.1, ground: bool = False, ground_margin: float = 0.0,
                 amax: Limit | None = None, tau_max: Limit | None = None, vmax: Limit | None = None,
                 theta1_limits: tuple[float, float] | None = None,
                 theta2_limits: tuple[float, float] | None = None) -> None:
        for name, value in (("theta2_margin", theta2_margin), ("ground", ground), ("ground_margin", ground_margin),
                            ("amax", amax), ("tau_max", tau_max), ("vmax", vmax), ("theta1_limits", theta1_limits),
                            ("theta2_limits", theta2_limits)):
            object.__setattr__(self, name, value)
        self.__post_init__()

    def __post_init__(self) -> None:
        if self.theta2_margin is not None:
            m = _finite("theta2_margin", self.theta2_margin)
            if not 0.0 <= m < math.pi:
                raise InvalidParameterError("theta2_margin", m, "must be in [0, π)")
            object.__setattr__(self, "theta2_margin", m)
        gm = _finite("ground_margin", self.ground_margin)
        if gm < 0.0:
            raise InvalidParameterError("ground_margin", gm, "must be >= 0 [m]")
        object.__setattr__(self, "ground_margin", _in_range("ground_margin", gm, "ground_margin"))
        if not isinstance(self.ground, (bool, np.bool_)):
            raise InvalidParameterError("ground", self.ground, "must be True or False")
        object.__setattr__(self, "ground", bool(self.ground))
        for name in ("amax", "tau_max", "vmax"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _pair(name, v, positive=True, kind=name))
        for name in ("theta1_limits", "theta2_limits"):
            v = getattr(self, name)
            if v is not None:
                lo, hi = _pair(name, v, scalar=False, kind="angle")
                if not lo < hi:
                    raise InvalidParameterError(name, v, "must be (lo, hi) with lo < hi [rad]")
                object.__setattr__(self, name, (lo, hi))
        b2 = self.theta2_bounds
        if b2 is not None and not b2[0] < b2[1]:
            raise InvalidParameterError("theta2_limits", self.theta2_limits, f"leave no room within the "
                                        f"self-collision bounds of theta2_margin = {self.theta2_margin:g}")

    @property
    def ground_height(self) -> float | None:
        """The height [m] the elbow and end effector must stay above, None without the ground."""
        return self.ground_margin if self.ground else None

    @property
    def theta2_bounds(self) -> tuple[float, float] | None:
        """(lower, upper) bound on θ2 [rad] or None: the self-collision bounds and the joint limits together."""
        margin = None if self.theta2_margin is None else (-math.pi + self.theta2_margin, math.pi - self.theta2_margin)
        if self.theta2_limits is None:
            return margin
        if margin is None:
            return self.theta2_limits
        return (max(margin[0], self.theta2_limits[0]), min(margin[1], self.theta2_limits[1]))

    @property
    def theta1_bounds(self) -> tuple[float, float] | None:
        """(lower, upper) bound on θ1 [rad] or None (the joint limits)."""
        return self.theta1_limits

    @property
    def angle_bounds(self) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        """Per joint, (lower, upper) [rad] or None."""
        return self.theta1_bounds, self.theta2_bounds


@dataclass(frozen=True)
class Problem:
    """One optimal-control problem on a uniform grid of N intervals over T seconds.

    For ``objective = TIME`` the final time is free and ``T`` is its initial guess.

    Under torque control the problem is N held torques under the arm's exact flow. With
    ``flow_tol`` (default 1e-6, max-norm of the state) each interval is integrated by as many RK4
    substeps as its error estimate asks for, so that the exact flow from every node lands within
    ``flow_tol`` of the next node; ``substeps`` is then where the error control starts (one count,
    or one per interval: the grid a solve chose, in ``result.problem``). With ``flow_tol=None``
    the transcription is the raw grid of ``substeps`` RK4 steps per interval (what Rockit's
    ``MultipleShooting(N, M=substeps, intg='rk')`` solves). Acceleration control is exact either way.
    """

    name: str = "accel"
    arm: Manipulator = field(default_factory=Arm)
    control: ControlMode = ControlMode.ACCEL
    objective: Objective = Objective.ENERGY
    start: BoundaryCondition = field(default_factory=lambda: JointBC((0.1, 0.5), label="theta0"))
    goal: BoundaryCondition = field(default_factory=lambda: JointBC((1.0, 1.9), label="thetaf"))
    T: float = 2.0
    N: int = 100
    constraints: Constraints = field(default_factory=Constraints)
    substeps: int | tuple[int, ...] = 1
    flow_tol: float | None = DEFAULT_FLOW_TOL

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise InvalidParameterError("name", self.name, "must be a string")
        if not isinstance(self.arm, Manipulator):
            raise InvalidParameterError("arm", self.arm, "must be an Arm (or a scp_arm.Manipulator of your own)")
        if not isinstance(self.constraints, Constraints):
            raise InvalidParameterError("constraints", self.constraints, "must be a Constraints")
        object.__setattr__(self, "control", _enum(ControlMode, "control", self.control))
        object.__setattr__(self, "objective", _enum(Objective, "objective", self.objective))
        if self.control is ControlMode.ACCEL and not self.arm.fully_actuated:
            raise InvalidParameterError(
                "control", "accel", f"needs both joints driven, and the arm drives {_driven(self.arm)} only: "
                "acceleration control would prescribe an undriven joint's motion (use control='torque')")
        if isinstance(self.N, bool) or not isinstance(self.N, (int, np.integer)) or self.N < 2:
            raise InvalidParameterError("N", self.N, "must be an integer >= 2")
        object.__setattr__(self, "N", int(_in_range("N", int(self.N), "N")))
        t = _finite("T", self.T)
        if t <= 0.0:
            raise InvalidParameterError("T", self.T, "must be a finite number > 0 [s]")
        object.__setattr__(self, "T", _in_range("T", t, "T"))
        object.__setattr__(self, "substeps", _substeps(self.substeps, self.N))
        if self.flow_tol is not None:
            tol = _finite("flow_tol", self.flow_tol)
            if not 0.0 < tol < 1.0:
                raise InvalidParameterError("flow_tol", self.flow_tol, "must be a number in (0, 1) [state units] "
                                            "or None (the raw grid of substeps RK4 steps)")
            object.__setattr__(self, "flow_tol", tol)
        for bc, which in ((self.start, "start"), (self.goal, "goal")):
            if not isinstance(bc, (JointBC, PoseBC)):
                raise InvalidParameterError(which, bc, "must be a JointBC or a PoseBC")
            if isinstance(bc, JointBC):
                self._check_joint_bc(bc)
            elif self.constraints.ground and bc.y < self.constraints.ground_margin - BC_TOL:
                raise InvalidParameterError(
                    bc.label, (bc.x, bc.y, bc.yaw),
                    f"puts the end effector at y = {bc.y:.6g} m, below the ground constraint "
                    f"y >= {self.constraints.ground_margin:g} m (in every IK configuration)")
            self._check_bc_velocity(bc)
        self._check_rest_to_rest_time()
        if self.free_time and self.constraints.amax is None and self.constraints.tau_max is None:
            raise InvalidParameterError(
                "objective", "time", "a time-optimal problem needs a bound on the control: set amax or tau_max")
        if (self.free_time and isinstance(self.start, JointBC) and isinstance(self.goal, JointBC)
                and np.allclose(self.start.state, self.goal.state, rtol=0.0, atol=1e-12)):
            raise InvalidParameterError(
                "thetaf", self.goal.theta, "equals the start at rest: the minimum time is 0, nothing to optimise")

    # --------------------------------------------------------------- derived data
    @property
    def h(self) -> float:
        """Interval length T/N [s]."""
        return self.T / self.N

    @property
    def model(self) -> StateSpaceModel:
        """The continuous-time model of the control mode."""
        if self.control is ControlMode.ACCEL:
            return AccelModel(self.arm)
        return TorqueModel(self.arm)

    @property
    def free_time(self) -> bool:
        """Is the final time a decision variable (objective TIME)? The one test used everywhere."""
        return self.objective is Objective.TIME

    @property
    def joint_space(self) -> bool:
        """True when both boundary conditions are given in joint space."""
        return isinstance(self.start, JointBC) and isinstance(self.goal, JointBC)

    def step(self, h: float | None = None) -> LinearStep | RK4:
        """The discrete map x_{k+1} = F(x_k, u_k) of the transcription (``scp_arm/docs/problem.md``):
        exact ZOH for acceleration control, ``substeps`` RK4 steps for torque control."""
        h = self.h if h is None else h
        if self.control is ControlMode.ACCEL:
            return LinearStep.of(self.model, h)
        return RK4(self.model, h, self.substeps)

    def nonconvex_parts(self) -> list[str]:
        """The parts of the problem that are not convex in (x, u), by structure."""
        parts = []
        if self.control is ControlMode.TORQUE:
            parts.append("dynamics: nonlinear equality x_{k+1} = F(x_k, τ_k)")
        if self.free_time:
            parts.append("free final time: h·u and h·x bilinear in the discrete dynamics")
        if self.constraints.ground:
            parts.append("ground: y_elbow(θ), y_ee(θ) ≥ margin (sine constraints)")
        if self.control is ControlMode.ACCEL and self.constraints.tau_max is not None:
            parts.append("torque limits under acceleration control: τ = M(θ)θ̈ + c + g")
        if self.control is ControlMode.TORQUE and self.constraints.amax is not None:
            parts.append("acceleration limits under torque control: θ̈ = M⁻¹(τ − c − g)")
        if not self.joint_space:
            parts.append("end-effector pose boundary conditions (nonlinear equalities)")
        return parts

    @property
    def resolved(self) -> bool:
        """Is the transcription accuracy-controlled (torque control with a ``flow_tol``)? Then the
        substeps per interval follow the error estimate and the gate checks the exact flow."""
        return self.control is ControlMode.TORQUE and self.flow_tol is not None

    @property
    def max_substeps(self) -> int:
        """The largest substep count of any interval."""
        return max(self.substeps) if isinstance(self.substeps, tuple) else self.substeps

    @property
    def substep_counts(self) -> tuple[int, ...]:
        """The substep count of each of the N intervals."""
        return self.substeps if isinstance(self.substeps, tuple) else (self.substeps,) * self.N

    def to_dict(self) -> dict[str, Any]:
        """The problem's fields as plain data (``dataclasses.asdict``, the arm by its own
        :meth:`~scp_arm.model.base.Manipulator.to_dict`)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out = {k: (v if k == "arm" or not is_dataclass(v) else asdict(v))  # type: ignore[arg-type]
               for k, v in out.items()}
        out["arm"] = self.arm.to_dict()
        return out

    def replace(self, **changes: Any) -> Problem:
        """A copy with fields changed (validated again). A per-interval ``substeps`` does not
        survive a change of N: unless given, the new grid takes its largest count everywhere."""
        if "N" in changes and "substeps" not in changes and isinstance(self.substeps, tuple):
            changes["substeps"] = self.max_substeps
        return replace(self, **changes)

    # ----------------------------------------------------------------- validation
    def _check_joint_bc(self, bc: JointBC) -> None:
        c = self.constraints
        bounds = c.theta2_bounds
        if bounds is not None and not (bounds[0] - BC_TOL <= bc.theta[1] <= bounds[1] + BC_TOL):
            what = (f"self-collision bounds [{bounds[0]:.6g}, {bounds[1]:.6g}] rad (theta2_margin = "
                    f"{c.theta2_margin:g})" if c.theta2_limits is None else
                    f"bounds [{bounds[0]:.6g}, {bounds[1]:.6g}] rad (theta2_limits and theta2_margin)")
            raise InvalidParameterError(bc.label, bc.theta, f"θ2 = {bc.theta[1]:.6g} lies outside the {what}")
        b1 = c.theta1_bounds
        if b1 is not None and not (b1[0] - BC_TOL <= bc.theta[0] <= b1[1] + BC_TOL):
            raise InvalidParameterError(bc.label, bc.theta, f"θ1 = {bc.theta[0]:.6g} lies outside the joint limits "
                                        f"theta1_limits = [{b1[0]:.6g}, {b1[1]:.6g}] rad")
        if c.ground:
            y_elbow = float(self.arm.elbow_position(bc.theta)[1])
            y_ee = float(self.arm.ee_position(bc.theta)[1])
            low = min(y_elbow, y_ee)
            if low < c.ground_margin - BC_TOL:
                raise InvalidParameterError(
                    bc.label, bc.theta,
                    f"puts the {'elbow' if y_elbow <= y_ee else 'end effector'} at y = {low:.6g} m, "
                    f"below the ground constraint y >= {c.ground_margin:g} m")

    def _check_bc_velocity(self, bc: BoundaryCondition) -> None:
        vmax = self.constraints.vmax
        if vmax is None:
            return
        for i in range(2):
            if abs(bc.dtheta[i]) > vmax[i] + BC_TOL:
                raise InvalidParameterError(
                    f"{bc.label} velocity", bc.dtheta, f"|θ̇{i + 1}| must be <= vmax = {vmax[i]:g} rad/s")

    def _check_rest_to_rest_time(self) -> None:
        """With |θ̈_i| ≤ amax under acceleration control, rest to rest over Δθ_i needs
        T ≥ 2√(|Δθ_i|/amax_i) (bang-bang); a fixed T shorter than that is contradictory."""
        c = self.constraints
        if (c.amax is None or self.control is not ControlMode.ACCEL or self.objective is not Objective.ENERGY
                or not self.joint_space):
            return
        assert isinstance(self.start, JointBC) and isinstance(self.goal, JointBC)
        if any(self.start.dtheta) or any(self.goal.dtheta):
            return
        delta = np.subtract(self.goal.theta, self.start.theta)
        t_min = bang_bang_time(self.start, self.goal, c.amax)
        if self.T < t_min * (1.0 - 1e-12):
            raise InvalidParameterError(
                "T", self.T,
                f"rest to rest over Δθ = [{delta[0]:.6g}, {delta[1]:.6g}] rad with |θ̈| <= amax "
                f"needs T >= {t_min:.9g} s")


def _substeps(value: Any, n: int) -> int | tuple[int, ...]:
    """``substeps`` validated: one integer in RANGES, or N of them (one per interval; all equal: one)."""
    if isinstance(value, (tuple, list, np.ndarray)):
        counts = list(value)
        if len(counts) != n:
            raise InvalidParameterError("substeps", f"{len(counts)} counts", f"must be one integer or N = {n} of them")
        out = tuple(_substeps(c, n) for c in counts)
        return out[0] if len(set(out)) == 1 else out  # type: ignore[return-value]
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InvalidParameterError("substeps", value, "must be an integer >= 1 (or one per interval)")
    return int(_in_range("substeps", int(value), "substeps"))


def bang_bang_time(start: JointBC, goal: JointBC, amax: tuple[float, float]) -> float:
    """max_i 2√(|Δθ_i|/amax_i) [s]: the shortest rest-to-rest move with |θ̈_i| ≤ amax_i, joint by
    joint (bang-bang is time-optimal for a double integrator)."""
    delta = np.abs(np.subtract(goal.theta, start.theta))
    return float(np.max(2.0 * np.sqrt(delta / np.asarray(amax))))


def _driven(arm: Manipulator) -> str:
    """'the shoulder' or 'the elbow': the driven joint of an underactuated arm."""
    return "the shoulder" if arm.actuated[0] else "the elbow"


def _enum(kind: type[Enum], name: str, value: Any) -> Any:
    try:
        return kind(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in kind)  # type: ignore[attr-defined]
        raise InvalidParameterError(name, value, f"must be one of {allowed}") from None
