"""States between the nodes of a trajectory: the exact flow from each node under its held control."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidParameterError
from ..model.arm import Array
from ..problem.definition import ControlMode, Problem

__all__ = ["interpolant", "interval_of", "times"]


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

    nodes = np.linspace(0.0, T, n + 1)

    def x_of(t: Any) -> Array:
        scalar = np.ndim(t) == 0
        ts = times(t, T)
        k, tau, at_node = interval_of(ts, nodes)
        if accel:
            th, v, a = x[k, :2], x[k, 2:], u[k]
            out = np.hstack([th + v * tau[:, None] + 0.5 * a * tau[:, None] ** 2, v + a * tau[:, None]])
        else:
            assert dense is not None
            flows = dense(tau).reshape(n, 4, ts.size)  # every interval's flow at every τ, one evaluation
            out = flows[k, :, np.arange(ts.size)]
        out[at_node >= 0] = x[at_node[at_node >= 0]]  # at a node: the node itself
        return out[0] if scalar else out

    return x_of


def times(t: Any, T: float) -> Array:
    """``t`` as a 1-D float array of times in [0, T] [s]; raises
    :class:`~scp_arm.errors.InvalidParameterError` otherwise."""
    try:
        ts = np.atleast_1d(np.asarray(t, dtype=float))
    except (TypeError, ValueError):
        raise InvalidParameterError("t", t, f"must be times in [0, T = {T:.6g}] s") from None
    if ts.ndim != 1 or not np.all(np.isfinite(ts)) or np.any(ts < -1e-12 * T) or np.any(ts > T * (1 + 1e-12)):
        raise InvalidParameterError("t", t, f"must be times in [0, T = {T:.6g}] s")
    return ts


def interval_of(ts: Array, nodes: Array) -> tuple[NDArray[np.intp], Array, NDArray[np.intp]]:
    """For times ``ts`` and node times ``nodes`` ``(N+1,)``: the interval k of each (the last one for
    t = T), the time into it τ = t − t_k, and the node each time is (within 1e-12 T of it; −1: none)."""
    n = nodes.size - 1
    span = nodes[-1]
    k = np.clip(np.searchsorted(nodes, ts, side="right") - 1, 0, n - 1)
    nearest = np.clip(np.rint(ts / span * n).astype(np.intp), 0, n)
    at_node = np.where(np.abs(ts - nodes[nearest]) <= 1e-12 * span, nearest, -1)
    k = np.where((at_node >= 0) & (at_node < n), at_node, k)
    tau = np.clip(ts - nodes[k], 0.0, nodes[k + 1] - nodes[k])
    return k, tau, at_node
