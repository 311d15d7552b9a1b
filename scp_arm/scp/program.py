"""The nonlinear program in the engine's terms, its evaluation at a point, and the outcome.

Shapes: x ``(N+1, nx)``, u ``(N, nu)``, p ``(np,)``; z = (x, u, p) flattened.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..status import IterationRecord, Status
from .types import Array

__all__ = ["NLP", "Evaluation", "SCPOutcome", "evaluate"]


@dataclass(eq=False)
class NLP:
    """minimise Σ ½ w_u u² + c_pᵀ p + Σ c_xᵀ x  s.t.  x_{k+1} = F(x_k, u_k, p), boundary values, bounds,
    g(x_k) ≤ 0 (nodes 0..N) and c(x_k, u_k) ≤ 0 (intervals 0..N−1).

    ``dynamics(x, u, p)`` with x ``(N, nx)`` (nodes 0..N−1), u ``(N, nu)`` returns
    (F ``(N, nx)``, ∂F/∂x ``(N, nx, nx)``, ∂F/∂u ``(N, nx, nu)``, ∂F/∂p ``(N, nx, np)``).
    ``state_ineq(x)`` with x ``(N+1, nx)`` returns (g ``(N+1, m)``, ∂g/∂x ``(N+1, m, nx)``).
    ``stage_ineq(x, u)`` with x ``(N, nx)`` returns (c ``(N, q)``, ∂c/∂x, ∂c/∂u).
    ``dynamics_hessian(x, u, p, w)``, when given, is the exact curvature of the dynamics in (x_k, u_k).
    Boundary values are NaN where free; bounds ±inf where absent.
    """

    N: int
    nx: int
    nu: int
    n_p: int
    dynamics: Callable[[Array, Array, Array], tuple[Array, Array, Array, Array]]
    x0: Array
    xN: Array  # noqa: N815 - the state at node N
    x_lo: Array
    x_hi: Array
    u_lo: Array
    u_hi: Array
    p_lo: Array
    p_hi: Array
    cost_hess_u: Array  # (N, nu): w_u
    cost_lin_p: Array  # (np,): c_p
    state_ineq: Callable[[Array], tuple[Array, Array]] | None = None
    n_state_ineq: int = 0
    stage_ineq: Callable[[Array, Array], tuple[Array, Array, Array]] | None = None
    n_stage_ineq: int = 0
    #: ∇²_{(x_k, u_k)} (w_kᵀ F(x_k, u_k, p)) per interval for weights w ``(N, nx)``, ``(N, nx + nu, nx + nu)``,
    #: exact (None: differences of the Jacobians); arguments (x, u, p, w)
    dynamics_hessian: Callable[[Array, Array, Array, Array], Array] | None = None
    x_scale: Array | None = None  # characteristic size of each state component (floor of the scaling)
    u_scale: Array | None = None  # ... of each control component
    p_scale: Array | None = None  # ... of each parameter
    cost_lin_x: Array | None = None  # (N+1, nx): c_x, a linear cost on the states (None: none)
    #: which entries of one stage's A, B, P, G, Cx, Cu can be nonzero (boolean, that block's shape);
    #: a missing key: all. The QP stores only these (fewer entries to factorise)
    sparsity: dict[str, Array] | None = None
    #: F is affine in (x, u) and independent of p: a flat cost then needs no proximal term
    linear_dynamics: bool = False

    def jacobian_masks(self) -> dict[str, np.ndarray]:
        """The sparsity masks of every Jacobian block (see ``sparsity``)."""
        shapes = {"A": (self.nx, self.nx), "B": (self.nx, self.nu), "P": (self.nx, self.n_p),
                  "G": (self.n_state_ineq, self.nx), "Cx": (self.n_stage_ineq, self.nx),
                  "Cu": (self.n_stage_ineq, self.nu)}
        given = self.sparsity or {}
        out = {}
        for key, shape in shapes.items():
            m = np.asarray(given[key], dtype=bool) if key in given else np.ones(shape, dtype=bool)
            if m.shape != shape:
                raise ValueError(f"sparsity[{key!r}] has shape {m.shape}, expected {shape}")
            out[key] = m
        return out

    def cost(self, x: Array, u: Array, p: Array) -> float:
        j = 0.5 * np.sum(self.cost_hess_u * u * u) + self.cost_lin_p @ p
        return float(j if self.cost_lin_x is None else j + np.sum(self.cost_lin_x * x))

    def cost_gradient(self, u: Array) -> Array:
        """∇J over z = (x, u, p) flattened (J is quadratic in u, linear in x and p)."""
        gx = np.zeros((self.N + 1) * self.nx) if self.cost_lin_x is None else self.cost_lin_x.ravel()
        return np.concatenate([gx, (self.cost_hess_u * u).ravel(), self.cost_lin_p])

    def magnitudes(self, x: Array, u: Array, p: Array, floor: float) -> tuple[Array, Array, Array]:
        """The size of each component of x, u, p over the grid, floored by the characteristic
        sizes (``floor`` where none is given): the variables' scaling."""
        def fl(given: Array | None) -> Array | float:
            return floor if given is None else given

        return (np.maximum(np.max(np.abs(x), axis=0), fl(self.x_scale)),
                np.maximum(np.max(np.abs(u), axis=0), fl(self.u_scale)), np.maximum(np.abs(p), fl(self.p_scale)))

    @property
    def flat_cost(self) -> bool:
        """Has J directions without curvature (free final time: J = N h is linear)?"""
        return not bool(np.all(self.cost_hess_u > 0))

    @property
    def z_lo(self) -> Array:
        """Lower bounds of z = (x, u, p) flattened, ``((N+1)·nx + N·nu + np,)``."""
        return np.concatenate([self.x_lo.ravel(), self.u_lo.ravel(), self.p_lo])

    @property
    def z_hi(self) -> Array:
        """Upper bounds of z = (x, u, p) flattened."""
        return np.concatenate([self.x_hi.ravel(), self.u_hi.ravel(), self.p_hi])


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The NLP's functions and Jacobians at one point (x, u, p)."""

    defect: Array  # F(x_k, u_k, p) − x_{k+1}, (N, nx)
    A: Array
    B: Array
    P: Array
    cost: float
    g: Array | None = None  # state inequalities (N+1, m) and their Jacobian G
    G: Array | None = None
    c: Array | None = None  # stage inequalities (N, q) and their Jacobians Cx, Cu
    Cx: Array | None = None
    Cu: Array | None = None

    @property
    def infeasibility(self) -> tuple[float, float]:
        """(max |defect|, max inequality violation ≥ 0)."""
        v = 0.0
        for vals in (self.g, self.c):
            if vals is not None and vals.size:
                v = max(v, float(np.max(vals)))
        return float(np.max(np.abs(self.defect))), max(v, 0.0)

    def theta(self, weights: Array) -> float:
        """Scaled ℓ1 infeasibility: Σ w|defect| + Σ max(g, 0) + Σ max(c, 0)."""
        th = float(weights @ np.abs(self.defect).ravel())
        for vals in (self.g, self.c):
            if vals is not None:
                th += float(np.sum(np.maximum(vals, 0.0)))
        return th


def evaluate(nlp: NLP, x: Array, u: Array, p: Array) -> Evaluation:
    """Dynamics defect and Jacobians, inequalities and their Jacobians, cost at (x, u, p)."""
    F, A, B, P = nlp.dynamics(x[:-1], u, p)
    g = G = c = Cx = Cu = None
    if nlp.state_ineq is not None:
        g, G = nlp.state_ineq(x)
    if nlp.stage_ineq is not None:
        c, Cx, Cu = nlp.stage_ineq(x[:-1], u)
    return Evaluation(F - x[1:], A, B, P, nlp.cost(x, u, p), g, G, c, Cx, Cu)


@dataclass(eq=False)
class SCPOutcome:
    """What the engine returns; the caller wraps it into a :class:`~scp_arm.results.result.Result`."""

    status: Status  # OPTIMAL, MAX_ITERATIONS or SOLVER_ERROR
    message: str
    x: Array
    u: Array
    p: Array
    cost: float
    iterations: int  # convex solves
    history: list[IterationRecord] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)  # [s] per phase, and counts
    penalty: float = math.nan
