"""The rigid planar two-link arm: link masses, lengths, centres of mass and inertias, a tip payload,
gravity, viscous joint damping, motor armature and the input map, with its dynamics in closed form.

With a = I1 + m1 lc1² + I2 + m2 (l1² + lc2²), b = m2 l1 lc2, d = I2 + m2 lc2² (a tip payload m_p
adds m_p (l1² + l2²), m_p l1 l2 and m_p l2² to them), G1 = (m1 lc1 + m2 l1) g, G2 = m2 lc2 g:

    M11 = a + J1 + 2b cos θ2,   M12 = d + b cos θ2,   M22 = d + J2
    c1 = −b sin θ2 (2 θ̇1 θ̇2 + θ̇2²),   c2 = b sin θ2 θ̇1²
    g1 = G1 cos θ1 + G2 cos(θ1 + θ2),   g2 = G2 cos(θ1 + θ2),   V = G1 sin θ1 + G2 sin(θ1 + θ2)
    M θ̈ + c + g + diag(b1, b2) θ̇ = B τ

Each closed form is written once (:meth:`Arm._terms` for the forward dynamics and its Jacobians,
:meth:`Arm.inverse_dynamics_jacobian` for the inverse dynamics); lc = l, I = 0, J = 0, b = 0 and
no payload is the point-mass arm of the seed report (Lynch & Park, *Modern Robotics*, ch. 8),
computed bit for bit as before. Shapes as in :mod:`~scp_arm.model.base`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InvalidParameterError
from .base import (
    Array,
    IKResult,
    IKSolution,
    Manipulator,
    _as_float,
    actuation,
    actuation_name,
    wrap_angle,
)
from .named import arm_from_file, named_arm, resolve_arm, uniform_rods
from .urdf import arm_from_urdf

__all__ = ["ARM_RANGES", "Arm", "Array", "Coefficients", "IKResult", "IKSolution", "Manipulator", "wrap_angle"]


#: the ranges of the arm's parameters that the solvers are built for (outside them the numbers
#: overflow or the problem is meaningless: a 1e-308 kg link, a 1e308 m arm)
ARM_RANGES = {"m1": (1e-6, 1e6, "kg"), "m2": (1e-6, 1e6, "kg"), "l1": (1e-4, 1e4, "m"), "l2": (1e-4, 1e4, "m"),
              "g": (-1e4, 1e4, "m/s²"), "lc1": (-1e4, 1e4, "m"), "lc2": (-1e4, 1e4, "m"),
              "I1": (0.0, 1e6, "kg·m²"), "I2": (0.0, 1e6, "kg·m²"), "b1": (0.0, 1e6, "N·m·s/rad"),
              "b2": (0.0, 1e6, "N·m·s/rad"), "J1": (0.0, 1e6, "kg·m²"), "J2": (0.0, 1e6, "kg·m²"),
              "payload": (0.0, 1e6, "kg")}

#: the parameters that scale with the masses (every torque of a motion scales with them)
_MASS_LIKE = ("m1", "m2", "I1", "I2", "b1", "b2", "J1", "J2", "payload")


def _check_range(name: str, value: Any) -> float:
    lo, hi, unit = ARM_RANGES[name]
    try:
        v = _as_float(name, value)
    except InvalidParameterError:
        v = math.nan
    if not lo <= v <= hi:
        raise InvalidParameterError(name, value, f"must be a finite number in [{lo:g}, {hi:g}] [{unit}]")
    return v


class Coefficients(NamedTuple):
    """The constants the arm's closed forms are written in (see the module docstring)."""

    m11: float  # a + J1 [kg·m²]
    m12: float  # d [kg·m²]
    m22: float  # d + J2 [kg·m²]
    k: float  # b [kg·m²]
    g1: float  # G1 [N·m]
    g2: float  # G2 [N·m]
    b1: float  # damping [N·m·s/rad]
    b2: float
    act1: bool  # the shoulder is driven
    act2: bool  # the elbow is driven


@dataclass(frozen=True)
class Arm(Manipulator):
    """The rigid planar two-link arm; validated on construction.

    m1, m2 — link masses [kg], in [1e-6, 1e6];
    l1, l2 — link lengths [m], in [1e-4, 1e4];
    g — gravitational acceleration along −y [m/s²], in [−1e4, 1e4] (0: a horizontal arm);
    lc1, lc2 — centre of mass of each link from its joint [m] (None: at the link's end, l_i);
    I1, I2 — inertia of each link about its centre of mass [kg·m²], ≥ 0;
    b1, b2 — viscous joint damping [N·m·s/rad], ≥ 0 (τ_friction,i = −b_i θ̇_i);
    J1, J2 — motor armature, the reflected rotor inertia on each joint [kg·m²], ≥ 0;
    payload — a point mass at the end effector [kg], ≥ 0;
    actuated — which joints are driven: "both", "shoulder" (pendubot), "elbow" (acrobot), or two
    booleans.

    The defaults are the seed report's point-mass arm.
    """

    m1: float = 3.0
    m2: float = 1.0
    l1: float = 0.5
    l2: float = 0.3
    g: float = 9.81
    lc1: float | None = None
    lc2: float | None = None
    I1: float = 0.0
    I2: float = 0.0
    b1: float = 0.0
    b2: float = 0.0
    J1: float = 0.0
    J2: float = 0.0
    payload: float = 0.0
    actuated: tuple[bool, bool] | str = "both"  # type: ignore[assignment]
    _c: Coefficients = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "l1", "l2", "g", "I1", "I2", "b1", "b2", "J1", "J2", "payload"):
            object.__setattr__(self, name, _check_range(name, getattr(self, name)))
        for name in ("lc1", "lc2"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _check_range(name, getattr(self, name)))
        object.__setattr__(self, "actuated", actuation(self.actuated))
        object.__setattr__(self, "_c", self._coefficients())
        self._check_positive_definite()

    # ------------------------------------------------------------------ named arms, files
    @classmethod
    def named(cls, name: str, **overrides: Any) -> Arm:
        """A named arm (:mod:`~scp_arm.model.named`).

        Parameters
        ----------
        name : str
            ``seed``, ``uniform-rods``, ``acrobot``, ``pendubot`` or ``luus``.
        **overrides
            Any Arm parameter over the named arm's (units as :class:`Arm`'s).

        Returns
        -------
        Arm

        Raises
        ------
        InvalidParameterError
            An unknown name, or a parameter out of its range."""
        return named_arm(cls, name, **overrides)

    @classmethod
    def acrobot(cls, **overrides: Any) -> Arm:
        """Drake's acrobot: m 1, 1 kg; l 1, 2 m; lc 0.5, 1 m; I 0.083, 0.33 kg·m²; b 0.1, 0.1; elbow driven."""
        return cls.named("acrobot", **overrides)

    @classmethod
    def pendubot(cls, **overrides: Any) -> Arm:
        """The acrobot's links with the shoulder driven."""
        return cls.named("pendubot", **overrides)

    @classmethod
    def luus(cls, **overrides: Any) -> Arm:
        """Luus's horizontal arm (Weinreb–Bryson) as uniform rods: M = [[7/3, 3/2 cos θ2], [·, 4/3]] in
        absolute angles, g = 0."""
        return cls.named("luus", **overrides)

    @classmethod
    def uniform_rods(cls, m1: float = 1.0, m2: float = 1.0, l1: float = 1.0, l2: float = 1.0, g: float = 9.81,
                     **overrides: Any) -> Arm:
        """Two uniform rods: lc = l/2, I = m l²/12."""
        return uniform_rods(cls, m1, m2, l1, l2, g, **overrides)

    @classmethod
    def from_file(cls, path: Any) -> Arm:
        """An arm from a file (:func:`~scp_arm.model.named.arm_from_file`).

        Parameters
        ----------
        path : str or Path
            A ``.toml`` or ``.json`` file of Arm's keys, optionally under ``[arm]``; ``base = NAME`` starts
            from a named arm.

        Returns
        -------
        Arm

        Raises
        ------
        InvalidParameterError
            An unreadable file, unknown keys, or a parameter out of its range."""
        return arm_from_file(cls, path)

    @classmethod
    def from_urdf(cls, path: Any, *, g: float = 9.81, **overrides: Any) -> Arm:
        """An arm from a planar two-revolute-joint URDF (:mod:`~scp_arm.model.urdf`).

        Parameters
        ----------
        path : str or Path
            The URDF: two revolute joints with parallel axes, a fixed tip frame on link 2.
        g : float, default 9.81
            Gravity [m/s²] along the arm's −up (a URDF carries none).
        **overrides
            Any Arm parameter (e.g. ``J1`` [kg·m²], ``actuated``).

        Returns
        -------
        Arm

        Raises
        ------
        InvalidParameterError
            Another chain (with the reason), or an unreadable file."""
        return arm_from_urdf(cls, path, g=g, **overrides)

    @classmethod
    def resolve(cls, spec: str) -> Arm:
        """``--arm NAME|FILE``: a named arm, or a .toml/.json file of Arm's keys."""
        return resolve_arm(cls, spec)

    # ------------------------------------------------------------------ parameters
    @property
    def com1(self) -> float:
        """lc1 [m]: link 1's centre of mass from the shoulder."""
        return self.l1 if self.lc1 is None else self.lc1

    @property
    def com2(self) -> float:
        """lc2 [m]: link 2's centre of mass from the elbow."""
        return self.l2 if self.lc2 is None else self.lc2

    @property
    def point_masses(self) -> bool:
        """Is this the point-mass arm (masses at the link ends, no inertia, damping, armature or payload)?"""
        return (self.lc1 in (None, self.l1) and self.lc2 in (None, self.l2) and self.I1 == self.I2 == 0.0
                and self.b1 == self.b2 == self.J1 == self.J2 == self.payload == 0.0)

    @property
    def coefficients(self) -> Coefficients:
        """The constants of the closed forms (the module docstring's a + J1, d, d + J2, b, G1, G2, …)."""
        return self._c

    def _coefficients(self) -> Coefficients:
        """Written so that the point-mass arm's constants are the same floating-point numbers as the
        seed's formulas give (the zero terms add exactly)."""
        m1, m2, l1, l2, g, mp = self.m1, self.m2, self.l1, self.l2, self.g, self.payload
        lc1, lc2 = self.com1, self.com2
        k = m2 * l1 * lc2 + mp * l1 * l2
        d = (self.I2 + m2 * lc2 * lc2) + mp * l2 * l2
        a = (self.I1 + m1 * lc1 * lc1) + (self.I2 + m2 * (l1 * l1 + lc2 * lc2)) + mp * (l1 * l1 + l2 * l2)
        g1 = (m1 + m2 + mp) * l1 * g if lc1 == l1 else (m1 * lc1 + (m2 + mp) * l1) * g
        g2 = m2 * g * lc2 + mp * g * l2
        act1, act2 = actuation(self.actuated)  # (already the pair: __post_init__ set it)
        return Coefficients(a + self.J1, d, d + self.J2, k, g1, g2, self.b1, self.b2, act1, act2)

    def _check_positive_definite(self) -> None:
        """det M(θ2) = (M11)(M22) − M12² is concave in cos θ2: positive on [−1, 1] iff at both ends."""
        c = self._c
        for cos in (1.0, -1.0):
            m11, m12 = c.m11 + 2 * c.k * cos, c.m12 + c.k * cos
            det = m11 * c.m22 - m12 * m12
            if not (c.m22 > 0 and det > 1e-12 * max(m11 * c.m22, 1e-300)):
                raise InvalidParameterError(
                    "arm", self.describe(),
                    f"has a singular mass matrix at θ2 = {0 if cos > 0 else 'π'} (det M = {det:.3g}): "
                    "give a link an inertia (I), a centre of mass off its joint (lc) or armature (J)")

    def scaled(self, factor: float) -> Arm:
        """The arm with masses, inertias, damping, armature and payload multiplied by ``factor``."""
        return replace(self, **{name: getattr(self, name) * factor for name in _MASS_LIKE})

    def with_actuation(self, actuated: Any) -> Arm:
        """The same arm with another input map."""
        return replace(self, actuated=actuation(actuated))

    def to_dict(self) -> dict[str, Any]:
        """The parameters, as ``Arm(**d)`` takes them back (the input map by its name)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.init}
        out["actuated"] = actuation_name(self.actuated)  # type: ignore[arg-type]
        return out

    def describe(self) -> str:
        """One line: the parameters that differ from the point-mass arm's defaults, and the input map."""
        parts = [f"m1 = {self.m1:g} kg, m2 = {self.m2:g} kg, l1 = {self.l1:g} m, l2 = {self.l2:g} m, "
                 f"g = {self.g:g} m/s²"]
        units = {"lc1": "m", "lc2": "m", "I1": "kg·m²", "I2": "kg·m²", "b1": "N·m·s", "b2": "N·m·s",
                 "J1": "kg·m²", "J2": "kg·m²", "payload": "kg"}
        for name, unit in units.items():
            v = getattr(self, name)
            if v not in (None, 0.0):
                parts.append(f"{name} = {v:g} {unit}")
        name = actuation_name(self.actuated)  # type: ignore[arg-type]
        if name != "both":
            parts.append(f"{name} only driven")
        return ", ".join(parts)

    # ------------------------------------------------------------------ dynamics
    def _m(self, c2: Array) -> tuple[Array, Array, float]:
        """(M11, M12, M22) at cos θ2 = ``c2``."""
        c = self._c
        return c.m11 + (2 * c.k) * c2, c.m12 + c.k * c2, c.m22

    def mass_matrix(self, theta: ArrayLike) -> Array:
        """Inertia matrix M(θ) [kg·m²], shape ``(..., 2, 2)``, symmetric positive definite."""
        th = np.asarray(theta, dtype=float)
        m11, m12, m22 = self._m(np.cos(th[..., 1]))
        m = np.empty(th.shape[:-1] + (2, 2))
        m[..., 0, 0] = m11
        m[..., 0, 1] = m[..., 1, 0] = m12
        m[..., 1, 1] = m22
        return m

    def _inverse_mass(self, theta: Array) -> Array:
        th = np.asarray(theta, dtype=float)
        m11, m12, m22 = self._m(np.cos(th[..., 1]))
        det = m11 * m22 - m12 * m12
        inv = np.empty(th.shape[:-1] + (2, 2))
        inv[..., 0, 0], inv[..., 1, 1] = m22 / det, m11 / det
        inv[..., 0, 1] = inv[..., 1, 0] = -m12 / det
        return inv

    def coriolis(self, theta: ArrayLike, dtheta: ArrayLike) -> Array:
        """Coriolis and centripetal torques c(θ, θ̇) [N·m], ``(..., 2)``."""
        th, dth = np.broadcast_arrays(np.asarray(theta, float), np.asarray(dtheta, float))
        k = self._c.k * np.sin(th[..., 1])
        d1, d2 = dth[..., 0], dth[..., 1]
        return np.stack([-k * (2 * d1 * d2 + d2**2), k * d1**2], axis=-1)

    def coriolis_matrix(self, theta: ArrayLike, dtheta: ArrayLike) -> Array:
        """C(θ, θ̇) from the Christoffel symbols of M, ``(..., 2, 2)``; c = C θ̇."""
        th, dth = np.broadcast_arrays(np.asarray(theta, float), np.asarray(dtheta, float))
        # dM/dθ2 only (M does not depend on θ1): dM11 = −2h, dM12 = −h, dM22 = 0
        h = self._c.k * np.sin(th[..., 1])
        d1, d2 = dth[..., 0], dth[..., 1]
        cm = np.empty(th.shape[:-1] + (2, 2))
        # Γ_ijk = ½(∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i);  C_ij = Σ_k Γ_ijk q̇_k
        cm[..., 0, 0] = -h * d2
        cm[..., 0, 1] = -h * (d1 + d2)
        cm[..., 1, 0] = h * d1
        cm[..., 1, 1] = 0.0
        return cm

    def friction(self, dtheta: ArrayLike) -> Array:
        """Viscous joint friction torques diag(b1, b2) θ̇ [N·m], ``(..., 2)`` (opposing the motion: they
        enter the equation of motion on the side of M θ̈)."""
        dth = np.asarray(dtheta, dtype=float)
        return dth * np.array([self._c.b1, self._c.b2])

    def gravity(self, theta: ArrayLike) -> Array:
        """Gravity torques g(θ) = ∂V/∂θ [N·m], ``(..., 2)``."""
        th = np.asarray(theta, dtype=float)
        c1, c12 = np.cos(th[..., 0]), np.cos(th[..., 0] + th[..., 1])
        g2 = self._c.g2 * c12
        return np.stack([self._c.g1 * c1 + g2, g2], axis=-1)

    def potential(self, theta: ArrayLike) -> Array:
        """V(θ) = G1 sin θ1 + G2 sin(θ1 + θ2) [J] (0 with every centre of mass on y = 0)."""
        th = np.asarray(theta, dtype=float)
        return self._c.g1 * np.sin(th[..., 0]) + self._c.g2 * np.sin(th[..., 0] + th[..., 1])

    def bias(self, theta: ArrayLike, dtheta: ArrayLike) -> Array:
        """h(θ, θ̇) = c + g + diag(b) θ̇ [N·m], ``(..., 2)``."""
        return self.inverse_dynamics(theta, dtheta, np.zeros(np.shape(theta)))

    def inverse_dynamics(self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike) -> Array:
        """ID = M(θ)θ̈ + c(θ, θ̇) + g(θ) + diag(b) θ̇ [N·m], ``(..., 2)`` (in closed form, one pass)."""
        return self.inverse_dynamics_jacobian(theta, dtheta, ddtheta, derivatives=False)[0]

    def inverse_dynamics_jacobian(self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike,
                                  derivatives: bool = True) -> tuple[Array, Array]:
        """(ID ``(..., 2)``, ∂ID/∂(θ1, θ2, θ̇1, θ̇2, θ̈1, θ̈2) ``(..., 2, 6)``) of :meth:`inverse_dynamics`,
        in one closed-form pass (``derivatives=False``: ID only, the Jacobian an empty array).

        ∂ID/∂θ2 = (∂M/∂θ2) θ̈ + ∂c/∂θ2 + ∂g/∂θ2 with ∂M11/∂θ2 = −2b s2, ∂M12/∂θ2 = −b s2;
        M does not depend on θ1; ∂ID/∂θ̇ adds diag(b1, b2); ∂ID/∂θ̈ = M(θ).
        """
        th, dth, ddth = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (theta, dtheta, ddtheta)))
        co = self._c
        k = co.k
        s2, c2 = np.sin(th[..., 1]), np.cos(th[..., 1])
        t1, t12 = th[..., 0], th[..., 0] + th[..., 1]
        c1, c12 = np.cos(t1), np.cos(t12)
        d1, d2, a1, a2 = dth[..., 0], dth[..., 1], ddth[..., 0], ddth[..., 1]
        ks2 = k * s2
        m11, m12, m22 = self._m(c2)
        g1, g2 = co.g1, co.g2
        gc12 = g2 * c12
        tau = np.empty(th.shape)
        tau[..., 0] = m11 * a1 + m12 * a2 - ks2 * (2 * d1 * d2 + d2 * d2) + g1 * c1 + gc12
        tau[..., 1] = m12 * a1 + m22 * a2 + ks2 * d1 * d1 + gc12
        if co.b1:
            tau[..., 0] += co.b1 * d1
        if co.b2:
            tau[..., 1] += co.b2 * d2
        if not derivatives:
            return tau, np.empty(0)
        kc2, s1, gs12 = k * c2, np.sin(t1), g2 * np.sin(t12)
        jac = np.empty(th.shape[:-1] + (2, 6))
        jac[..., 0, 0] = -g1 * s1 - gs12
        jac[..., 1, 0] = -gs12
        jac[..., 0, 1] = -ks2 * (2 * a1 + a2) - kc2 * (2 * d1 * d2 + d2 * d2) - gs12
        jac[..., 1, 1] = -ks2 * a1 + kc2 * d1 * d1 - gs12
        jac[..., 0, 2] = -2 * ks2 * d2 + co.b1
        jac[..., 0, 3] = -2 * ks2 * (d1 + d2)
        jac[..., 1, 2] = 2 * ks2 * d1
        jac[..., 1, 3] = co.b2
        jac[..., 0, 4] = m11
        jac[..., 0, 5] = jac[..., 1, 4] = m12
        jac[..., 1, 5] = m22
        return tau, jac

    def inverse_dynamics_hessian(self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike,
                                 w: ArrayLike) -> Array:
        """∇²(wᵀID) with respect to (θ1, θ2, θ̇1, θ̇2, θ̈1, θ̈2), ``(..., 6, 6)``, for weights w ``(..., 2)``
        (ID is linear in θ̈, quadratic in θ̇, damping linear; θ1 enters through gravity only)."""
        th, dth, ddth, w = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (theta, dtheta, ddtheta, w)))
        k, g1, g2 = self._c.k, self._c.g1, self._c.g2
        s2, c2 = np.sin(th[..., 1]), np.cos(th[..., 1])
        c1, c12 = np.cos(th[..., 0]), np.cos(th[..., 0] + th[..., 1])
        d1, d2 = dth[..., 0], dth[..., 1]
        a1, a2 = ddth[..., 0], ddth[..., 1]
        w1, w2 = w[..., 0], w[..., 1]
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
        """θ̈ = M(θ)⁻¹(Bτ − c − g − diag(b) θ̇) [rad/s²], ``(..., 2)``."""
        x, tau = np.asarray(x, dtype=float), np.asarray(tau, dtype=float)
        out = np.empty(np.broadcast_shapes(x.shape[:-1], tau.shape[:-1]) + (2,))
        out[..., 0], out[..., 1] = self._terms(x, tau).accelerations()
        return out

    def forward_dynamics(self, x: ArrayLike, tau: ArrayLike) -> Array:
        """ẋ = f(x, τ) = [θ̇; M(θ)⁻¹(Bτ − c − g − diag(b) θ̇)], ``(..., 4)``."""
        x, tau = np.asarray(x, dtype=float), np.asarray(tau, dtype=float)
        out = np.empty(_lead_shape(x, tau) + (4,))
        out[..., :2] = x[..., 2:]
        out[..., 2], out[..., 3] = self._terms(x, tau).accelerations()
        return out

    def _terms(self, x: Array, tau: Array) -> _Terms:
        """M(θ) and r = Bτ − c − g − diag(b) θ̇ in closed form, one pass without stacking (the RK4
        steps of the verification evaluate this thousands of times)."""
        co = self._c
        k = co.k
        th1, th2, d1, d2 = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
        c2, s2 = np.cos(th2), np.sin(th2)
        th12 = th1 + th2
        g2 = co.g2 * np.cos(th12)
        m11, m12, m22 = self._m(c2)
        ks2 = k * s2
        tau1 = tau[..., 0] if co.act1 else 0.0
        tau2 = tau[..., 1] if co.act2 else 0.0
        r1 = tau1 + ks2 * (2 * d1 * d2 + d2 * d2) - (co.g1 * np.cos(th1) + g2)
        r2 = tau2 - ks2 * d1 * d1 - g2
        if co.b1:
            r1 = r1 - co.b1 * d1
        if co.b2:
            r2 = r2 - co.b2 * d2
        return _Terms(th1, th12, d1, d2, k * c2, ks2, m11, m12, m22, r1, r2, m11 * m22 - m12 * m12)

    def forward_dynamics_and_jacobians(self, x: ArrayLike, tau: ArrayLike) -> tuple[Array, Array, Array]:
        """(f ``(..., 4)``, ∂f/∂x, ∂f/∂τ) from one evaluation of M, c, g (RK4 stages need all three),
        entry by entry in closed form: M⁻¹ by its adjugate, ∂θ̈/∂q = M⁻¹ ∂r/∂q with r = Bτ − c − g
        − diag(b)θ̇ − M θ̈ held at the solution (the −(∂M/∂θ2) θ̈ term); ∂θ̈/∂τ = M⁻¹B."""
        x = np.asarray(x, dtype=float)
        tau = np.asarray(tau, dtype=float)
        shape = _lead_shape(x, tau)
        t = self._terms(x, tau)
        co = self._c
        th1, d1, d2, kc2, ks2 = t.th1, t.d1, t.d2, t.kc2, t.ks2
        gs12 = co.g2 * np.sin(t.th12)
        a1, a2 = t.accelerations()
        i11, i12, i22 = t.m22 / t.det, -t.m12 / t.det, t.m11 / t.det
        # ∂r/∂q for q in (θ1, θ2, θ̇1, θ̇2), −(∂M/∂θ2) θ̈ in the θ2 column (∂M11 = −2b s2, ∂M12 = −b s2)
        dr10 = gs12
        dr00 = co.g1 * np.sin(th1) + gs12
        dr01 = kc2 * (2 * d1 * d2 + d2 * d2) + gs12 + ks2 * (2 * a1 + a2)
        dr11 = -kc2 * d1 * d1 + gs12 + ks2 * a1
        dr02 = 2 * ks2 * d2
        dr03 = 2 * ks2 * (d1 + d2)
        dr12 = -2 * ks2 * d1
        if co.b1:
            dr02 = dr02 - co.b1
        f = np.empty(shape + (4,))
        f[..., :2] = x[..., 2:]
        f[..., 2], f[..., 3] = a1, a2
        fx = np.zeros(shape + (4, 4))
        fx[..., 0, 2] = fx[..., 1, 3] = 1.0
        fx[..., 2, 0], fx[..., 3, 0] = i11 * dr00 + i12 * dr10, i12 * dr00 + i22 * dr10
        fx[..., 2, 1], fx[..., 3, 1] = i11 * dr01 + i12 * dr11, i12 * dr01 + i22 * dr11
        fx[..., 2, 2], fx[..., 3, 2] = i11 * dr02 + i12 * dr12, i12 * dr02 + i22 * dr12
        if co.b2:
            fx[..., 2, 3], fx[..., 3, 3] = i11 * dr03 - i12 * co.b2, i12 * dr03 - i22 * co.b2
        else:
            fx[..., 2, 3], fx[..., 3, 3] = i11 * dr03, i12 * dr03
        fu = np.zeros(shape + (4, 2))
        if co.act1:
            fu[..., 2, 0], fu[..., 3, 0] = i11, i12
        if co.act2:
            fu[..., 2, 1], fu[..., 3, 1] = i12, i22
        return f, fx, fu


class _Terms(NamedTuple):
    """The closed-form pieces of M(θ) and r = Bτ − c(θ, θ̇) − g(θ) − diag(b)θ̇ shared by the dynamics
    and their Jacobians (arrays over the leading dimensions)."""

    th1: Array
    th12: Array
    d1: Array
    d2: Array
    kc2: Array  # b cos θ2
    ks2: Array  # b sin θ2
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

