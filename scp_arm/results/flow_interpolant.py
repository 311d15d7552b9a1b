"""States between the nodes of a trajectory: the exact flow from each node under its held control."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..problem.arm import Array
from ..problem.definition import ControlMode, Problem

__all__ = ["interpolant"]


def interpolant(problem: Problem, x: Array, u: Array, T: float) -> Callable[[Any], Array]:
    """``x(t)`` ``(M, 4)`` for times t [s] in [0, T] of the trajectory ``x`` ``(N+1, 4)`` under the
    held controls ``u`` ``(N, 2)`` of ``problem``'s model (see :meth:`scp_arm.results.result.Result.sample`);
    x and u finite."""
    x, u, T = np.asarray(x, float), np.asarray(u, float), float(T)
    n = u.shape[0]
    h = T / n
    model = problem.model
    accel = problem.control is ControlMode.ACCEL
    dense = None
    if not accel:
        def rhs(_t: float, y: Array) -> Array:
            return model.f(y.reshape(n, 4), u).ravel()

        from scipy.integrate import solve_ivp

        sol = solve_ivp(rhs, (0.0, h), x[:-1].ravel(), method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
        if not sol.success:  # pragma: no cover - DOP853 on a smooth ODE
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        dense = sol.sol

    def x_of(t: Any) -> Array:
        try:
            ts = np.atleast_1d(np.asarray(t, dtype=float))
        except (TypeError, ValueError):
            raise InvalidParameterError("t", t, f"must be times in [0, T = {T:.6g}] s") from None
        if ts.ndim != 1 or not np.all(np.isfinite(ts)) or np.any(ts < -1e-12 * T) or np.any(ts > T * (1 + 1e-12)):
            raise InvalidParameterError("t", t, f"must be times in [0, T = {T:.6g}] s")
        k = np.minimum((ts / h).astype(int), n - 1)
        tau = np.clip(ts - k * h, 0.0, h)
        if accel:
            th, v, a = x[k, :2], x[k, 2:], u[k]
            return np.hstack([th + v * tau[:, None] + 0.5 * a * tau[:, None] ** 2, v + a * tau[:, None]])
        assert dense is not None
        flows = dense(tau).reshape(n, 4, ts.size)  # every interval's flow at every τ, one evaluation
        out = flows[k, :, np.arange(ts.size)]
        out[tau == 0.0] = x[k[tau == 0.0]]  # at a node: the node itself
        return out

    return x_of
