"""Discrete transcriptions of a :class:`~scp_arm.problem.state_space.StateSpaceModel` (``scp_arm/docs/problem.md``).

N uniform intervals of length h, zero-order-hold controls u_0..u_{N−1}, states at
the N+1 nodes: x_{k+1} = F(x_k, u_k).

* :func:`zoh` — exact discretisation of a linear model (matrix exponential);
* :class:`RK4` — classic Runge–Kutta steps (``substeps`` per interval) of any
  model, with Jacobians chained exactly through the stages (no finite differences).

Shapes: ``x`` ``(K, nx)``, ``u`` ``(K, nu)``; Jacobians ``(K, nx, nx)`` and ``(K, nx, nu)``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidParameterError
from ..model.arm import Array
from .state_space import StateSpaceModel

__all__ = ["RK4", "LinearStep", "double_integrator_rollout", "end_state_map", "zoh"]


def double_integrator_rollout(theta0: ArrayLike, v0: ArrayLike, u: Array, h: float) -> Array:
    """Exact ZOH rollout of θ̈ = u from (θ0, v0): x ``(N+1, 4)`` for u ``(N, 2)`` and step h [s]."""
    v0 = np.asarray(v0, dtype=float)
    v = np.concatenate([v0[None], v0 + h * np.cumsum(u, axis=0)])
    th = np.concatenate([np.zeros((1, 2)), np.cumsum(h * v[:-1] + 0.5 * h * h * u, axis=0)])
    return np.concatenate([np.asarray(theta0, dtype=float) + th, v], axis=1)


def end_state_map(n: int, h: float) -> Array:
    """G ``(2, N)`` of the double integrator's end state under ZOH controls u ``(N, ·)`` over step h
    [s], per joint: v_N − v_0 = (G u)_0 = h Σ u_k and θ_N − θ_0 − N h v_0 = (G u)_1 = h² Σ (N − k − ½) u_k."""
    k = np.arange(n)
    return np.stack([np.full(n, h), h * h * (n - k - 0.5)])


class _Sweep(NamedTuple):
    """One one-substep RK4 sweep with Jacobians: its point, whether it has ∂F/∂h, the stage inputs,
    (f, ∂f/∂x, ∂f/∂u) per stage, ∂k_j/∂x and ∂k_j/∂u of the first three stages, its result."""

    key: tuple[Any, ...]
    with_h: bool
    inputs: list[Array]
    fjs: list[Any]
    kxs: list[Array]
    kus: list[Array]
    result: tuple[Array, Array, Array, Array]


#: the last sweep (at most one): RK4.hessian at the same point (the SCP's exact Hessian at the
#: iterate whose Jacobians it has, the polish's at its Newton point) reuses its stages,
#: jacobians_h at the same point again (the KKT check of the returned point) its result
_LOCAL = threading.local()


def _last() -> list[_Sweep]:
    """This thread's last sweep (a list of at most one): per thread, so that solves in threads never
    read each other's stages."""
    sweeps = getattr(_LOCAL, "sweeps", None)
    if sweeps is None:
        sweeps = _LOCAL.sweeps = []
    return sweeps

#: θ̈ = u as ẋ = Ax + Bu with x = (θ, θ̇)
_DI_A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), np.zeros((2, 2))]])
_DI_B = np.vstack([np.zeros((2, 2)), np.eye(2)])


def zoh(a: ArrayLike, b: ArrayLike, h: float) -> tuple[Array, Array]:
    """Exact ZOH discretisation (Ad, Bd) of ẋ = Ax + Bu over a step h [s].

    exp([[A, B], [0, 0]] h) = [[Ad, Bd], [0, I]]; for the double integrator θ̈ = u the closed form
    Ad = [[I, hI], [0, I]], Bd = [[h²/2 I], [h I]] (no matrix exponential).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if not (np.isfinite(h) and h > 0):
        raise InvalidParameterError("h", h, "must be a finite number > 0")
    if np.array_equal(a, _DI_A) and np.array_equal(b, _DI_B):  # the closed form, no matrix exponential
        eye = np.eye(2)
        return np.block([[eye, h * eye], [0 * eye, eye]]), np.vstack([0.5 * h * h * eye, h * eye])
    nx, nu = b.shape
    big = np.zeros((nx + nu, nx + nu))
    big[:nx, :nx] = a
    big[:nx, nx:] = b
    e = scipy.linalg.expm(big * h)
    return e[:nx, :nx], e[:nx, nx:]


@dataclass(frozen=True, eq=False)
class LinearStep:
    """x_{k+1} = Ad x_k + Bd u_k (exact for a linear model under ZOH)."""

    ad: Array
    bd: Array

    @classmethod
    def of(cls, model: StateSpaceModel, h: float) -> LinearStep:
        fx, fu = model.jacobians(np.zeros(model.nx), np.zeros(model.nu))
        ad, bd = zoh(fx, fu, h)
        return cls(ad, bd)

    def __call__(self, x: ArrayLike, u: ArrayLike) -> Array:
        return np.asarray(x, float) @ self.ad.T + np.asarray(u, float) @ self.bd.T

    def jacobians(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array, Array]:
        """(F(x, u), ∂F/∂x, ∂F/∂u) broadcast over the leading dimension of x."""
        xn = self(x, u)
        lead = xn.shape[:-1]
        return (xn, np.broadcast_to(self.ad, lead + self.ad.shape).copy(),
                np.broadcast_to(self.bd, lead + self.bd.shape).copy())

    def dh(self, model: StateSpaceModel, x: ArrayLike, u: ArrayLike) -> Array:
        """∂F/∂h = e^{Ah}(Ax + Bu) = Ad·f(x, u): the derivative of the exact step in its length."""
        return model.f(x, u) @ self.ad.T


@dataclass(frozen=True)
class RK4:
    """``substeps`` classic RK4 steps of length h/substeps over one interval of length h [s].

    ``substeps`` is one count for every interval, or one count per interval (a sequence of K
    integers; x and u then have the leading dimension K): interval k takes s_k steps of h/s_k.
    """

    model: StateSpaceModel
    h: float
    substeps: int | tuple[int, ...] = 1

    def __post_init__(self) -> None:
        if not (np.isfinite(self.h) and self.h > 0):
            raise InvalidParameterError("h", self.h, "must be a finite number > 0")
        if isinstance(self.substeps, (tuple, list, np.ndarray)):
            counts = tuple(int(c) for c in self.substeps)
            if not counts or any(c < 1 or c != s for c, s in zip(counts, self.substeps)):
                raise InvalidParameterError("substeps", self.substeps, "must be integers >= 1")
            # one count for all: the uniform code path (bit for bit the same as an integer)
            object.__setattr__(self, "substeps", counts[0] if len(set(counts)) == 1 else counts)
        elif int(self.substeps) != self.substeps or self.substeps < 1:
            raise InvalidParameterError("substeps", self.substeps, "must be an integer >= 1")

    @property
    def per_interval(self) -> bool:
        """Do the intervals take different substep counts?"""
        return isinstance(self.substeps, tuple)

    def __call__(self, x: ArrayLike, u: ArrayLike) -> Array:
        """F(x, u): the state after one interval, ``(..., nx)``."""
        if isinstance(self.substeps, tuple):
            return _grid_flow(self.model, self.h, self.substeps, x, u)
        f = self.model.f
        dt = self.h / self.substeps
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        for _ in range(self.substeps):
            k1 = f(x, u)
            k2 = f(x + 0.5 * dt * k1, u)
            k3 = f(x + 0.5 * dt * k2, u)
            k4 = f(x + dt * k3, u)
            x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    def jacobians(self, x: ArrayLike, u: ArrayLike) -> tuple[Array, Array, Array]:
        """(F(x, u), ∂F/∂x ``(..., nx, nx)``, ∂F/∂u ``(..., nx, nu)``), exact.

        Stage j: k_j = f(x + c_j dt k_{j−1}, u), so
        ∂k_j/∂x = A_j (I + c_j dt ∂k_{j−1}/∂x),  ∂k_j/∂u = A_j c_j dt ∂k_{j−1}/∂u + B_j;
        substeps compose by the chain rule.
        """
        xn, jx, ju, _ = self.jacobians_h(x, u, with_h=False)
        return xn, jx, ju

    def hessian(self, x: ArrayLike, u: ArrayLike, w: ArrayLike) -> Array:
        """∇²(wᵀF) with respect to (x, u) for weights w ``(..., nx)``, ``(..., nx + nu, nx + nu)``, exact.

        F is linear in the stage values k_j = f(x_j, u) except through f, so the Hessian is the sum
        over the 4·substeps evaluations of f of G_jᵀ ∇²(k̄_jᵀ f)(x_j, u) G_j: G_j = ∂(x_j, u)/∂(x, u)
        from the forward sweep, k̄_j = ∂(wᵀF)/∂k_j from a reverse sweep through the stages.
        """
        if isinstance(self.substeps, tuple):
            return _grid_hessian(self.model, self.h, self.substeps, x, u, w)
        m = self.model
        nx, nu = m.nx, m.nu
        dt = self.h / self.substeps
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1], np.shape(w)[:-1])
        x, u = np.broadcast_to(x, lead + (nx,)), np.broadcast_to(u, lead + (nu,))
        coef = (0.5, 0.5, 1.0)
        weights = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)
        swept = self._last_sweep(x, u)
        if swept is not None:  # the forward sweep of the last jacobians_h at this (x, u): its stages
            inputs, fjs, kxs, kus = swept
            g0 = np.zeros(lead + (nx, nx + nu))
            g0[..., :, :nx] = np.eye(nx)
            grads = [g0]
            for c, kx, ku in zip(coef, kxs, kus):
                gs = np.empty(lead + (nx, nx + nu))
                gs[..., :, :nx] = (c * dt) * kx
                gs[..., :, :nx] += np.eye(nx)
                gs[..., :, nx:] = (c * dt) * ku
                grads.append(gs)
        else:
            g = np.zeros(lead + (nx, nx + nu))  # ∂x_j/∂(x, u) of the current stage input
            g[..., :, :nx] = np.eye(nx)
            inputs, grads, fjs = [], [], []  # per substep and stage: x_j, G_j's state rows, (f, ∂f/∂x, ∂f/∂u) at x_j
            for _ in range(self.substeps):
                x_sub, g_sub = x, g
                k_sum, gk_sum = np.zeros_like(x), np.zeros_like(g)
                xs, gs = x_sub, g_sub
                for j in range(4):
                    fj = m.f_and_jacobians(xs, u)
                    k, a, b = fj
                    gk = a @ gs
                    gk[..., :, nx:] += b
                    inputs.append(xs)
                    grads.append(gs)
                    fjs.append(fj)
                    k_sum, gk_sum = k_sum + weights[j] * k, gk_sum + weights[j] * gk
                    if j < 3:
                        xs, gs = x_sub + coef[j] * dt * k, g_sub + coef[j] * dt * gk
                x, g = x_sub + dt * k_sum, g_sub + dt * gk_sum
        # reverse sweep: the adjoint of every stage value k_j
        lam = np.broadcast_to(np.asarray(w, dtype=float), lead + (nx,))
        kbar: list[Array] = [np.zeros(0)] * len(inputs)
        for i in reversed(range(self.substeps)):
            base = 4 * i
            lam_x = lam.copy()  # x_{i+1} = x_i + dt Σ b_j k_j, x_j = x_i + c_j dt k_{j−1}
            carry = np.zeros_like(lam)
            for j in reversed(range(4)):
                kb = dt * weights[j] * lam + carry
                kbar[base + j] = kb
                xb = np.einsum("...ji,...j->...i", fjs[base + j][1], kb)  # adjoint of x_j
                lam_x = lam_x + xb
                if j:
                    carry = coef[j - 1] * dt * xb
            lam = lam_x
        hess = np.zeros(lead + (nx + nu, nx + nu))
        eye_u = np.zeros((nu, nx + nu))
        eye_u[:, nx:] = np.eye(nu)
        for xs, gs, kb, fj in zip(inputs, grads, kbar, fjs):
            full = np.concatenate([gs, np.broadcast_to(eye_u, lead + (nu, nx + nu))], axis=-2)  # ∂(x_j, u)/∂(x, u)
            hess += np.swapaxes(full, -1, -2) @ m.f_hessian(xs, u, kb, fj) @ full
        return hess

    def jacobians_h(self, x: ArrayLike, u: ArrayLike, with_h: bool = True) -> tuple[Array, Array, Array, Array]:
        """As :meth:`jacobians`, plus ∂F/∂h ``(..., nx)`` (free final time: h is a variable; zero
        without ``with_h``, which skips it).

        With dt = h/s and stage inputs x_s = x + c dt k_prev:
        ∂x_s/∂h = ∂x/∂h + (c/s) k_prev + c dt ∂k_prev/∂h,  ∂k/∂h = A(x_s) ∂x_s/∂h.
        """
        if isinstance(self.substeps, tuple):
            return _grid_jacobians_h(self.model, self.h, self.substeps, x, u, with_h)
        m = self.model
        dt = self.h / self.substeps
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        x = np.broadcast_to(x, lead + (m.nx,))
        eye = np.eye(m.nx)
        jx = np.broadcast_to(eye, lead + (m.nx, m.nx)).copy()  # ∂x_s/∂x_0
        ju = np.zeros(lead + (m.nx, m.nu))  # ∂x_s/∂u
        jh = np.zeros(lead + (m.nx,))  # ∂x_s/∂h
        s = float(self.substeps)
        key = self._sweep_key(x, u) if self.substeps == 1 else None
        # the same point again (a verification): copies of the last result (∂F/∂h if it has it)
        last = _last()
        if key is not None and last and last[0].with_h >= with_h and last[0].key == key:
            return tuple(a.copy() for a in last[0].result)  # type: ignore[return-value]
        inputs, fjs = [], []
        for _ in range(self.substeps):
            k, a, b = fj = m.f_and_jacobians(x, u)
            inputs.append(x)
            fjs.append(fj)
            kx, ku = a, b
            kh = np.einsum("...ij,...j->...i", a, jh) if with_h else jh
            ks, kxs, kus, khs = [k], [kx], [ku], [kh]
            for c in (0.5, 0.5, 1.0):
                xs = x + c * dt * k
                k, a, b = fj = m.f_and_jacobians(xs, u)
                inputs.append(xs)
                fjs.append(fj)
                kx, ku = a @ (eye + c * dt * kx), a @ (c * dt * ku) + b
                if with_h:
                    kh = np.einsum("...ij,...j->...i", a, jh + (c / s) * ks[-1] + c * dt * kh)
                ks.append(k)
                kxs.append(kx)
                kus.append(ku)
                khs.append(kh)
            w = (dt / 6.0, dt / 3.0, dt / 3.0, dt / 6.0)
            step_x = eye + sum(wi * kx for wi, kx in zip(w, kxs))
            step_u = sum(wi * ku for wi, ku in zip(w, kus))
            incr = sum(wi * k for wi, k in zip(w, ks))
            if with_h:
                jh = jh + incr / self.h + sum(wi * kh for wi, kh in zip(w, khs))
            x = x + incr
            ju = step_x @ ju + step_u
            jx = step_x @ jx
        if key is not None:  # kept for hessian() at the same point (the stages ∂k_j/∂(x, u) before the last)
            result = (x.copy(), jx.copy(), ju.copy(), jh.copy())
            last[:] = [_Sweep(key, with_h, inputs, fjs, kxs[:3], kus[:3], result)]
        return x, jx, ju, jh

    def _sweep_key(self, x: Array, u: Array) -> tuple[Any, ...]:  # (one uniform substep only)
        return (self.model, self.h, x.shape, u.shape, x.tobytes(), u.tobytes())

    def _last_sweep(self, x: Array, u: Array) -> tuple[list[Array], list[Any], list[Array], list[Array]] | None:
        """The stages of the last :meth:`jacobians_h` (one substep) if it was at this (x, u), else None."""
        last = _last()
        if self.substeps != 1 or not last or last[0].key != self._sweep_key(x, u):
            return None
        sw = last[0]
        return sw.inputs, sw.fjs, sw.kxs, sw.kus


# ---------------------------------------------------------------- per-interval substeps
_RK4_C = (0.5, 0.5, 1.0)  # stage offsets c_2..c_4
_RK4_W = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)  # weights b_1..b_4


def _grid_inputs(model: StateSpaceModel, counts: tuple[int, ...], x: ArrayLike,
                 u: ArrayLike) -> tuple[Array, Array, NDArray[np.int64]]:
    """x ``(K, nx)``, u ``(K, nu)`` (copies, broadcast to the K intervals) and the counts ``(K,)``."""
    s = np.asarray(counts, dtype=np.int64)
    k = s.shape[0]
    x = np.array(np.broadcast_to(np.asarray(x, dtype=float), (k, model.nx)))
    u = np.array(np.broadcast_to(np.asarray(u, dtype=float), (k, model.nu)))
    return x, u, s


def _active(s: NDArray[np.int64], i: int) -> NDArray[np.intp] | None:
    """Rows that take a substep i (None: all of them)."""
    return None if s.min() > i else np.nonzero(s > i)[0]


def _grid_flow(model: StateSpaceModel, h: float, counts: tuple[int, ...], x: ArrayLike, u: ArrayLike) -> Array:
    """F(x, u) with s_k RK4 steps of h/s_k on row k: the substeps of all rows side by side, each
    substep on the rows that still take one."""
    x, u, s = _grid_inputs(model, counts, x, u)
    dt_all = h / s
    f = model.f
    for i in range(int(s.max())):
        idx = _active(s, i)
        xi, ui, dt = (x, u, dt_all[:, None]) if idx is None else (x[idx], u[idx], dt_all[idx, None])
        k1 = f(xi, ui)
        k2 = f(xi + 0.5 * dt * k1, ui)
        k3 = f(xi + 0.5 * dt * k2, ui)
        k4 = f(xi + dt * k3, ui)
        xn = xi + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if idx is None:
            x = xn
        else:
            x[idx] = xn
    return x


def _grid_jacobians_h(model: StateSpaceModel, h: float, counts: tuple[int, ...], x: ArrayLike, u: ArrayLike,
                      with_h: bool) -> tuple[Array, Array, Array, Array]:
    """:meth:`RK4.jacobians_h` with s_k substeps on row k (the same chain rule, row by row)."""
    x, u, s = _grid_inputs(model, counts, x, u)
    k_rows, nx, nu = x.shape[0], model.nx, model.nu
    dt_all = h / s
    eye = np.eye(nx)
    jx = np.broadcast_to(eye, (k_rows, nx, nx)).copy()
    ju = np.zeros((k_rows, nx, nu))
    jh = np.zeros((k_rows, nx))
    for i in range(int(s.max())):
        idx = _active(s, i)
        sel = slice(None) if idx is None else idx
        xi, ui, jhi = x[sel], u[sel], jh[sel]
        dt = dt_all[sel][:, None]
        dtm = dt[:, :, None]
        inv_s = (1.0 / s[sel])[:, None]
        k, a, b = model.f_and_jacobians(xi, ui)
        kx, ku = a, b
        kh = np.einsum("...ij,...j->...i", a, jhi) if with_h else jhi
        ks, kxs, kus, khs = [k], [kx], [ku], [kh]
        for c in _RK4_C:
            k, a, b = model.f_and_jacobians(xi + c * dt * k, ui)
            kx, ku = a @ (eye + c * dtm * kx), a @ (c * dtm * ku) + b
            if with_h:
                kh = np.einsum("...ij,...j->...i", a, jhi + (c * inv_s) * ks[-1] + c * dt * kh)
            ks.append(k)
            kxs.append(kx)
            kus.append(ku)
            khs.append(kh)
        step_x = eye + sum(w * dtm * kx for w, kx in zip(_RK4_W, kxs))
        step_u = sum(w * dtm * ku for w, ku in zip(_RK4_W, kus))
        incr = sum(w * dt * k for w, k in zip(_RK4_W, ks))
        if with_h:
            jh[sel] = jhi + incr / h + sum(w * dt * kh for w, kh in zip(_RK4_W, khs))
        x[sel] = xi + incr
        ju[sel] = step_x @ ju[sel] + step_u
        jx[sel] = step_x @ jx[sel]
    return x, jx, ju, jh


def _grid_hessian(model: StateSpaceModel, h: float, counts: tuple[int, ...], x: ArrayLike, u: ArrayLike,
                  w: ArrayLike) -> Array:
    """:meth:`RK4.hessian` with s_k substeps on row k: the forward sweep row by row as far as each
    row goes, the reverse sweep of the stage adjoints over the same rows."""
    x, u, s = _grid_inputs(model, counts, x, u)
    k_rows, nx, nu = x.shape[0], model.nx, model.nu
    dt_all = h / s
    g = np.zeros((k_rows, nx, nx + nu))  # ∂x/∂(x0, u) of each row's current substep start
    g[:, :, :nx] = np.eye(nx)
    sweeps = []  # per substep: (rows, dt, [(x_j, G_j, (f, ∂f/∂x, ∂f/∂u)) per stage])
    for i in range(int(s.max())):
        idx = _active(s, i)
        sel = slice(None) if idx is None else idx
        x_sub, g_sub, ui = x[sel].copy(), g[sel].copy(), u[sel]  # copies: the stages keep them
        dt = dt_all[sel][:, None]
        dtm = dt[:, :, None]
        k_sum, gk_sum = np.zeros_like(x_sub), np.zeros_like(g_sub)
        xs, gs = x_sub, g_sub
        stages = []
        for j in range(4):
            fj = model.f_and_jacobians(xs, ui)
            k, a, b = fj
            gk = a @ gs
            gk[..., :, nx:] += b
            stages.append((xs, gs, fj))
            k_sum, gk_sum = k_sum + _RK4_W[j] * k, gk_sum + _RK4_W[j] * gk
            if j < 3:
                xs, gs = x_sub + _RK4_C[j] * dt * k, g_sub + _RK4_C[j] * dtm * gk
        x[sel], g[sel] = x_sub + dt * k_sum, g_sub + dtm * gk_sum
        sweeps.append((sel, dt, stages))
    lam = np.array(np.broadcast_to(np.asarray(w, dtype=float), (k_rows, nx)))
    hess = np.zeros((k_rows, nx + nu, nx + nu))
    eye_u = np.zeros((nu, nx + nu))
    eye_u[:, nx:] = np.eye(nu)
    for sel, dt, stages in reversed(sweeps):
        lam_i = lam[sel]
        lam_x = lam_i.copy()
        carry = np.zeros_like(lam_i)
        ui = u[sel]
        kbars: list[Array] = [np.zeros(0)] * 4
        for j in reversed(range(4)):
            kb = dt * _RK4_W[j] * lam_i + carry
            kbars[j] = kb
            xb = np.einsum("...ji,...j->...i", stages[j][2][1], kb)
            lam_x = lam_x + xb
            if j:
                carry = _RK4_C[j - 1] * dt * xb
        lam[sel] = lam_x
        part = np.zeros((lam_i.shape[0], nx + nu, nx + nu))
        for (xs, gs, fj), kb in zip(stages, kbars):
            full = np.concatenate([gs, np.broadcast_to(eye_u, (gs.shape[0], nu, nx + nu))], axis=-2)
            part += np.swapaxes(full, -1, -2) @ model.f_hessian(xs, ui, kb, fj) @ full
        hess[sel] += part
    return hess


#: the substep counts the error control chooses from (closed under doubling, ratio at most 2)
SUBSTEP_LADDER = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1000)


def choose_substeps(model: StateSpaceModel, h: float, x: ArrayLike, u: ArrayLike, tol: float,
                    minimum: ArrayLike | int = 1, maximum: int = SUBSTEP_LADDER[-1]) -> Array:
    """Per-interval RK4 substeps ``(K,)`` for intervals from x ``(K, nx)`` under u ``(K, nu)`` held
    over h [s]: on each interval the smallest count of :data:`SUBSTEP_LADDER` (at least ``minimum``)
    whose estimated error against the exact flow is at most ``tol`` in the max-norm of the state.

    The estimate is step doubling (Richardson): the error of s steps is (F_s − F_2s)·16/15, RK4
    being of order 4. Each interval's next rung is predicted from the error at the last rung tried
    (error ∝ s⁻⁴) and then checked, from above as from below, until the chosen rung passes and the
    rung below it was tried and failed (or is below ``minimum``): the count is the smallest of the
    ladder the estimate accepts. Counts that would pass ``maximum`` are capped there (the caller's
    gate then sees the flow defect).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    k_rows = x.shape[0]
    ladder = np.array([c for c in SUBSTEP_LADDER if c <= maximum] or [maximum])
    top = len(ladder) - 1
    lo = np.broadcast_to(np.asarray(minimum), (k_rows,))
    cand = np.minimum(np.searchsorted(ladder, lo), top)  # the first rung at or above the minimum
    fail = cand - 1  # the highest rung known to fail (or below the minimum)
    best = np.full(k_rows, top + 1)  # the lowest rung known to pass
    todo = np.arange(k_rows)
    while todo.size:
        c = cand[todo]
        s = ladder[c]
        coarse = _grid_flow(model, h, tuple(int(v) for v in s), x[todo], u[todo])
        fine = _grid_flow(model, h, tuple(int(v) for v in 2 * s), x[todo], u[todo])
        err = np.max(np.abs(coarse - fine), axis=-1) * (16.0 / 15.0)
        err = np.where(np.isfinite(err), err, np.inf)
        ok = (err <= tol) | (c >= top)
        best[todo] = np.where(ok, c, best[todo])
        fail[todo] = np.where(ok, fail[todo], c)
        left = best[todo] - 1 > fail[todo]
        todo, s, err = todo[left], s[left], err[left]
        # the rung predicted from the measured error (order 4), strictly between fail and best
        pred = s * np.power(np.clip(err / tol, 1e-16, 1e16), 0.25)
        cand[todo] = np.clip(np.searchsorted(ladder, pred), fail[todo] + 1, best[todo] - 1)
    return ladder[np.minimum(best, top)].astype(np.int64)
