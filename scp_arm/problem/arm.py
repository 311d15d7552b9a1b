"""The planar 2R arm under gravity: kinematics, dynamics and their Jacobians (the state-space
models built on it: :mod:`~scp_arm.problem.state_space`).

This module knows nothing of solvers. Notation, fixed once for the package:

* ``theta`` — joint angles [θ1, θ2] in rad, shape ``(..., 2)``;
* ``x`` — state [θ1, θ2, θ̇1, θ̇2] (rad, rad/s), shape ``(..., 4)``;
* ``u`` — control, shape ``(..., 2)``: joint accelerations θ̈ [rad/s²] under
  acceleration control, joint torques τ [N·m] under torque control;
* leading dimensions ``...`` broadcast: every function is vectorised over many
  configurations or time steps at once.

Point masses sit at the end of each link (Lynch & Park, *Modern Robotics*, ch. 8);
gravity acts along −y; joint 1 is at the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidParameterError

Array = NDArray[np.float64]

__all__ = ["Arm", "Array", "IKResult", "IKSolution", "wrap_angle"]


def wrap_angle(a: ArrayLike) -> Array:
    """Wrap angles [rad] to the interval (−π, π]."""
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


#: the ranges of the arm's parameters that the solvers are built for (outside them the numbers
#: overflow or the problem is meaningless: a 1e-308 kg link, a 1e308 m arm)
ARM_RANGES = {"m1": (1e-6, 1e6, "kg"), "m2": (1e-6, 1e6, "kg"), "l1": (1e-4, 1e4, "m"), "l2": (1e-4, 1e4, "m"),
              "g": (-1e4, 1e4, "m/s²")}


def _check_range(name: str, value: float) -> float:
    lo, hi, unit = ARM_RANGES[name]
    try:
        v = _as_float(name, value)
    except InvalidParameterError:
        v = math.nan
    if not lo <= v <= hi:
        raise InvalidParameterError(name, value, f"must be a finite number in [{lo:g}, {hi:g}] [{unit}]")
    return v


def _as_float(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(name, value, "must be a finite number") from None
    if not math.isfinite(v):
        raise InvalidParameterError(name, value, "must be a finite number")
    return v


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


@dataclass(frozen=True)
class Arm:
    """Parameters of the arm; validated on construction.

    m1, m2 — point masses at the end of link 1 and link 2 [kg], in [1e-6, 1e6];
    l1, l2 — link lengths [m], in [1e-4, 1e4];
    g — gravitational acceleration along −y [m/s²], in [−1e4, 1e4] (0 allowed).
    """

    m1: float = 3.0
    m2: float = 1.0
    l1: float = 0.5
    l2: float = 0.3
    g: float = 9.81

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "l1", "l2", "g"):
            if isinstance(getattr(self, name), bool):
                raise InvalidParameterError(name, getattr(self, name), "must be a number")
            object.__setattr__(self, name, _check_range(name, getattr(self, name)))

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
        """Elbow (mass m1) position [m], ``(..., 2)``."""
        th = np.asarray(theta, dtype=float)
        return np.stack([self.l1 * np.cos(th[..., 0]), self.l1 * np.sin(th[..., 0])], axis=-1)

    def ee_jacobian(self, theta: ArrayLike) -> Array:
        """∂(x_ee, y_ee)/∂(θ1, θ2) [m/rad], shape ``(..., 2, 2)``."""
        th = np.asarray(theta, dtype=float)
        a1, a12 = th[..., 0], th[..., 0] + th[..., 1]
        s1, c1, s12, c12 = np.sin(a1), np.cos(a1), np.sin(a12), np.cos(a12)
        jac = np.empty(th.shape[:-1] + (2, 2))
        jac[..., 0, 0] = -self.l1 * s1 - self.l2 * s12
        jac[..., 0, 1] = -self.l2 * s12
        jac[..., 1, 0] = self.l1 * c1 + self.l2 * c12
        jac[..., 1, 1] = self.l2 * c12
        return jac

    def elbow_jacobian(self, theta: ArrayLike) -> Array:
        """∂(x_elbow, y_elbow)/∂(θ1, θ2) [m/rad], shape ``(..., 2, 2)``."""
        th = np.asarray(theta, dtype=float)
        jac = np.zeros(th.shape[:-1] + (2, 2))
        jac[..., 0, 0] = -self.l1 * np.sin(th[..., 0])
        jac[..., 1, 0] = self.l1 * np.cos(th[..., 0])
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

    # -------------------------------------------------------------------- dynamics
    def mass_matrix(self, theta: ArrayLike) -> Array:
        """Inertia matrix M(θ) [kg·m²], shape ``(..., 2, 2)``, symmetric positive definite."""
        th = np.asarray(theta, dtype=float)
        m1, m2, l1, l2 = self.m1, self.m2, self.l1, self.l2
        c2 = np.cos(th[..., 1])
        m = np.empty(th.shape[:-1] + (2, 2))
        m[..., 0, 0] = m1 * l1**2 + m2 * (l1**2 + 2 * l1 * l2 * c2 + l2**2)
        m[..., 0, 1] = m[..., 1, 0] = m2 * (l1 * l2 * c2 + l2**2)
        m[..., 1, 1] = m2 * l2**2
        return m

    def coriolis(self, theta: ArrayLike, dtheta: ArrayLike) -> Array:
        """Coriolis and centripetal torques c(θ, θ̇) [N·m], ``(..., 2)``."""
        th, dth = np.broadcast_arrays(np.asarray(theta, float), np.asarray(dtheta, float))
        k = self.m2 * self.l1 * self.l2 * np.sin(th[..., 1])
        d1, d2 = dth[..., 0], dth[..., 1]
        return np.stack([-k * (2 * d1 * d2 + d2**2), k * d1**2], axis=-1)

    def coriolis_matrix(self, theta: ArrayLike, dtheta: ArrayLike) -> Array:
        """C(θ, θ̇) from the Christoffel symbols of M, ``(..., 2, 2)``; c = C θ̇."""
        th, dth = np.broadcast_arrays(np.asarray(theta, float), np.asarray(dtheta, float))
        # dM/dθ2 only (M does not depend on θ1): dM11 = −2h, dM12 = −h, dM22 = 0
        h = self.m2 * self.l1 * self.l2 * np.sin(th[..., 1])
        d1, d2 = dth[..., 0], dth[..., 1]
        cm = np.empty(th.shape[:-1] + (2, 2))
        # Γ_ijk = ½(∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i);  C_ij = Σ_k Γ_ijk q̇_k
        cm[..., 0, 0] = -h * d2
        cm[..., 0, 1] = -h * (d1 + d2)
        cm[..., 1, 0] = h * d1
        cm[..., 1, 1] = 0.0
        return cm

    def gravity(self, theta: ArrayLike) -> Array:
        """Gravity torques g(θ) = ∂V/∂θ [N·m], ``(..., 2)``."""
        th = np.asarray(theta, dtype=float)
        c1, c12 = np.cos(th[..., 0]), np.cos(th[..., 0] + th[..., 1])
        g2 = self.m2 * self.g * self.l2 * c12
        return np.stack([(self.m1 + self.m2) * self.l1 * self.g * c1 + g2, g2], axis=-1)

    def energy(self, x: ArrayLike) -> Array:
        """Total mechanical energy ½θ̇ᵀMθ̇ + V(θ) [J], ``(...)``; V = 0 on y = 0."""
        x = np.asarray(x, dtype=float)
        th, dth = x[..., :2], x[..., 2:]
        kin = 0.5 * np.einsum("...i,...ij,...j->...", dth, self.mass_matrix(th), dth)
        y1 = self.elbow_position(th)[..., 1]
        y2 = self.ee_position(th)[..., 1]
        return kin + self.g * (self.m1 * y1 + self.m2 * y2)

    def inverse_dynamics(self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike) -> Array:
        """τ = M(θ)θ̈ + c(θ, θ̇) + g(θ) [N·m], ``(..., 2)`` (in closed form, one pass)."""
        th, dth, ddth = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (theta, dtheta, ddtheta)))
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        k = m2 * l1 * l2
        c2, s2 = np.cos(th[..., 1]), np.sin(th[..., 1])
        c1, c12 = np.cos(th[..., 0]), np.cos(th[..., 0] + th[..., 1])
        d1, d2, a1, a2 = dth[..., 0], dth[..., 1], ddth[..., 0], ddth[..., 1]
        m12 = m2 * l2 * l2 + k * c2
        g2 = m2 * g * l2 * c12
        tau = np.empty(th.shape)
        tau[..., 0] = ((m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2) + 2 * k * c2) * a1 + m12 * a2
                       - k * s2 * (2 * d1 * d2 + d2 * d2) + (m1 + m2) * l1 * g * c1 + g2)
        tau[..., 1] = m12 * a1 + m2 * l2 * l2 * a2 + k * s2 * d1 * d1 + g2
        return tau

    def inverse_dynamics_jacobian(self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike) -> tuple[Array, Array]:
        """(τ ``(..., 2)``, ∂τ/∂(θ1, θ2, θ̇1, θ̇2, θ̈1, θ̈2) ``(..., 2, 6)``) of :meth:`inverse_dynamics`, in
        one closed-form pass.

        ∂τ/∂θ2 = (∂M/∂θ2) θ̈ + ∂c/∂θ2 + ∂g/∂θ2 with ∂M11/∂θ2 = −2k s2, ∂M12/∂θ2 = −k s2, k = m2 l1 l2;
        M does not depend on θ1; ∂τ/∂θ̈ = M(θ).
        """
        th, dth, ddth = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (theta, dtheta, ddtheta)))
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        k = m2 * l1 * l2
        s2, c2 = np.sin(th[..., 1]), np.cos(th[..., 1])
        t1, t12 = th[..., 0], th[..., 0] + th[..., 1]
        c1, c12, s1, s12 = np.cos(t1), np.cos(t12), np.sin(t1), np.sin(t12)
        d1, d2, a1, a2 = dth[..., 0], dth[..., 1], ddth[..., 0], ddth[..., 1]
        ks2, kc2 = k * s2, k * c2
        m11 = m1 * l1**2 + m2 * (l1**2 + 2 * l1 * l2 * c2 + l2**2)  # M(θ) as :meth:`mass_matrix` writes it
        m12 = m2 * (l1 * l2 * c2 + l2**2)
        m22 = m2 * l2**2
        g1, g2 = (m1 + m2) * l1 * g, m2 * g * l2
        gc12, gs12 = g2 * c12, g2 * s12
        tau = np.empty(th.shape)
        tau[..., 0] = m11 * a1 + m12 * a2 - ks2 * (2 * d1 * d2 + d2 * d2) + g1 * c1 + gc12
        tau[..., 1] = m12 * a1 + m22 * a2 + ks2 * d1 * d1 + gc12
        jac = np.empty(th.shape[:-1] + (2, 6))
        jac[..., 0, 0] = -g1 * s1 - gs12
        jac[..., 1, 0] = -gs12
        jac[..., 0, 1] = -ks2 * (2 * a1 + a2) - kc2 * (2 * d1 * d2 + d2 * d2) - gs12
        jac[..., 1, 1] = -ks2 * a1 + kc2 * d1 * d1 - gs12
        jac[..., 0, 2] = -2 * ks2 * d2
        jac[..., 0, 3] = -2 * ks2 * (d1 + d2)
        jac[..., 1, 2] = 2 * ks2 * d1
        jac[..., 1, 3] = 0.0
        jac[..., 0, 4] = m11
        jac[..., 0, 5] = jac[..., 1, 4] = m12
        jac[..., 1, 5] = m22
        return tau, jac

    def inverse_dynamics_hessian(self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike,
                                 w: ArrayLike) -> Array:
        """∇²(wᵀτ) with respect to (θ1, θ2, θ̇1, θ̇2, θ̈1, θ̈2), ``(..., 6, 6)``, for weights w ``(..., 2)``
        (τ is linear in θ̈ and quadratic in θ̇; θ1 enters through gravity only)."""
        th, dth, ddth, w = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (theta, dtheta, ddtheta, w)))
        m2, l2, g = self.m2, self.l2, self.g
        k = m2 * self.l1 * l2
        s2, c2 = np.sin(th[..., 1]), np.cos(th[..., 1])
        c1, c12 = np.cos(th[..., 0]), np.cos(th[..., 0] + th[..., 1])
        d1, d2 = dth[..., 0], dth[..., 1]
        a1, a2 = ddth[..., 0], ddth[..., 1]
        w1, w2 = w[..., 0], w[..., 1]
        g1, g2 = (self.m1 + m2) * self.l1 * g, m2 * g * l2
        entries = {
            (0, 0): -w1 * (g1 * c1 + g2 * c12) - w2 * g2 * c12,
            (0, 1): -(w1 + w2) * g2 * c12,
            (1, 1): (w1 * (-2 * k * c2 * a1 - k * c2 * a2 + k * s2 * (2 * d1 * d2 + d2**2) - g2 * c12)
                     + w2 * (-k * c2 * a1 - k * s2 * d1**2 - g2 * c12)),
            (1, 2): -2 * k * c2 * (w1 * d2 - w2 * d1),
            (1, 3): -2 * k * c2 * w1 * (d1 + d2),
            (1, 4): -k * s2 * (2 * w1 + w2),
            (1, 5): -k * s2 * w1,
            (2, 2): 2 * k * s2 * w2,
            (2, 3): -2 * k * s2 * w1,
            (3, 3): -2 * k * s2 * w1,
        }
        hess = np.zeros(th.shape[:-1] + (6, 6))
        for (i, j), value in entries.items():
            hess[..., i, j] = hess[..., j, i] = value
        return hess

    def joint_acceleration(self, x: ArrayLike, tau: ArrayLike) -> Array:
        """θ̈ = M(θ)⁻¹(τ − c − g) [rad/s²], ``(..., 2)``."""
        x, tau = np.asarray(x, dtype=float), np.asarray(tau, dtype=float)
        out = np.empty(np.broadcast_shapes(x.shape[:-1], tau.shape[:-1]) + (2,))
        out[..., 0], out[..., 1] = self._accelerations(x, tau)
        return out

    def forward_dynamics(self, x: ArrayLike, tau: ArrayLike) -> Array:
        """ẋ = f(x, τ) = [θ̇; M(θ)⁻¹(τ − c − g)], ``(..., 4)``."""
        x, tau = np.asarray(x, dtype=float), np.asarray(tau, dtype=float)
        out = np.empty(_lead_shape(x, tau) + (4,))
        out[..., :2] = x[..., 2:]
        out[..., 2], out[..., 3] = self._accelerations(x, tau)
        return out

    def _accelerations(self, x: Array, tau: Array) -> tuple[Array, Array]:
        """(θ̈1, θ̈2) = M⁻¹(τ − c − g) by Cramer's rule on the closed forms of M, c and g, one
        pass without stacking (the RK4 steps of the verification evaluate this thousands of
        times; M is symmetric positive definite, det M = m2 l2² (m1 l1² + m2 l1² sin²θ2) > 0)."""
        return self._terms(x, tau).accelerations()

    def _terms(self, x: Array, tau: Array) -> _Terms:
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        k = m2 * l1 * l2
        th1, th2, d1, d2 = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
        c2, s2 = np.cos(th2), np.sin(th2)
        th12 = th1 + th2
        g2 = (m2 * g * l2) * np.cos(th12)
        m22 = m2 * l2 * l2
        m12 = m22 + k * c2
        m11 = m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2) + (2 * k) * c2
        ks2 = k * s2
        r1 = tau[..., 0] + ks2 * (2 * d1 * d2 + d2 * d2) - ((m1 + m2) * l1 * g * np.cos(th1) + g2)
        r2 = tau[..., 1] - ks2 * d1 * d1 - g2
        return _Terms(th1, th12, d1, d2, k * c2, ks2, m11, m12, m22, r1, r2, m11 * m22 - m12 * m12)

    def forward_dynamics_hessian(self, x: ArrayLike, tau: ArrayLike, w: ArrayLike,
                                 fj: tuple[Array, Array, Array] | None = None) -> Array:
        """∇²(wᵀθ̈) with respect to (θ1, θ2, θ̇1, θ̇2, τ1, τ2), ``(..., 6, 6)``, for weights w ``(..., 2)``
        on the accelerations θ̈ = M⁻¹(τ − c − g), exact.

        θ̈(v) solves ID(θ, θ̇, θ̈) = τ for v = (θ, θ̇, τ) (the inverse dynamics, :meth:`inverse_dynamics`),
        so by the implicit function theorem ∇²(wᵀθ̈) = −Wᵀ ∇²(yᵀ ID) W with y = M⁻¹w and
        W = ∂(θ, θ̇, θ̈)/∂v = [[I₄, 0], [∂θ̈/∂(θ, θ̇), M⁻¹]] (ID is linear in τ's place). ``fj``:
        :meth:`forward_dynamics_and_jacobians` at (x, τ), when the caller has it (RK4's sweeps do).
        """
        x = np.asarray(x, dtype=float)
        tau = np.asarray(tau, dtype=float)
        shape = np.broadcast_shapes(x.shape[:-1], tau.shape[:-1], np.shape(w)[:-1])
        x, tau = np.broadcast_to(x, shape + (4,)), np.broadcast_to(tau, shape + (2,))
        acc, fx, fu = self.forward_dynamics_and_jacobians(x, tau) if fj is None else fj
        minv = fu[..., 2:, :]
        y = np.einsum("...ij,...j->...i", minv, np.broadcast_to(np.asarray(w, dtype=float), shape + (2,)))
        h_id = self.inverse_dynamics_hessian(x[..., :2], x[..., 2:], acc[..., 2:], y)
        wm = np.zeros(shape + (6, 6))
        wm[..., 0, 0] = wm[..., 1, 1] = wm[..., 2, 2] = wm[..., 3, 3] = 1.0
        wm[..., 4:, :4] = fx[..., 2:, :]
        wm[..., 4:, 4:] = minv
        return -np.swapaxes(wm, -1, -2) @ h_id @ wm

    def forward_dynamics_jacobians(self, x: ArrayLike, tau: ArrayLike) -> tuple[Array, Array]:
        """Analytic ∂f/∂x ``(..., 4, 4)`` and ∂f/∂τ ``(..., 4, 2)`` of :meth:`forward_dynamics`.

        With θ̈ = M⁻¹r, r = τ − c − g:  ∂θ̈/∂q = M⁻¹(∂r/∂q − (∂M/∂q) θ̈), ∂θ̈/∂τ = M⁻¹.
        """
        _, fx, fu = self.forward_dynamics_and_jacobians(x, tau)
        return fx, fu

    def forward_dynamics_and_jacobians(self, x: ArrayLike, tau: ArrayLike) -> tuple[Array, Array, Array]:
        """(f ``(..., 4)``, ∂f/∂x, ∂f/∂τ) from one evaluation of M, c, g (RK4 stages need all three),
        entry by entry in closed form: M⁻¹ by its adjugate, ∂θ̈/∂q = M⁻¹ ∂r/∂q with r = τ − c − g
        − M θ̈ held at the solution (the −(∂M/∂θ2) θ̈ term)."""
        x = np.asarray(x, dtype=float)
        tau = np.asarray(tau, dtype=float)
        shape = _lead_shape(x, tau)
        t = self._terms(x, tau)
        m1, m2, l1, g = self.m1, self.m2, self.l1, self.g
        th1, d1, d2, kc2, ks2 = t.th1, t.d1, t.d2, t.kc2, t.ks2
        gs12 = (m2 * g * self.l2) * np.sin(t.th12)
        a1, a2 = t.accelerations()
        i11, i12, i22 = t.m22 / t.det, -t.m12 / t.det, t.m11 / t.det
        # ∂r/∂q for q in (θ1, θ2, θ̇1, θ̇2), −(∂M/∂θ2) θ̈ in the θ2 column (∂M11 = −2k s2, ∂M12 = −k s2)
        dr10 = gs12
        dr00 = (m1 + m2) * l1 * g * np.sin(th1) + gs12
        dr01 = kc2 * (2 * d1 * d2 + d2 * d2) + gs12 + ks2 * (2 * a1 + a2)
        dr11 = -kc2 * d1 * d1 + gs12 + ks2 * a1
        dr02 = 2 * ks2 * d2
        dr03 = 2 * ks2 * (d1 + d2)
        dr12 = -2 * ks2 * d1
        f = np.empty(shape + (4,))
        f[..., :2] = x[..., 2:]
        f[..., 2], f[..., 3] = a1, a2
        fx = np.zeros(shape + (4, 4))
        fx[..., 0, 2] = fx[..., 1, 3] = 1.0
        fx[..., 2, 0], fx[..., 3, 0] = i11 * dr00 + i12 * dr10, i12 * dr00 + i22 * dr10
        fx[..., 2, 1], fx[..., 3, 1] = i11 * dr01 + i12 * dr11, i12 * dr01 + i22 * dr11
        fx[..., 2, 2], fx[..., 3, 2] = i11 * dr02 + i12 * dr12, i12 * dr02 + i22 * dr12
        fx[..., 2, 3], fx[..., 3, 3] = i11 * dr03, i12 * dr03
        fu = np.zeros(shape + (4, 2))
        fu[..., 2, 0], fu[..., 2, 1], fu[..., 3, 0], fu[..., 3, 1] = i11, i12, i12, i22
        return f, fx, fu


class _Terms(NamedTuple):
    """The closed-form pieces of M(θ) and r = τ − c(θ, θ̇) − g(θ) shared by the dynamics and
    their Jacobians (arrays over the leading dimensions)."""

    th1: Array
    th12: Array
    d1: Array
    d2: Array
    kc2: Array  # m2 l1 l2 cos θ2
    ks2: Array  # m2 l1 l2 sin θ2
    m11: Array
    m12: Array
    m22: float
    r1: Array
    r2: Array
    det: Array

    def accelerations(self) -> tuple[Array, Array]:
        """(θ̈1, θ̈2) = M⁻¹r by Cramer's rule."""
        a1 = (self.m22 * self.r1 - self.m12 * self.r2) / self.det
        return a1, (self.m11 * self.r2 - self.m12 * self.r1) / self.det


def _lead_shape(x: Array, u: Array) -> tuple[int, ...]:
    """The broadcast leading dimensions of x and u (their own when equal: the verification's RK4
    sweeps call the dynamics thousands of times, and ``np.broadcast_shapes`` costs ~5 µs a call)."""
    a, b = x.shape[:-1], u.shape[:-1]
    return a if a == b else np.broadcast_shapes(a, b)


def _se2(angle: Array, length: float) -> Array:
    c, s = np.cos(angle), np.sin(angle)
    t = np.zeros(np.shape(angle) + (3, 3))
    t[..., 0, 0], t[..., 0, 1], t[..., 0, 2] = c, -s, length * c
    t[..., 1, 0], t[..., 1, 1], t[..., 1, 2] = s, c, length * s
    t[..., 2, 2] = 1.0
    return t


def _inv2(m: Array) -> Array:
    det = m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    inv = np.empty_like(m)
    inv[..., 0, 0] = m[..., 1, 1] / det
    inv[..., 1, 1] = m[..., 0, 0] / det
    inv[..., 0, 1] = -m[..., 0, 1] / det
    inv[..., 1, 0] = -m[..., 1, 0] / det
    return inv


