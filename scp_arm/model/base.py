"""What the library asks of a two-link planar model, and what it derives from it once, generically.

A :class:`Manipulator` gives (the protocol; every other layer talks to it and to nothing else):

* the link lengths ``l1``, ``l2`` [m] and the kinematics of the points the constraints watch
  (elbow, end effector, a point along a link) with their Jacobians — written here once, for every
  planar 2R chain;
* the mass matrix M(θ) [kg·m²] and the bias h(θ, θ̇) = c(θ, θ̇) + g(θ) + friction(θ̇) [N·m];
* the inverse dynamics ID(θ, θ̇, θ̈) = M(θ)θ̈ + h(θ, θ̇) with its exact first and second derivatives;
* the input map B = diag(actuated): M θ̈ + h = B τ, τ_i ≡ 0 on a joint that is not driven;
* the potential energy V(θ) [J].

Forward dynamics θ̈ = M⁻¹(Bτ − h), its Jacobians and its Hessians follow here from those by the
implicit-function identities (θ̈ solves ID(θ, θ̇, θ̈) = Bτ): ∂θ̈/∂(θ, θ̇) = −M⁻¹ ∂ID/∂(θ, θ̇),
∂θ̈/∂τ = M⁻¹B, ∇²(wᵀθ̈) = −Wᵀ ∇²(yᵀID) W with y = M⁻¹w. A user's own model subclasses
:class:`Manipulator`, implements the abstract methods and runs through ``solve`` unchanged;
:class:`~scp_arm.model.arm.Arm` (the rigid two-link arm) overrides the derived methods with closed forms.

Notation, fixed once for the package: ``theta`` joint angles [θ1, θ2] [rad] ``(..., 2)``; ``x`` the
state [θ1, θ2, θ̇1, θ̇2] ``(..., 4)``; ``u`` the control ``(..., 2)``: θ̈ [rad/s²] under acceleration
control, τ [N·m] under torque control; leading dimensions ``...`` broadcast. Gravity acts along −y,
joint 1 sits at the origin, θ2 is measured relative to link 1.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidParameterError

Array = NDArray[np.float64]

__all__ = ["ACTUATION", "Array", "IKResult", "IKSolution", "Manipulator", "actuation", "wrap_angle"]

#: the names of the input maps: which joints a motor drives
ACTUATION = {"both": (True, True), "shoulder": (True, False), "elbow": (False, True)}


def wrap_angle(a: ArrayLike) -> Array:
    """Wrap angles [rad] to the interval (−π, π]."""
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def _as_float(name: str, value: Any) -> float:
    """``value`` as a finite float (numpy scalars accepted; strings and booleans refused)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise InvalidParameterError(name, value, "must be a finite number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(name, value, "must be a finite number") from None
    if not math.isfinite(v):
        raise InvalidParameterError(name, value, "must be a finite number")
    return v


def actuation(value: Any) -> tuple[bool, bool]:
    """An input map as (shoulder driven, elbow driven): a name of :data:`ACTUATION` or two booleans;
    at least one joint driven."""
    if isinstance(value, str):
        if value not in ACTUATION:
            raise InvalidParameterError("actuated", value, f"must be one of {', '.join(map(repr, ACTUATION))}")
        return ACTUATION[value]
    try:
        pair = tuple(value)
    except TypeError:
        raise InvalidParameterError("actuated", value, "must be 'both', 'shoulder', 'elbow' or two booleans") from None
    if len(pair) != 2 or not all(isinstance(v, (bool, np.bool_)) for v in pair):
        raise InvalidParameterError("actuated", value, "must be 'both', 'shoulder', 'elbow' or two booleans")
    out = (bool(pair[0]), bool(pair[1]))
    if not any(out):
        raise InvalidParameterError("actuated", value, "must drive at least one joint")
    return out


def actuation_name(pair: tuple[bool, bool]) -> str:
    """The name of an input map (:data:`ACTUATION`)."""
    return next(name for name, p in ACTUATION.items() if p == pair)


@dataclass(frozen=True)
class IKSolution:
    """One inverse-kinematics branch: joint angles [rad] and the yaw [rad] they give."""

    theta: tuple[float, float]
    yaw: float
    elbow: str  # "up" (θ2 > 0), "down" (θ2 < 0) or "straight"/"folded" on the boundary


@dataclass(frozen=True)
class IKResult:
    """All inverse-kinematics branches for an end-effector position.

    ``solutions`` holds 0 (unreachable), 1 (on the workspace boundary) or 2 branches.
    ``distance`` is the distance [m] from the position to the workspace annulus
    (0 when reachable).
    """

    solutions: tuple[IKSolution, ...]
    distance: float

    @property
    def reachable(self) -> bool:
        return len(self.solutions) > 0


class Manipulator(ABC):
    """A planar two-link, two-revolute-joint model (the protocol; see the module docstring).

    Subclasses set ``l1``, ``l2`` [m] and ``actuated`` (shoulder, elbow driven) and implement
    :meth:`mass_matrix`, :meth:`bias`, :meth:`inverse_dynamics_jacobian`,
    :meth:`inverse_dynamics_hessian` and :meth:`potential`; they must be hashable and immutable
    (a frozen dataclass is). :meth:`scaled` (every mass-like parameter divided by a factor) is
    optional: it lets the solvers work in a torque unit that suits the arm.
    """

    l1: float
    l2: float
    actuated: tuple[bool, bool] = (True, True)

    # ------------------------------------------------------------------ the protocol
    @abstractmethod
    def mass_matrix(self, theta: ArrayLike) -> Array:
        """M(θ) [kg·m²], ``(..., 2, 2)``, symmetric positive definite."""

    @abstractmethod
    def bias(self, theta: ArrayLike, dtheta: ArrayLike) -> Array:
        """h(θ, θ̇) = c(θ, θ̇) + g(θ) + friction(θ̇) [N·m], ``(..., 2)``: ID at θ̈ = 0."""

    @abstractmethod
    def inverse_dynamics_jacobian(self, theta: ArrayLike, dtheta: ArrayLike,
                                  ddtheta: ArrayLike) -> tuple[Array, Array]:
        """(ID ``(..., 2)``, ∂ID/∂(θ1, θ2, θ̇1, θ̇2, θ̈1, θ̈2) ``(..., 2, 6)``), exact."""

    @abstractmethod
    def inverse_dynamics_hessian(self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike,
                                 w: ArrayLike) -> Array:
        """∇²(wᵀID) over (θ1, θ2, θ̇1, θ̇2, θ̈1, θ̈2), ``(..., 6, 6)``, for weights w ``(..., 2)``, exact."""

    @abstractmethod
    def potential(self, theta: ArrayLike) -> Array:
        """Potential energy V(θ) [J], ``(...)`` (its gradient is the gravity torque g(θ))."""

    def scaled(self, factor: float) -> Manipulator | None:
        """The same model with every mass-like parameter (masses, inertias, damping, armature)
        multiplied by ``factor`` — every torque of every motion scales by it — or None when the model
        cannot say (the solvers then work in N·m)."""
        return None

    def to_dict(self) -> dict[str, Any]:
        """The model's parameters for a result's JSON (a user model: its class name only)."""
        return {"kind": "custom", "class": f"{type(self).__module__}.{type(self).__qualname__}"}

    def describe(self) -> str:
        """One line naming the model and its parameters."""
        return f"{type(self).__qualname__} (l1 = {self.l1:g} m, l2 = {self.l2:g} m)"

    def with_actuation(self, actuated: Any) -> Manipulator:
        """The same model with another input map (``"both"``, ``"shoulder"``, ``"elbow"`` or two booleans):
        e.g. a fully driven twin of an acrobot, whose paths the guesses plan under acceleration control."""
        import copy

        twin = copy.copy(self)
        object.__setattr__(twin, "actuated", actuation(actuated))
        return twin

    # ------------------------------------------------------------------ input map
    @property
    def fully_actuated(self) -> bool:
        """Are both joints driven?"""
        return all(self.actuated)

    @property
    def input_matrix(self) -> Array:
        """B = diag(actuated), ``(2, 2)``: the generalised forces are B τ."""
        return np.diag(np.asarray(self.actuated, dtype=float))

    # ------------------------------------------------------------------ kinematics
    def transforms(self, theta: ArrayLike) -> tuple[Array, Array, Array]:
        """SE(2) homogeneous transforms 0T1, 1T2 and 0T2 = 0T1·1T2, each ``(..., 3, 3)``."""
        th = np.asarray(theta, dtype=float)
        t01 = _se2(th[..., 0], self.l1)
        t12 = _se2(th[..., 1], self.l2)
        return t01, t12, t01 @ t12

    def fk(self, theta: ArrayLike) -> Array:
        """End-effector pose [x (m), y (m), yaw (rad)], shape ``(..., 3)``.

        Read off 0T2: x = T[0,2], y = T[1,2], yaw = atan2(T[1,0], T[0,0]) in (−π, π].
        """
        t02 = self.transforms(theta)[2]
        yaw = wrap_angle(np.arctan2(t02[..., 1, 0], t02[..., 0, 0]))
        return np.stack([t02[..., 0, 2], t02[..., 1, 2], yaw], axis=-1)

    def ee_position(self, theta: ArrayLike) -> Array:
        """End-effector position [m], ``(..., 2)`` (closed form, no matrices)."""
        th = np.asarray(theta, dtype=float)
        a1, a12 = th[..., 0], th[..., 0] + th[..., 1]
        return np.stack(
            [self.l1 * np.cos(a1) + self.l2 * np.cos(a12),
             self.l1 * np.sin(a1) + self.l2 * np.sin(a12)], axis=-1)

    def elbow_position(self, theta: ArrayLike) -> Array:
        """Elbow position [m], ``(..., 2)``."""
        th = np.asarray(theta, dtype=float)
        return np.stack([self.l1 * np.cos(th[..., 0]), self.l1 * np.sin(th[..., 0])], axis=-1)

    def ee_jacobian(self, theta: ArrayLike) -> Array:
        """∂(x_ee, y_ee)/∂(θ1, θ2) [m/rad], shape ``(..., 2, 2)``."""
        return self.point_jacobian(theta, 2, 1.0)

    def elbow_jacobian(self, theta: ArrayLike) -> Array:
        """∂(x_elbow, y_elbow)/∂(θ1, θ2) [m/rad], shape ``(..., 2, 2)``."""
        return self.point_jacobian(theta, 1, 1.0)

    def point_position(self, theta: ArrayLike, link: int, s: float) -> Array:
        """The point a fraction ``s`` along link ``link`` (1 or 2) from its joint [m], ``(..., 2)``
        (s = 1 on link 1: the elbow; on link 2: the end effector)."""
        th = np.asarray(theta, dtype=float)
        a1 = th[..., 0]
        if link == 1:
            r = s * self.l1
            return np.stack([r * np.cos(a1), r * np.sin(a1)], axis=-1)
        a12 = a1 + th[..., 1]
        r = s * self.l2
        return np.stack([self.l1 * np.cos(a1) + r * np.cos(a12), self.l1 * np.sin(a1) + r * np.sin(a12)], axis=-1)

    def point_jacobian(self, theta: ArrayLike, link: int, s: float) -> Array:
        """∂(point)/∂(θ1, θ2) [m/rad] of :meth:`point_position`, ``(..., 2, 2)``."""
        th = np.asarray(theta, dtype=float)
        a1 = th[..., 0]
        s1, c1 = np.sin(a1), np.cos(a1)
        jac = np.zeros(th.shape[:-1] + (2, 2))
        if link == 1:
            r = s * self.l1
            jac[..., 0, 0], jac[..., 1, 0] = -r * s1, r * c1
            return jac
        a12 = a1 + th[..., 1]
        s12, c12 = np.sin(a12), np.cos(a12)
        r = s * self.l2
        jac[..., 0, 0] = -self.l1 * s1 - r * s12
        jac[..., 0, 1] = -r * s12
        jac[..., 1, 0] = self.l1 * c1 + r * c12
        jac[..., 1, 1] = r * c12
        return jac

    def ik(self, x: float, y: float, *, tol: float = 1e-9) -> IKResult:
        """Closed-form inverse kinematics for the end-effector position (x, y) [m].

        Returns every branch with its yaw: two inside the workspace annulus
        |l1 − l2| ≤ r ≤ l1 + l2, one on its boundary (|cos θ2| within ``tol`` of 1,
        θ2 = 0 stretched or θ2 = π folded), none outside (then ``distance`` > 0).
        """
        x = _as_float("x", x)
        y = _as_float("y", y)
        l1, l2 = self.l1, self.l2
        r = math.hypot(x, y)
        r_out, r_in = l1 + l2, abs(l1 - l2)
        if r < 1e-15 and l1 == l2:
            raise InvalidParameterError(
                "(x, y)", (x, y), "the origin is reached by every θ1 when l1 = l2; no finite set of branches")
        c2 = (r * r - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        if c2 > 1.0 + tol or c2 < -1.0 - tol:
            dist = max(r - r_out, r_in - r, 0.0)
            return IKResult((), dist)
        if c2 >= 1.0 - tol:
            branches = [(0.0, "straight")]
        elif c2 <= -1.0 + tol:
            branches = [(math.pi, "folded")]
        else:
            t2 = math.acos(c2)
            branches = [(t2, "up"), (-t2, "down")]
        sols = []
        for t2, kind in branches:
            t1 = math.atan2(y, x) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
            t1 = float(wrap_angle(t1))
            sols.append(IKSolution((t1, t2), float(wrap_angle(t1 + t2)), kind))
        return IKResult(tuple(sols), 0.0)

    # ------------------------------------------------------------------ derived dynamics
    def inverse_dynamics(self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike) -> Array:
        """ID = M(θ)θ̈ + h(θ, θ̇) [N·m], ``(..., 2)``: the generalised forces the motion needs."""
        th, dth, ddth = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (theta, dtheta, ddtheta)))
        return np.einsum("...ij,...j->...i", self.mass_matrix(th), ddth) + self.bias(th, dth)

    def gravity(self, theta: ArrayLike) -> Array:
        """Gravity torques g(θ) = ∂V/∂θ [N·m], ``(..., 2)``: the bias at rest."""
        th = np.asarray(theta, dtype=float)
        return self.bias(th, np.zeros_like(th))

    def energy(self, x: ArrayLike) -> Array:
        """Total mechanical energy ½θ̇ᵀMθ̇ + V(θ) [J], ``(...)``."""
        x = np.asarray(x, dtype=float)
        th, dth = x[..., :2], x[..., 2:]
        return 0.5 * np.einsum("...i,...ij,...j->...", dth, self.mass_matrix(th), dth) + self.potential(th)

    def joint_acceleration(self, x: ArrayLike, tau: ArrayLike) -> Array:
        """θ̈ = M(θ)⁻¹(Bτ − h) [rad/s²], ``(..., 2)``."""
        return self.forward_dynamics(x, tau)[..., 2:]

    def forward_dynamics(self, x: ArrayLike, tau: ArrayLike) -> Array:
        """ẋ = f(x, τ) = [θ̇; M(θ)⁻¹(Bτ − h(θ, θ̇))], ``(..., 4)``."""
        x, tau = np.asarray(x, dtype=float), np.asarray(tau, dtype=float)
        shape = np.broadcast_shapes(x.shape[:-1], tau.shape[:-1])
        x, tau = np.broadcast_to(x, shape + (4,)), np.broadcast_to(tau, shape + (2,))
        r = tau * np.asarray(self.actuated, dtype=float) - self.bias(x[..., :2], x[..., 2:])
        out = np.empty(shape + (4,))
        out[..., :2] = x[..., 2:]
        out[..., 2:] = np.linalg.solve(self.mass_matrix(x[..., :2]), r[..., None])[..., 0]
        return out

    def forward_dynamics_jacobians(self, x: ArrayLike, tau: ArrayLike) -> tuple[Array, Array]:
        """(∂f/∂x ``(..., 4, 4)``, ∂f/∂τ ``(..., 4, 2)``) of :meth:`forward_dynamics`, exact."""
        _, fx, fu = self.forward_dynamics_and_jacobians(x, tau)
        return fx, fu

    def forward_dynamics_and_jacobians(self, x: ArrayLike, tau: ArrayLike) -> tuple[Array, Array, Array]:
        """(f ``(..., 4)``, ∂f/∂x, ∂f/∂τ): ∂θ̈/∂(θ, θ̇) = −M⁻¹ ∂ID/∂(θ, θ̇) at the solution θ̈,
        ∂θ̈/∂τ = M⁻¹B (the implicit-function identities on ID(θ, θ̇, θ̈) = Bτ)."""
        f = self.forward_dynamics(x, tau)
        shape = f.shape[:-1]
        xb = np.broadcast_to(np.asarray(x, dtype=float), shape + (4,))
        minv = np.linalg.inv(self.mass_matrix(xb[..., :2]))
        _, jid = self.inverse_dynamics_jacobian(xb[..., :2], xb[..., 2:], f[..., 2:])
        fx = np.zeros(shape + (4, 4))
        fx[..., 0, 2] = fx[..., 1, 3] = 1.0
        fx[..., 2:, :] = -minv @ jid[..., :4]
        fu = np.zeros(shape + (4, 2))
        fu[..., 2:, :] = minv * np.asarray(self.actuated, dtype=float)
        return f, fx, fu

    def forward_dynamics_hessian(self, x: ArrayLike, tau: ArrayLike, w: ArrayLike,
                                 fj: tuple[Array, Array, Array] | None = None) -> Array:
        """∇²(wᵀθ̈) with respect to (θ1, θ2, θ̇1, θ̇2, τ1, τ2), ``(..., 6, 6)``, for weights w ``(..., 2)``
        on the accelerations θ̈ = M⁻¹(Bτ − h), exact.

        θ̈(v) solves ID(θ, θ̇, θ̈) = Bτ for v = (θ, θ̇, τ), so by the implicit function theorem
        ∇²(wᵀθ̈) = −Wᵀ ∇²(yᵀ ID) W with y = M⁻¹w and W = ∂(θ, θ̇, θ̈)/∂v = [[I₄, 0], [∂θ̈/∂(θ, θ̇), M⁻¹B]]
        (Bτ is linear). ``fj``: :meth:`forward_dynamics_and_jacobians` at (x, τ), when the caller has it.
        """
        x = np.asarray(x, dtype=float)
        tau = np.asarray(tau, dtype=float)
        shape = np.broadcast_shapes(x.shape[:-1], tau.shape[:-1], np.shape(w)[:-1])
        x, tau = np.broadcast_to(x, shape + (4,)), np.broadcast_to(tau, shape + (2,))
        acc, fx, fu = self.forward_dynamics_and_jacobians(x, tau) if fj is None else fj
        minv_b = fu[..., 2:, :]
        minv = minv_b if self.fully_actuated else self._inverse_mass(x[..., :2])
        y = np.einsum("...ij,...j->...i", minv, np.broadcast_to(np.asarray(w, dtype=float), shape + (2,)))
        h_id = self.inverse_dynamics_hessian(x[..., :2], x[..., 2:], acc[..., 2:], y)
        wm = np.zeros(shape + (6, 6))
        wm[..., 0, 0] = wm[..., 1, 1] = wm[..., 2, 2] = wm[..., 3, 3] = 1.0
        wm[..., 4:, :4] = fx[..., 2:, :]
        wm[..., 4:, 4:] = minv_b
        return -np.swapaxes(wm, -1, -2) @ h_id @ wm

    def _inverse_mass(self, theta: Array) -> Array:
        """M(θ)⁻¹, ``(..., 2, 2)``."""
        return np.asarray(np.linalg.inv(self.mass_matrix(theta)), dtype=float)


def _se2(angle: Array, length: float) -> Array:
    c, s = np.cos(angle), np.sin(angle)
    t = np.zeros(np.shape(angle) + (3, 3))
    t[..., 0, 0], t[..., 0, 1], t[..., 0, 2] = c, -s, length * c
    t[..., 1, 0], t[..., 1, 1], t[..., 1, 2] = s, c, length * s
    t[..., 2, 2] = 1.0
    return t
