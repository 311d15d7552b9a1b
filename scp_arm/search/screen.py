"""A batched screen of many starts on smooth coarse paths.

The global search must find the basin of the best local optimum among a hundred or more
starts; running the SCP engine from each costs tens to a hundred convex solves per start. The
screen instead solves, for all starts at once, a surrogate of the energy problem that is an
unconstrained nonlinear least-squares problem:

* the path θ(t) is a uniform cubic B-spline on M intervals; the boundary conditions fix two
  control points at each end, the M − 1 others per joint are the unknowns;
* the control is the inverse dynamics τ(t) = M(θ)θ̈ + c(θ, θ̇) + g(θ) of the spline (torque
  control) or θ̈(t) (acceleration control), so every path is dynamically consistent — there is
  no infeasibility to restore, which is what stalls the SCP from a poor start;
* the cost (1/T)∫‖u‖² dt is integrated by two Gauss–Legendre points per interval, the
  inequalities (θ2 bounds, ground, torque, acceleration and velocity limits) enter as quadratic
  penalties ρ·max(0, g)² at the same points. The quadrature is exact for the acceleration
  problem's cubics; for torques it lets a path look somewhat cheaper than it is (on the seed's
  move the screened swing costs 1.53 by the quadrature and 1.89 by a dense one) — the screen
  ranks basins, the SCP refinement gives the answer.

Newton's method with Levenberg–Marquardt damping (the exact Hessian: JᵀJ plus the residuals
times the inverse dynamics' second derivatives) runs on every start at once, numpy over a
leading start axis. A point of the path moves four control points, so the Hessian in the
unknowns is banded (half-bandwidth 7): it is assembled as its lower band and solved by banded
Cholesky (dense LU where the damped exact Hessian is not positive definite). The search refines
the best screened paths with the SCP engine on the problem's grid (:func:`fine_guess` turns a
spline into a guess there).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..methods.guesses import Guess
from ..model.arm import Array
from ..problem.definition import ControlMode, JointBC, Problem

__all__ = ["ScreenSettings", "Screened", "fine_guess", "screen"]

#: half-bandwidth of the Hessian in the unknowns (a point moves 4 control points of 2 angles)
BAND = 7
#: Gauss–Legendre points on [0, 1] and their weights
_GAUSS_S = 0.5 + 0.5 * np.array([-1.0, 1.0]) / np.sqrt(3.0)
_GAUSS_W = np.array([0.5, 0.5])


@dataclass(frozen=True)
class ScreenSettings:
    """Options of the screen."""

    intervals: int = 24  # M, spline intervals
    penalty: float = 1e4  # ρ of the inequality penalties (units of J per unit violation²)
    max_iterations: int = 150  # Newton iterations per start
    tol: float = 1e-9  # a start is done when an accepted step lowers its cost by less than this (relative)
    merge: float = 0.3  # [rad] a start this close to a cheaper one has joined its basin and stops (0: never;
    # measured on 93 moves: 0.1 and 0.3 give the same optima, 0.3 with 11 % fewer iterations; 0.7 loses two)


@dataclass(frozen=True)
class Screened:
    """One screened start: its surrogate cost, spline control points ``(M+3, 2)``, largest
    penalised violation, iterations, whether it converged, and whether it stopped near a cheaper
    start (``merged``: it had joined that start's basin)."""

    name: str
    cost: float
    control_points: Array
    violation: float
    iterations: int
    converged: bool
    merged: bool = False

    @property
    def intervals(self) -> int:
        """M, the spline's intervals."""
        return self.control_points.shape[0] - 3


def _basis(s: Array) -> Array:
    """Uniform cubic B-spline basis and its first two derivatives in s, ``(len(s), 3, 4)``."""
    s = np.asarray(s, float)
    b = np.stack([(1 - s) ** 3, 3 * s**3 - 6 * s**2 + 4, -3 * s**3 + 3 * s**2 + 3 * s + 1, s**3], axis=-1) / 6
    d = np.stack([-3 * (1 - s) ** 2, 9 * s**2 - 12 * s, -9 * s**2 + 6 * s + 3, 3 * s**2], axis=-1) / 6
    dd = np.stack([6 * (1 - s), 18 * s - 12, -18 * s + 6, 6 * s], axis=-1) / 6
    return np.stack([b, d, dd], axis=-2)


class _Spline:
    """The cubic B-spline paths of a problem: control points from the unknowns, evaluation."""

    def __init__(self, problem: Problem, intervals: int) -> None:
        assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
        self.M = intervals
        self.h = problem.T / intervals
        h = self.h
        th0, thM = np.asarray(problem.start.theta, float), np.asarray(problem.goal.theta, float)
        v0, vM = np.asarray(problem.start.dtheta, float), np.asarray(problem.goal.dtheta, float)
        # c0 = c2 − 2h v0 and (c0 + 4c1 + c2)/6 = θ0  →  c1 = 1.5 θ0 − 0.5 c2 + 0.5 h v0; the end alike
        M = intervals
        self.coef = np.ones(M + 3)  # control point i = coef_i · z[var_i] + const_i
        self.var = np.concatenate([[0, 0], np.arange(M - 1), [M - 2, M - 2]])
        self.coef[[1, M + 1]] = -0.5
        self.const = np.zeros((M + 3, 2))
        self.const[0], self.const[1] = -2 * h * v0, 1.5 * th0 + 0.5 * h * v0
        self.const[M + 2], self.const[M + 1] = 2 * h * vM, 1.5 * thM - 0.5 * h * vM

    def control_points(self, z: Array) -> Array:
        """``(S, M+3, 2)`` from the unknowns ``(S, M−1, 2)``."""
        return self.coef[None, :, None] * z[:, self.var] + self.const

    def unknowns(self, theta: Array) -> Array:
        """Least-squares fit of the unknowns ``(S, M−1, 2)`` to angles at the M + 1 knots ``(S, M+1, 2)``."""
        M = self.M
        a = np.zeros((M + 1, M + 3))
        for j in range(M + 1):
            a[j, j:j + 3] = (1 / 6, 4 / 6, 1 / 6)
        amap = a * self.coef[None, :]
        g = np.zeros((M + 1, M - 1))
        for i in range(M + 3):
            g[:, self.var[i]] += amap[:, i]
        rhs = theta - np.einsum("ji,ik->jk", a, self.const)[None]
        return np.einsum("uj,sjk->suk", np.linalg.pinv(g), rhs)

    def evaluate(self, cp: Array, t: Array) -> tuple[Array, Array, Array]:
        """θ, θ̇, θ̈ ``(len(t), 2)`` of one spline (control points ``(M+3, 2)``) at times t [s]."""
        x = np.clip(np.asarray(t, float) / self.h, 0.0, self.M)
        j = np.minimum(x.astype(int), self.M - 1)
        basis = _basis(x - j)  # (n, 3, 4)
        pts = cp[j[:, None] + np.arange(4)]  # (n, 4, 2)
        out = np.einsum("nqi,nik->nqk", basis, pts)
        return out[:, 0], out[:, 1] / self.h, out[:, 2] / self.h**2


class _Terms:
    """The residual blocks of one evaluation at P points of S starts, collected term by term:
    values ``(S, P, r)``, their derivatives in the points' (θ, θ̇, θ̈) ``(S, P, r, 6)`` (only with
    ``derivatives``), the sum of the residuals' second-order terms and the largest violation."""

    def __init__(self, shape: tuple[int, ...], derivatives: bool, sr: float) -> None:
        self.shape, self.derivatives, self.sr = shape, derivatives, sr
        self.res: list[Array] = []
        self.jacs: list[Array] = []
        self.second: Array | None = None
        self.viol = np.zeros(shape[0])

    def unit(self, which: int) -> Array:
        """∂(θ, θ̇ or θ̈ for ``which`` = 0, 1, 2)/∂(θ, θ̇, θ̈): ``(S, P, 2, 6)``."""
        e = np.zeros((2, 6))
        e[:, 2 * which:2 * which + 2] = np.eye(2)
        return np.broadcast_to(e, self.shape + (2, 6))

    def add(self, values: Array, jac: Callable[[], Array], second: Callable[[], Array] | None = None) -> None:
        """A block of residuals; its derivatives (and second-order term) evaluated only when needed."""
        self.res.append(values)
        if self.derivatives:
            self.jacs.append(jac())
            if second is not None:
                self._add_second(second())

    def _add_second(self, h: Array) -> None:
        self.second = h if self.second is None else self.second + h

    def penalty(self, excess: Array, jac: Callable[[], Array]) -> bool:
        """√ρ·max(0, excess) with ``jac`` = ∂excess; nothing (False) when no component is positive:
        zero residuals add nothing to the cost, JᵀJ or Jᵀr."""
        active = excess > 0
        if not active.any():
            return False
        self.viol = np.maximum(self.viol, np.max(np.where(active, excess, 0.0), axis=(1, 2)))
        self.add(self.sr * np.where(active, excess, 0.0), lambda: self.sr * jac() * active[..., None])
        return True

    def limit(self, values: Array, limit: Any, jac: Callable[[], Array],
              hessian: Callable[[Array], Array] | None = None) -> None:
        """|values| ≤ limit as two penalties; ``hessian(w)`` = ∇²(wᵀ values) when values are nonlinear
        (their penalty's second-order term ρ Σ excess·∇²(±values))."""
        lim = np.asarray(limit, float)
        excess = np.concatenate([values - lim, -values - lim], axis=-1)

        def both() -> Array:
            jv = jac()
            return np.concatenate([jv, -jv], axis=2)
        if self.penalty(excess, both) and hessian is not None and self.derivatives:
            over = np.maximum(excess, 0.0)
            self._add_second(hessian(self.sr**2 * (over[..., :2] - over[..., 2:])))

    def result(self) -> tuple[Array, Array | None, Array | None, Array]:
        jac = np.concatenate(self.jacs, axis=2) if self.derivatives else None
        return np.concatenate(self.res, axis=2), jac, self.second, self.viol


class _Surrogate:
    """Residuals, Jacobians and Hessians of the screen's least squares, batched over starts."""

    def __init__(self, problem: Problem, intervals: int, penalty: float) -> None:
        self.p, self.M = problem, intervals
        self.spline = _Spline(problem, intervals)
        M, h = intervals, self.spline.h
        # evaluation points: the Gauss points of every interval (cost and penalties)
        g = len(_GAUSS_S)
        s = np.tile(_GAUSS_S, M)
        self.interval = np.repeat(np.arange(M), g)
        w = np.tile(_GAUSS_W, M) / M  # Σ w u² = (1/T)∫‖u‖² dt
        self.sw = np.sqrt(w)[None, :, None]
        self.sr = np.sqrt(penalty)
        # (θ, θ̇, θ̈) of a point from its 4 control points, per angle: (P, 3, 4) → (P, 6, 8)
        self.basis = _basis(s) * np.array([1.0, 1 / h, 1 / h**2])[None, :, None]  # (P, 3, 4)
        self.L = np.einsum("pqi,ab->pqaib", self.basis, np.eye(2)).reshape(len(s), 6, 8)
        self._scatter()

    def _scatter(self) -> None:
        """Sparse maps from a point's (θ, θ̇, θ̈) Hessian (6 × 6) and gradient (6) to the banded
        Hessian of the unknowns, to its diagonal, and to the gradient of the unknowns."""
        from scipy.sparse import block_diag, csr_matrix

        sp, n, P, kd = self.spline, 2 * (self.M - 1), len(self.interval), BAND
        cp = self.interval[:, None] + np.arange(4)  # (P, 4) control point indices
        var = (2 * sp.var[cp][..., None] + np.arange(2)).reshape(P, 8)
        coef = np.repeat(sp.coef[cp], 2, axis=1).reshape(P, 8)
        i, j = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
        rows = np.arange(P * 64)
        data = (coef[:, i] * coef[:, j]).ravel()
        row, col = var[:, i].ravel(), var[:, j].ravel()
        # the lower band: entry (row, col), row ≥ col, at [col, row − col] of an (n, kd + 1) array
        # (LAPACK's lower band storage, transposed); the upper triangle's products are its mirror
        low = row >= col
        assert np.all(row - col <= kd)
        scatter_h = csr_matrix((data[low], (col[low] * (kd + 1) + (row - col)[low], rows[low])),
                               shape=(n * (kd + 1), P * 64))
        diag = row == col  # the products that land on the diagonal
        scatter_d = csr_matrix((data[diag], (row[diag], rows[diag])), shape=(n, P * 64))
        scatter_g = csr_matrix((coef.ravel(), (var.ravel(), np.arange(P * 8))), shape=(n, P * 8))
        # composed with the chain rule of each point, vec(Lᵀ X L) = (Lᵀ ⊗ Lᵀ) vec(X) and Lᵀ g: the maps
        # take a point's (θ, θ̇, θ̈) Hessian (36 entries) and gradient (6) straight to the unknowns
        lt = np.swapaxes(self.L, 1, 2)
        kron = block_diag([np.kron(m, m) for m in lt], format="csr")
        self.map_h = (scatter_h @ kron).tocsr()
        self.map_d = (scatter_d @ kron).tocsr()
        self.map_g = (scatter_g @ block_diag(list(lt), format="csr")).tocsr()

    def residuals(self, z: Array, derivatives: bool = True) -> tuple[Array, Array | None, Array | None, Array]:
        """(r ``(S, P, R)``: R residuals per point; their derivatives with respect to the point's
        (θ, θ̇, θ̈) ``(S, P, R, 6)``; Σ r_i ∇²r_i of the residuals in the same coordinates
        ``(S, P, 6, 6)`` (None when they are linear; the ground's penalty is Gauss–Newton only);
        largest penalised violation ``(S,)``). Without ``derivatives`` the two middle entries are None."""
        cp = self.spline.control_points(z)[:, self.interval[:, None] + np.arange(4)]  # (S, P, 4, 2)
        q = self.basis[None] @ cp
        th, dth, ddth = q[:, :, 0], q[:, :, 1], q[:, :, 2]
        terms = _Terms(th.shape[:2], derivatives, self.sr)
        tau, tau_jac = self._objective(terms, th, dth, ddth)
        self._penalties(terms, th, dth, ddth, tau, tau_jac)
        return terms.result()

    def _objective(self, terms: _Terms, th: Array, dth: Array,
                   ddth: Array) -> tuple[Array | None, Callable[[], Array] | None]:
        """The cost's residuals √w·u at the Gauss points; returns τ and its derivatives when a
        torque term needs them (torque control or a torque limit), else (None, None)."""
        p, arm = self.p, self.p.arm
        if p.control is not ControlMode.TORQUE and p.constraints.tau_max is None:
            terms.add(ddth * self.sw, lambda: terms.unit(2) * self.sw[..., None])
            return None, None
        if terms.derivatives:
            tau, tau_jac = arm.inverse_dynamics_jacobian(th, dth, ddth)  # (S, P, 2), (S, P, 2, 6)
        else:
            tau = arm.inverse_dynamics(th, dth, ddth)
        if p.control is ControlMode.TORQUE:
            # an undriven joint's torque must vanish: its residual weighs as a penalty, not as effort
            sw = self.sw if arm.fully_actuated else self.sw * np.where(arm.actuated, 1.0, self.sr)
            terms.add(tau * sw, lambda: tau_jac * sw[..., None],
                      lambda: arm.inverse_dynamics_hessian(th, dth, ddth, tau * sw**2))
        else:
            terms.add(ddth * self.sw, lambda: terms.unit(2) * self.sw[..., None])
        return tau, (lambda: tau_jac)

    def _penalties(self, terms: _Terms, th: Array, dth: Array, ddth: Array, tau: Array | None,
                   tau_jac: Callable[[], Array] | None) -> None:
        """The inequalities' penalties: θ2 bounds, ground, acceleration, velocity and torque limits."""
        arm, c = self.p.arm, self.p.constraints
        for j, bounds in enumerate(c.angle_bounds):
            if bounds is None:
                continue
            lo, hi = bounds
            tj = th[..., j:j + 1]
            if tj.max() > hi or tj.min() < lo:  # (the common case, inside: nothing to add)
                ej = np.zeros((2, 6))
                ej[0, j], ej[1, j] = 1.0, -1.0
                terms.penalty(np.concatenate([tj - hi, lo - tj], axis=-1), partial(np.broadcast_to, ej,
                                                                                   th.shape[:2] + (2, 6)))
        if c.ground:
            y = np.stack([arm.elbow_position(th)[..., 1], arm.ee_position(th)[..., 1]], axis=-1)

            def j_ground() -> Array:
                dy = np.stack([arm.elbow_jacobian(th)[..., 1, :], arm.ee_jacobian(th)[..., 1, :]], axis=-2)
                return -np.concatenate([dy, np.zeros(dy.shape[:-1] + (4,))], axis=-1)
            terms.penalty(c.ground_margin - y, j_ground)
        if c.amax is not None:
            terms.limit(ddth, c.amax, lambda: terms.unit(2))
        if c.vmax is not None:
            terms.limit(dth, c.vmax, lambda: terms.unit(1))
        if c.tau_max is not None:
            assert tau is not None and tau_jac is not None
            terms.limit(tau, c.tau_max, tau_jac, lambda w: arm.inverse_dynamics_hessian(th, dth, ddth, w))

    def normal_equations(self, r: Array, jac: Array, second: Array | None) -> tuple[Array, Array, Array]:
        """(the lower band of JᵀJ + Σ r_i ∇²r_i ``(S, n, BAND + 1)``: [s, j, d] is entry (j + d, j); the
        diagonal of JᵀJ ``(S, n)``; Jᵀr ``(S, n)``), n = 2(M − 1), from the points' residuals
        ``(S, P, R)``, their derivatives in the points' (θ, θ̇, θ̈) ``(S, P, R, 6)`` and the
        second-order terms ``(S, P, 6, 6)``. :func:`band_to_dense` gives the full matrix."""
        S, n = r.shape[0], 2 * (self.M - 1)
        gn = np.swapaxes(jac, -1, -2) @ jac  # (S, P, 6, 6)
        g6 = np.einsum("spr,spri->spi", r, jac).reshape(S, -1)
        gn_flat = gn.reshape(S, -1)
        full = gn_flat if second is None else gn_flat + second.reshape(S, -1)
        band = (self.map_h @ full.T).T.reshape(S, n, BAND + 1)
        return band, (self.map_d @ gn_flat.T).T, (self.map_g @ g6.T).T


def band_to_dense(band: Array) -> Array:
    """The symmetric matrices ``(S, n, n)`` of lower bands ``(S, n, kd + 1)`` ([s, j, d] = entry (j + d, j))."""
    S, n, k = band.shape
    out = np.zeros((S, n, n))
    for d in range(k):
        j = np.arange(n - d)
        out[:, j + d, j] = band[:, : n - d, d]
        out[:, j, j + d] = band[:, : n - d, d]
    return out


def _solve_band(band: Array, rhs: Array) -> Array:
    """x with A x = rhs for each symmetric banded A (lower bands ``(S, n, kd + 1)``): banded
    Cholesky, or dense LU where A is not positive definite (the exact Hessian far from a minimum)."""
    from scipy.linalg.lapack import dpbsv

    x = np.zeros_like(rhs)
    indefinite = []
    for s in range(len(rhs)):
        _, xs, info = dpbsv(band[s].T, rhs[s], lower=1)  # band[s].T: LAPACK's (kd + 1, n), Fortran order
        if info == 0:
            x[s] = xs
        else:
            indefinite.append(s)
    if indefinite:
        x[indefinite] = np.linalg.solve(band_to_dense(band[indefinite]), rhs[indefinite][..., None])[..., 0]
    return x


def screen(problem: Problem, paths: list[tuple[str, Array]], settings: ScreenSettings | None = None) -> list[Screened]:
    """Damped Newton on the surrogate from every start at once; ``paths`` are (name, θ at the
    M + 1 knots ``(M+1, 2)``) with M = ``settings.intervals``, ends as the problem's. A start
    that comes within ``merge`` [rad] of a cheaper one stops there (it has joined its basin)."""
    st = settings or ScreenSettings()
    sur = _Surrogate(problem, st.intervals, st.penalty)
    M = st.intervals
    z = sur.spline.unknowns(np.stack([np.asarray(t, float) for _, t in paths]))
    S = z.shape[0]

    def newton_system(zz: Array) -> tuple[Array, Array, Array, Array, Array]:
        """(cost, violation, Hessian, diagonal of JᵀJ, gradient) at the unknowns ``zz``."""
        r, jac, second, viol = sur.residuals(zz)
        assert jac is not None
        return (np.einsum("spr,spr->s", r, r), viol, *sur.normal_equations(r, jac, second))

    cost, viol, hess, diag, grad = newton_system(z)
    lam = np.full(S, 1e-3)
    its = np.zeros(S, dtype=int)
    done = np.zeros(S, dtype=bool)
    converged = np.zeros(S, dtype=bool)
    merged = np.zeros(S, dtype=bool)
    for it in range(st.max_iterations):
        act = np.nonzero(~done)[0]
        if act.size == 0:
            break
        lhs = hess[act]
        lhs[:, :, 0] += lam[act, None] * np.maximum(diag[act], 1e-9)
        step = _solve_band(lhs, -grad[act])
        descent = np.einsum("si,si->s", step, grad[act]) < 0
        z_try = z[act] + step.reshape(-1, M - 1, 2)
        r_try = sur.residuals(z_try, derivatives=False)[0]
        c_try = np.einsum("spr,spr->s", r_try, r_try)
        better = descent & (c_try < cost[act])
        its[act] += 1
        small = better & ((cost[act] - c_try) <= st.tol * np.maximum(cost[act], 1e-12))
        converged[act[small]] = True
        done[act[small | (~better & (lam[act] > 1e10))]] = True
        lam[act] = np.where(better, np.maximum(lam[act] / 3, 1e-12), lam[act] * 8)
        acc = act[better & ~small]  # a converged start keeps its last point without new derivatives
        z[act[small]] = z_try[small]
        cost[act[small]] = c_try[small]
        if acc.size:
            z[acc] = z_try[better & ~small]
            cost[acc], viol[acc], hess[acc], diag[acc], grad[acc] = newton_system(z[acc])
        if st.merge > 0 and it % 5 == 4:
            merged |= _merge(z, cost, done, st.merge)
    if np.any(converged):  # the violation at the converged points
        ended = np.nonzero(converged)[0]
        viol[ended] = sur.residuals(z[ended], derivatives=False)[3]
    cps = sur.spline.control_points(z)
    return [Screened(name, float(cost[s]), cps[s], float(viol[s]), int(its[s]), bool(converged[s]), bool(merged[s]))
            for s, (name, _) in enumerate(paths)]


def _merge(z: Array, cost: Array, done: NDArray[np.bool_], tol: float) -> NDArray[np.bool_]:
    """Stop every running start within ``tol`` (max-norm of the unknowns) of a cheaper one; which stopped."""
    stopped = np.zeros(len(done), dtype=bool)
    act = np.nonzero(~done)[0]
    if act.size < 2:
        return stopped
    order = act[np.argsort(cost[act])]
    zz = z[order].reshape(len(order), -1)
    dist = np.max(np.abs(zz[:, None, :] - zz[None, :, :]), axis=2)
    near_cheaper = np.any(np.tril(dist < tol, k=-1), axis=1)
    stopped[order[near_cheaper]] = True
    done |= stopped
    return stopped


def fine_guess(problem: Problem, screened: Screened) -> Guess:
    """A guess on the problem's grid from a screened spline: states at the nodes, controls (ZOH)
    at mid-interval (inverse dynamics under torque control)."""
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    N, T = problem.N, problem.T
    sp = _Spline(problem, screened.intervals)
    pos, vel, _ = sp.evaluate(screened.control_points, np.linspace(0.0, T, N + 1, dtype=float))
    x = np.concatenate([pos, vel], axis=1)
    x[0], x[-1] = problem.start.state, problem.goal.state
    pm, vm, am = sp.evaluate(screened.control_points, (np.arange(N, dtype=float) + 0.5) * (T / N))
    u = problem.arm.inverse_dynamics(pm, vm, am) if problem.control is ControlMode.TORQUE else am
    return Guess(f"{screened.name} (spline M = {sp.M})", x, u, T,
                 f"screened as a {sp.M}-interval spline from {screened.name}")
