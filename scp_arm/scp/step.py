"""The records of one SCP step: the run's fixed weights, a QP solution split into its parts, and
the right-hand sides of a second-order correction."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .types import Array

__all__ = ["Shift", "Step", "Weights"]


@dataclass(frozen=True, eq=False)
class Weights:
    """What stays fixed over a run: scale of z ``(n_box,)``, ν weights ``(N·nx,)``, penalty λ."""

    scale: Array
    nu_weight: Array
    penalty: float


@dataclass(frozen=True, eq=False)
class Shift:
    """Right-hand sides replacing the linearisation's (second-order correction)."""

    dyn: Array  # the dynamics rows' right-hand side in place of the defect, (N, nx)
    g: Array | None
    c: Array | None


@dataclass(frozen=True, eq=False)
class Step:
    """A QP solution split into its parts."""

    dx: Array  # (N+1, nx)
    du: Array  # (N, nu)
    dp: Array  # (np,)
    nu: Array  # ν⁺ − ν⁻, (N, nx)
    slack: float  # Σ s

    @property
    def flat(self) -> Array:
        return np.concatenate([self.dx.ravel(), self.du.ravel(), self.dp])

    def size(self, scale: Array) -> float:
        """Scaled ∞-norm of (dx, du, dp)."""
        return float(np.max(np.abs(self.flat) / scale))
