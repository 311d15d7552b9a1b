"""Shared test settings: hypothesis profiles (deterministic on CI) and helpers."""

from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

settings.register_profile("ci", max_examples=40, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else os.environ.get("HYPOTHESIS_PROFILE", "dev"))

angles = st.floats(-np.pi, np.pi, allow_nan=False)
rates = st.floats(-5.0, 5.0, allow_nan=False)
torques = st.floats(-40.0, 40.0, allow_nan=False)


@st.composite
def arms(draw: st.DrawFn):
    """Random physical arm parameters (masses 0.1–10 kg, lengths 0.1–1 m, g 0–20)."""
    from scp_arm import Arm

    return Arm(m1=draw(st.floats(0.1, 10.0)), m2=draw(st.floats(0.1, 10.0)),
               l1=draw(st.floats(0.1, 1.0)), l2=draw(st.floats(0.1, 1.0)), g=draw(st.floats(0.0, 20.0)))


@st.composite
def rigid_arms(draw: st.DrawFn, actuated: bool = True):
    """Random rigid arms: masses 0.1–10 kg, lengths 0.1–1 m, centres of mass anywhere from −0.3 l
    to 1.2 l, inertias up to m l²/3, damping 0–2, armature 0–0.5, a payload 0–2 kg, g 0–20; with
    ``actuated`` also a random input map."""
    from scp_arm import Arm

    m1, m2 = draw(st.floats(0.1, 10.0)), draw(st.floats(0.1, 10.0))
    l1, l2 = draw(st.floats(0.1, 1.0)), draw(st.floats(0.1, 1.0))
    return Arm(m1=m1, m2=m2, l1=l1, l2=l2, g=draw(st.floats(0.0, 20.0)),
               lc1=draw(st.floats(-0.3, 1.2)) * l1, lc2=draw(st.floats(-0.3, 1.2)) * l2,
               I1=draw(st.floats(0.01, 1.0)) * m1 * l1 * l1 / 3, I2=draw(st.floats(0.01, 1.0)) * m2 * l2 * l2 / 3,
               b1=draw(st.floats(0.0, 2.0)), b2=draw(st.floats(0.0, 2.0)), J1=draw(st.floats(0.0, 0.5)),
               J2=draw(st.floats(0.0, 0.5)), payload=draw(st.floats(0.0, 2.0)),
               actuated=draw(st.sampled_from(["both", "shoulder", "elbow"])) if actuated else "both")


@st.composite
def states(draw: st.DrawFn) -> np.ndarray:
    return np.array([draw(angles), draw(angles), draw(rates), draw(rates)])


def fd_jacobian(fun, z: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of fun: R^n -> R^m at z, shape (m, n)."""
    z = np.asarray(z, dtype=float)
    cols = []
    for i in range(z.size):
        dz = np.zeros_like(z)
        dz[i] = eps
        cols.append((np.asarray(fun(z + dz)) - np.asarray(fun(z - dz))) / (2 * eps))
    return np.stack(cols, axis=-1)


def qp_kkt(P, q, A, b, m_eq, y, z):
    """Stationarity, equality and inequality feasibility, dual sign, complementarity of (y, z)
    for min ½yᵀPy + qᵀy s.t. A y + s = b, s ∈ {0}^m_eq × R+ (P given as its upper triangle):
    the QP backends' answers checked by the QP's own conditions."""
    Pf = P + P.T - sp.diags(P.diagonal())
    s = b - A @ y
    return (np.max(np.abs(Pf @ y + q + A.T @ z)), np.max(np.abs(s[:m_eq])), -min(0.0, float(np.min(s[m_eq:]))),
            -min(0.0, float(np.min(z[m_eq:]))), float(np.max(np.abs(z[m_eq:] * s[m_eq:]))))
