"""The arm as a state-space model ẋ = f(x, u) under acceleration or torque control, with the
Jacobians and Hessians every transcription uses (shapes as in :mod:`~scp_arm.model.arm`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from ..model.arm import Arm, Array
from ..model.base import Manipulator

__all__ = ["AccelModel", "StateSpaceModel", "TorqueModel"]


def _broadcast_control(x: ArrayLike, u: ArrayLike) -> Array:
    """u broadcast against the leading dimensions of x, ``(..., 2)``."""
    shape = np.broadcast_shapes(np.shape(x)[:-1] + (2,), np.shape(u))
    return np.broadcast_to(np.asarray(u, dtype=float), shape).copy()


# ------------------------------------------------------------- state-space models
class StateSpaceModel(Protocol):
    """ẋ = f(x, u) with analytic Jacobians; the interface every transcription uses."""

    @property
    def nx(self) -> int:
        """State dimension (4)."""
        ...

    @property
    def nu(self) -> int:
        """Control dimension (2)."""
        ...

    @property
    def name(self) -> str:
        ...

    @property
    def arm(self) -> Manipulator:
        ...

    def f(self, x: ArrayLike, u: ArrayLike) -> Array:
        """ẋ, ``(..., nx)``."""
        ...

    def jacobians(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array]:
        """(∂f/∂x ``(..., nx, nx)``, ∂f/∂u ``(..., nx, nu)``)."""
        ...

    def f_and_jacobians(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array, Array]:
        """(f, ∂f/∂x, ∂f/∂u) at once."""
        ...

    def f_hessian(self, x: ArrayLike, u: ArrayLike, w: ArrayLike,
                  fj: tuple[Array, Array, Array] | None = None) -> Array:
        """∇²(wᵀf) with respect to (x, u), ``(..., nx + nu, nx + nu)``, for weights w ``(..., nx)``;
        ``fj``: :meth:`f_and_jacobians` at (x, u) when the caller has it."""
        ...

    def torques(self, x: ArrayLike, u: ArrayLike) -> Array:
        """Joint torques τ [N·m] along (x, u), ``(..., 2)``."""
        ...

    def accelerations(self, x: ArrayLike, u: ArrayLike) -> Array:
        """Joint accelerations θ̈ [rad/s²] along (x, u), ``(..., 2)``."""
        ...


@dataclass(frozen=True)
class AccelModel:
    """Acceleration control u = θ̈: the linear ẋ = Ax + Bu, y = Cx + Du of Q1.

    A = [[0, I], [0, 0]], B = [[0], [I]], C = I4, D = 0 (4×2). The arm is kept
    so that torques τ = M θ̈ + c + g can be recovered along a trajectory.
    """

    arm: Manipulator = Arm()  # noqa: RUF009 (Arm is a frozen dataclass: one shared default is safe)
    nx: int = 4
    nu: int = 2
    name: str = "accel"
    linear: bool = True

    @property
    def A(self) -> Array:  # noqa: N802 - control-theory names
        a = np.zeros((4, 4))
        a[0, 2] = a[1, 3] = 1.0
        return a

    @property
    def B(self) -> Array:  # noqa: N802
        b = np.zeros((4, 2))
        b[2, 0] = b[3, 1] = 1.0
        return b

    @property
    def C(self) -> Array:  # noqa: N802
        return np.eye(4)

    @property
    def D(self) -> Array:  # noqa: N802
        return np.zeros((4, 2))

    def f(self, x: ArrayLike, u: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        return np.concatenate(np.broadcast_arrays(x[..., 2:], u), axis=-1)

    def jacobians(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array]:
        shape = np.broadcast_shapes(np.shape(x)[:-1], np.shape(u)[:-1])
        return (np.broadcast_to(self.A, shape + (4, 4)).copy(),
                np.broadcast_to(self.B, shape + (4, 2)).copy())

    def f_and_jacobians(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array, Array]:
        return (self.f(x, u), *self.jacobians(x, u))

    def f_hessian(self, x: ArrayLike, u: ArrayLike, w: ArrayLike,
                  fj: tuple[Array, Array, Array] | None = None) -> Array:
        """Zero: f is linear, ``(..., 6, 6)``."""
        return np.zeros(np.broadcast_shapes(np.shape(x)[:-1], np.shape(u)[:-1], np.shape(w)[:-1]) + (6, 6))

    def output(self, x: ArrayLike, u: ArrayLike) -> Array:
        """y = Cx + Du, ``(..., 4)``."""
        return np.asarray(x, dtype=float) @ self.C.T + np.asarray(u, dtype=float) @ self.D.T

    def torques(self, x: ArrayLike, u: ArrayLike) -> Array:
        """Joint torques [N·m] that realise θ̈ = u at state x, ``(..., 2)``."""
        x = np.asarray(x, dtype=float)
        return self.arm.inverse_dynamics(x[..., :2], x[..., 2:], u)

    def accelerations(self, x: ArrayLike, u: ArrayLike) -> Array:
        """θ̈ [rad/s²] under control u: u itself."""
        return _broadcast_control(x, u)


@dataclass(frozen=True)
class TorqueModel:
    """Torque control u = τ: the nonlinear ẋ = [θ̇; M(θ)⁻¹(τ − c − g)] of Q1; y = x."""

    arm: Manipulator = Arm()  # noqa: RUF009 (Arm is a frozen dataclass: one shared default is safe)
    nx: int = 4
    nu: int = 2
    name: str = "torque"
    linear: bool = False

    def f(self, x: ArrayLike, u: ArrayLike) -> Array:
        return self.arm.forward_dynamics(x, u)

    def jacobians(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array]:
        return self.arm.forward_dynamics_jacobians(x, u)

    def f_and_jacobians(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array, Array]:
        return self.arm.forward_dynamics_and_jacobians(x, u)

    def f_hessian(self, x: ArrayLike, u: ArrayLike, w: ArrayLike,
                  fj: tuple[Array, Array, Array] | None = None) -> Array:
        """∇²(wᵀf) over (x, τ), ``(..., 6, 6)``: only the accelerations are nonlinear."""
        return self.arm.forward_dynamics_hessian(x, u, np.asarray(w, dtype=float)[..., 2:], fj)

    def output(self, x: ArrayLike, u: ArrayLike) -> Array:
        """y = x, ``(..., 4)``."""
        return np.array(np.broadcast_to(np.asarray(x, float), np.shape(x)))

    def torques(self, x: ArrayLike, u: ArrayLike) -> Array:
        """Joint torques [N·m]: u itself."""
        return _broadcast_control(x, u)

    def accelerations(self, x: ArrayLike, u: ArrayLike) -> Array:
        """θ̈ = M⁻¹(τ − c − g) [rad/s²], ``(..., 2)``."""
        return self.arm.joint_acceleration(x, u)
