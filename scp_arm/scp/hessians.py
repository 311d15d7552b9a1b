"""Second derivatives for the QP Hessian and the polish, and the test of second-order sufficiency.

The Jacobians are exact (analytic, chained through the integrator). The curvature ∇²(μᵀF) is
exact in (x_k, u_k) when the NLP gives ``dynamics_hessian`` (the RK4 map's, from the model's
closed forms), else formed by forward differences of the Jacobians; its parameter columns (h of
free final time) are always differences. The inequalities' curvature is by differences.
x ``(N+1, nx)``, u ``(N, nu)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._io import c_output_silenced
from .program import NLP
from .types import Array

__all__ = ["dynamics_hessian", "inequality_hessian", "reduced_hessian_positive"]


def _forward_differences(grad: Callable[[Array, Array, int], Array], x: Array, u: Array,
                         eps: Array) -> tuple[Array, Array]:
    """A per-interval gradient and its forward-difference Jacobian over the first ``eps.size``
    components of (x_k, u_k), all ``eps.size + 1`` evaluations in one batched call (the rows are
    independent intervals). ``grad(xb, ub, copies)`` gets x, u stacked ``copies`` times and
    returns ``(copies·n, q)``. Returns (gradient ``(n, q)``, Jacobian ``(n, q, eps.size)``).
    """
    n, nx, nu, m = x.shape[0], x.shape[1], u.shape[1], eps.size
    shift = np.zeros((m + 1, nx + nu))
    shift[1:, :m] = np.diag(eps)
    xb = (x[None] + shift[:, None, :nx]).reshape(-1, nx)
    ub = (u[None] + shift[:, None, nx:]).reshape(-1, nu)
    g = grad(xb, ub, m + 1).reshape(m + 1, n, -1)
    return g[0], ((g[1:] - g[0]) / eps[:, None, None]).transpose(1, 2, 0)


def _weighted(w: Array, copies: int, *jacs: Array) -> Array:
    """Σ_i w_ki ∂_j of each Jacobian, with w stacked ``copies`` times, concatenated over j."""
    ww = np.tile(w, (copies, 1))
    return np.concatenate([np.einsum("ki,kij->kj", ww, J) for J in jacs], axis=1)


def dynamics_hessian(nlp: NLP, x: Array, u: Array, p: Array, w: Array, eps: Array) -> Array:
    """∇²_{(x_k, u_k, p)} (w_kᵀ F(x_k, u_k, p)) for every interval, ``(N, nz, nz)``, symmetrised.

    x ``(N, nx)`` (nodes 0..N−1), w ``(N, nx)``, eps the difference step per component of (x, u, p).
    """
    nx, nu, n_p = nlp.nx, nlp.nu, nlp.n_p
    nz, n = nx + nu + n_p, x.shape[0]
    hess = np.zeros((n, nz, nz))

    def gradient(xx: Array, uu: Array, pp: Array, copies: int) -> Array:
        _, A, B, P = nlp.dynamics(xx, uu, pp)
        return _weighted(w, copies, A, B, *([P] if n_p else []))

    m = nx + nu
    exact = nlp.dynamics_hessian
    if exact is not None:
        hess[:, :m, :m] = exact(x, u, p, w)
        g0 = gradient(x, u, p, 1) if n_p else np.zeros(0)
    else:
        g0, hess[:, :, :m] = _forward_differences(lambda xx, uu, c: gradient(xx, uu, p, c), x, u, eps[:m])
    for j in range(m, nz):  # the parameters, shared by every interval: one call each
        dp = np.zeros(n_p)
        dp[j - m] = eps[j]
        hess[:, :, j] = (gradient(x, u, p + dp, 1) - g0) / eps[j]
        if exact is not None:  # its row is the column (the exact block has no parameter rows of its own)
            hess[:, j, :m] = hess[:, :m, j]
    return 0.5 * (hess + hess.transpose(0, 2, 1))


def inequality_hessian(nlp: NLP, x: Array, u: Array, lam_g: Array | None, lam_c: Array | None,
                       eps: Array) -> Array:
    """Σ λ ∇² of the nonconvex inequalities per interval, ``(N, nz, nz)`` over (x_k, u_k, p).

    ``lam_g`` ``(N+1, m)`` weighs the state inequalities at nodes 0..N−1 (node N has no interval
    block; its curvature is left out of the model), ``lam_c`` ``(N, q)`` the stage inequalities.
    """
    nx, nu, n_p = nlp.nx, nlp.nu, nlp.n_p
    n = u.shape[0]
    hess = np.zeros((n, nx + nu + n_p, nx + nu + n_p))
    state_ineq, stage_ineq = nlp.state_ineq, nlp.stage_ineq
    if state_ineq is not None and lam_g is not None and np.any(lam_g[:n]):
        lg = lam_g[:n]

        def grad_g(xx: Array, _uu: Array, copies: int) -> Array:
            return _weighted(lg, copies, state_ineq(xx)[1])

        hess[:, :nx, :nx] = _forward_differences(grad_g, x[:n], u, eps[:nx])[1]
    if stage_ineq is not None and lam_c is not None and np.any(lam_c):
        lc = lam_c

        def grad_c(xx: Array, uu: Array, copies: int) -> Array:
            return _weighted(lc, copies, *stage_ineq(xx, uu)[1:])

        hess[:, :nx + nu, :nx + nu] += _forward_differences(grad_c, x[:n], u, eps[:nx + nu])[1]
    return 0.5 * (hess + hess.transpose(0, 2, 1))


def reduced_hessian_positive(hess: sp.csc_matrix, jac: sp.csc_matrix, rho: float | None = None) -> bool:
    """Second-order sufficiency: is dᵀ H d > 0 for every d ≠ 0 with J d = 0?

    Checked as positive definiteness of H + ρJᵀJ (Finsler's lemma: PD for some ρ implies the
    claim), read off the pivots of a symmetric LDLᵀ-type factorisation (SuperLU in symmetric
    mode, no off-diagonal pivoting: the pivot signs are the inertia by Sylvester's law).
    A ``False`` is inconclusive only in the sense that a larger ρ might succeed.
    """
    if rho is None:
        hmax = float(abs(hess).max()) if hess.nnz else 1.0
        jmax = float(abs(jac).max()) if jac.nnz else 1.0
        rho = 1e4 * (1.0 + hmax) / (jmax * jmax)
    m = sp.csc_matrix(hess + rho * (jac.T @ jac))
    try:
        with c_output_silenced():
            lu = spla.splu(m, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:
        return False
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return False  # pragma: no cover - SuperLU pivoted off the diagonal: no inertia to read
    return bool(np.all(lu.U.diagonal() > 0.0))
