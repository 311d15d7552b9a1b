"""Time-varying LQR along a returned motion: the gains that let the arm follow it.

Along the nominal nodes x_k and held controls u_k, the transcription's own step x_{k+1} = F_k(x_k, u_k)
(the exact ZOH of θ̈ = u, or RK4 on each interval's resolved substeps) is linearised exactly,
A_k = ∂F/∂x, B_k = ∂F/∂u (the Jacobians the SCP engine uses; no finite differences), and the
discrete Riccati recursion on the deviations δx_k = x − x_k, δu_k = u − u_k,

    P_N = Q_f,   K_k = (R + B_kᵀ P_{k+1} B_k)⁻¹ B_kᵀ P_{k+1} A_k,   P_k = Q + A_kᵀ P_{k+1} (A_k − B_k K_k),

minimises Σ_k (δx_kᵀ Q δx_k + δu_kᵀ R δu_k) + δx_Nᵀ Q_f δx_N of the linearised motion. The controller
holds u = u_k − K_k (x(t_k) − x_k) over interval k (the state measured at the node).

Default weights by Bryson's rule, in the problem's units: an angle error of 0.01 rad, a rate error of
0.1 rad/s and, per joint, the largest nominal |u| cost the same (Q = diag(1/0.01², 1/0.01², 1/0.1²,
1/0.1²) [1/rad², 1/(rad/s)²], R = diag(1/max_k |u_k,j|²) [1/(N·m)²] or [1/(rad/s²)²]); Q_f = 10 Q.
What the loop does not promise: the gains are those of the linearisation, so large errors, model
errors and torque saturation (applied by :func:`~scp_arm.results.closed_loop.simulate`) are not
covered by any guarantee; the θ2 and ground limits are checked along the simulated motion, not
enforced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InvalidParameterError
from ..model.arm import Array
from ..problem.definition import Problem

__all__ = ["ANGLE_TOL", "RATE_TOL", "TrackingController", "default_weights", "riccati", "tvlqr"]

#: Bryson's rule of the default Q: the angle error [rad] and rate error [rad/s] that cost as much as
#: the largest nominal control
ANGLE_TOL, RATE_TOL = 0.01, 0.1
#: the default Q_f in units of Q
TERMINAL_FACTOR = 10.0


@dataclass(frozen=True, eq=False)
class TrackingController:
    """The time-varying LQR of a motion: gains ``K`` ``(N, nu, nx)``, the nominal nodes ``x_ref``
    ``(N+1, 4)`` and controls ``u_ref`` ``(N, 2)`` over the node times ``t`` ``(N+1,)`` [s], the
    linearisation ``A`` ``(N, 4, 4)``, ``B`` ``(N, 4, 2)`` and the weights it was made with; ``P``
    ``(N+1, 4, 4)`` the cost-to-go matrices."""

    t: Array
    x_ref: Array
    u_ref: Array
    K: Array
    A: Array
    B: Array
    P: Array
    Q: Array
    R: Array
    Qf: Array

    @property
    def intervals(self) -> int:
        """N, the intervals of the motion."""
        return int(self.u_ref.shape[0])

    def control(self, k: int, x: ArrayLike) -> Array:
        """The control held over interval k (0 ≤ k < N) from the state ``x`` ``(4,)`` or ``(M, 4)``
        measured at its start: u_k − K_k (x − x_k)."""
        if not 0 <= k < self.intervals:
            raise InvalidParameterError("k", k, f"must be an interval 0..{self.intervals - 1}")
        dx = np.asarray(x, dtype=float) - self.x_ref[k]
        return self.u_ref[k] - dx @ self.K[k].T

    def closed_loop(self) -> Array:
        """A_k − B_k K_k ``(N, 4, 4)``: the deviation's map over each interval of the linearisation."""
        return self.A - self.B @ self.K


def riccati(A: Array, B: Array, Q: Array, R: Array, Qf: Array) -> tuple[Array, Array]:
    """The discrete Riccati recursion backwards over ``A`` ``(N, n, n)``, ``B`` ``(N, n, m)`` with
    weights ``Q`` ``(n, n)``, ``R`` ``(m, m)``, ``Qf`` ``(n, n)``: (K ``(N, m, n)``, P ``(N+1, n, n)``)."""
    n_int = A.shape[0]
    K = np.empty((n_int, B.shape[2], A.shape[1]))
    P = np.empty((n_int + 1, A.shape[1], A.shape[1]))
    P[-1] = Qf
    for k in range(n_int - 1, -1, -1):
        a, b, p = A[k], B[k], P[k + 1]
        bp = b.T @ p
        K[k] = np.linalg.solve(R + bp @ b, bp @ a)
        pk = Q + a.T @ p @ (a - b @ K[k])
        P[k] = 0.5 * (pk + pk.T)  # symmetric to round-off
    return K, P


def default_weights(u: Array) -> tuple[Array, Array, Array]:
    """(Q, R, Q_f) by Bryson's rule for the nominal controls ``u`` ``(N, 2)`` (module docstring)."""
    q = np.diag([1 / ANGLE_TOL**2] * 2 + [1 / RATE_TOL**2] * 2)
    scale = np.max(np.abs(u), axis=0)
    scale = np.where(scale > 0, scale, 1.0)  # a joint that never moves its control: unit weight
    return q, np.diag(1.0 / scale**2), TERMINAL_FACTOR * q


def tvlqr(problem: Problem, x: Array, u: Array, T: float, Q: ArrayLike | None = None, R: ArrayLike | None = None,
          Qf: ArrayLike | None = None) -> TrackingController:
    """The time-varying LQR along ``x`` ``(N+1, 4)``, ``u`` ``(N, 2)`` over T [s] on ``problem``'s
    own grid (its substeps per interval); None weights: :func:`default_weights`. Raises
    :class:`~scp_arm.errors.InvalidParameterError` for weights of the wrong shape, not symmetric,
    Q or Q_f not positive semidefinite, R not positive definite, or non-finite."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    q0, r0, qf0 = default_weights(u)
    Qm = _weight("Q", Q, q0, 4, definite=False)
    Rm = _weight("R", R, r0, 2, definite=True)
    Qfm = _weight("Qf", Qf, qf0 if Q is None else TERMINAL_FACTOR * Qm, 4, definite=False)
    n = u.shape[0]
    step = problem.step(T / n)
    _, A, B = step.jacobians(x[:-1], u)
    A = np.broadcast_to(A, (n, 4, 4)).copy()
    B = np.broadcast_to(B, (n, 4, 2)).copy()
    K, P = riccati(A, B, Qm, Rm, Qfm)
    return TrackingController(np.linspace(0.0, T, n + 1), x.copy(), u.copy(), K, A, B, P, Qm, Rm, Qfm)


def _weight(name: str, value: ArrayLike | None, default: Array, size: int, definite: bool) -> Array:
    """A weight matrix: ``value`` as a matrix, a vector (its diagonal) or a scalar (× I), checked."""
    if value is None:
        return default
    try:
        w = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidParameterError(name, value, f"must be a number, {size} numbers or a {size}×{size} "
                                    "matrix") from None
    if w.ndim == 0:
        w = w * np.eye(size)
    elif w.shape == (size,):
        w = np.diag(w)
    if w.shape != (size, size):
        raise InvalidParameterError(name, f"shape {w.shape}", f"must be a number, {size} numbers or a "
                                    f"{size}×{size} matrix")
    if not np.all(np.isfinite(w)):
        raise InvalidParameterError(name, "non-finite entries", "must be finite")
    if not np.allclose(w, w.T, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(w), initial=1.0))):
        raise InvalidParameterError(name, "not symmetric", "must be a symmetric matrix")
    low = float(np.min(np.linalg.eigvalsh(w)))
    top = float(np.max(np.abs(w), initial=0.0))
    if definite and not low > 1e-12 * max(top, 1.0):
        raise InvalidParameterError(name, f"smallest eigenvalue {low:.3g}", "must be positive definite")
    if not definite and low < -1e-12 * max(top, 1.0):
        raise InvalidParameterError(name, f"smallest eigenvalue {low:.3g}", "must be positive semidefinite")
    return w
