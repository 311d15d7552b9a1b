"""What survives an SCP iteration: one record, not closures."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..status import IterationRecord
from .program import NLP, Evaluation, evaluate
from .settings import SCPSettings
from .step import Weights
from .subqp import SubQP
from .types import Array

__all__ = ["Run", "Variant"]

#: the SCvx QP, without virtual controls, and without virtual controls and trust-region rows
Variant = Literal["full", "no_virtual", "lean"]


@dataclass(eq=False)
class Run:
    """The state of one SCP run: the reference point z̄ = (x, u, p) and its evaluation, the trust
    radius, the filter, the last QP's multipliers, the QP variants and the bookkeeping."""

    nlp: NLP
    settings: SCPSettings  # resolved by SCPSettings.for_problem
    weights: Weights
    x: Array
    u: Array
    p: Array
    evaluation: Evaluation
    eta: float  # trust radius (scaled ∞-norm)
    prox_w: float  # proximal weight (0 unless the cost is flat)
    prox_min: float  # the proximal continuation lowers prox_w down to this
    qps: dict[str, SubQP]
    component_scale: Array  # scale of each component of (x_k, u_k, p), (nx + nu + np,)
    log: Callable[[str], None] | None = None
    theta_max: float = math.inf  # largest infeasibility the filter admits
    filt: list[tuple[float, float]] = field(default_factory=list)  # (θ, J) pairs
    duals: Array | None = None  # dynamics multipliers of the last QP with ν = 0, (N, nx)
    ineq_duals: tuple[Array | None, Array | None] = (None, None)  # ... and of the inequalities
    bound_hint: tuple[Array, Array] | None = None  # bounds the last QP held (positive multiplier)
    settled: bool = False  # the last two QPs held the same bounds
    lean_next: Variant | None = None  # the smaller variant to try first at the next iteration
    lean_failed: bool = False  # the lean variant failed numerically once in this run
    lean_used: list[int] = field(default_factory=lambda: [0, 0])  # steps from the SCvx QP, from a smaller one
    polish_below: float = 0.0  # try the polish once the defect is below this
    solves: int = 0
    newton_steps: int = 0
    it: int = 0
    history: list[IterationRecord] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=lambda: {"jacobians": 0.0, "qp_build": 0.0,
                                                               "qp_solve": 0.0})

    @property
    def qp(self) -> SubQP:
        """The SCvx QP (with virtual controls and trust region)."""
        return self.qps["full"]

    @property
    def scale(self) -> Array:
        return self.weights.scale

    @property
    def zbar(self) -> Array:
        return np.concatenate([self.x.ravel(), self.u.ravel(), self.p])

    @property
    def scale_eps(self) -> Array:
        """Forward-difference steps of the curvature model per component of (x_k, u_k, p)."""
        return self.component_scale * self.settings.hessian_eps

    def theta(self, ev: Evaluation) -> float:
        return ev.theta(self.weights.nu_weight)

    def say(self, msg: str) -> None:
        if self.settings.verbose and self.log is not None:
            self.log(msg)

    def tick(self, key: str, t0: float) -> None:
        """Add the time since ``t0`` to ``timings[key]``."""
        self.timings[key] = self.timings.get(key, 0.0) + time.perf_counter() - t0

    def evaluate(self, x: Array, u: Array, p: Array) -> Evaluation:
        t0 = time.perf_counter()
        ev = evaluate(self.nlp, x, u, p)
        self.tick("jacobians", t0)
        return ev

    def variant(self, kind: Variant) -> SubQP:
        """The QP variant ``kind``, built on first use with the SCvx QP's proximal diagonal."""
        if kind not in self.qps:
            t0 = time.perf_counter()
            v = SubQP(self.nlp, self.settings, virtual=False, trust=kind == "no_virtual")
            v.prox = self.qp.prox
            self.qps[kind] = v
            self.tick("qp_build", t0)
        return self.qps[kind]

    def set_prox(self, w: float) -> None:
        self.prox_w = w
        for v in self.qps.values():
            v.prox = w / (self.scale * self.scale)
