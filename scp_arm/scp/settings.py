"""Options of the SCP engine (the engine reads every one; orchestration lives in ``scp_arm.solve``).

Units are scaled: each component of (x, u, p) is divided by its scale before norms are taken.
Each field's comment gives its meaning and its range; the engine's tests hold its defaults' effect.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields, replace
from typing import Literal, get_args

import numpy as np

from ..errors import InvalidParameterError, count

__all__ = ["HessianKind", "QPBackendKind", "SCPSettings"]

HessianKind = Literal["cost", "exact"]
QPBackendKind = Literal["auto", "clarabel", "piqp", "banded"]

#: the number fields that may also be inf (exact_below: the exact Hessian from the first iterate)
_MAY_BE_INF = frozenset({"exact_below"})


@dataclass(frozen=True)
class SCPSettings:
    """Tuning of the SCP loop; ``None`` fields are resolved by :meth:`for_problem`."""

    max_iterations: int = 100  # convex solves allowed, corrections included; range (10, 1000)
    penalty: float | None = None  # ℓ1 weight λ on scaled virtual controls; None: 1e3·(1 + |J0|)
    filter_beta: float = 0.99  # filter: acceptable when θ ≤ β θ_j ...; range (0.9, 0.9999)
    filter_gamma: float = 1e-5  # ... or J ≤ J_j − γ θ; range (1e-8, 1e-2)
    theta_growth: float = 4.0  # a cost step may multiply θ by this before the radius shrinks
    theta_small: float = 1e-3  # ... unless θ stays below this; range (1e-6, 1e-1)
    f_type_kappa: float = 1e-4  # a cost step ("f-type") has ΔJ_pred ≥ κ θ²; range (1e-6, 1)
    theta_max_factor: float = 1e4  # largest θ admitted, × θ of the initial guess
    trust_radius: float | None = None  # initial ∞-norm radius η0; None: 4, or 1 for flat costs
    trust_min: float = 1e-8  # below this radius the loop has stalled; range (1e-10, 1e-4)
    trust_max: float = 10.0  # largest radius; range (1, 100)
    rho1: float = 0.1  # accept a cost step when ρ ≥ rho1, else shrink; range (0.01, 0.3)
    rho2: float = 0.7  # ρ ≥ rho2: accept and grow; range (0.5, 0.9)
    shrink: float = 2.0  # radius divisor; range (1.5, 10)
    grow: float = 2.0  # radius factor; range (1.5, 10)
    second_order_correction: bool = True  # re-solve with the measured defect when a step is rejected
    hessian: HessianKind | None = None  # QP Hessian: cost only, or exact Lagrangian; None: exact, cost if flat
    proximal: float | None = None  # weight of ½w‖d/scale‖²; None: 1e-6(1 + |J0|) if flat with nonlinear F, else 0
    exact_below: float = 1e-1  # use the exact Hessian once the defect is below this [state units]; inf: always
    aug_factor: float = 1e2  # ρ = factor·(1 + max|H|) in the convexification ρCᵀC; range (10, 1e6)
    polish: bool = True  # Newton–Lagrange steps on the identified active set near the solution
    polish_defect: float = 1e-4  # try the polish below this defect [state units]; range (1e-6, 1e-2)
    polish_rounds: int = 12  # active-set corrections of the polish; range (1, 20)
    polish_max_move: float = 1.0  # the polished point stays within this scaled distance of the iterate
    hessian_eps: float = 1e-7  # relative step of the forward differences in ∇²(μᵀF)
    defect_tol: float = 1e-8  # max |F(x_k, u_k, p) − x_{k+1}| at convergence [state units]
    constraint_tol: float = 1e-8  # max nonconvex-inequality violation at convergence
    predicted_tol: float = 1e-10  # predicted decrease / (1 + |J|) below which the iterate is stationary
    step_tol: float = 1e-9  # scaled ∞-norm step below which the iterate is stationary
    qp_tol: float = 1e-10  # QP gap and feasibility tolerance; range (1e-12, 1e-7)
    lean_qp: bool | None = None  # smaller QP variants when they give the same step; None: unless flat with nonlinear F
    qp_refinement: bool | None = None  # Clarabel's iterative refinement; None: for flat costs of nonlinear dynamics
    qp_backend: QPBackendKind = "auto"  # interior point: "clarabel", "piqp" (Clarabel behind it), "banded" (the
    # banded IPM on the trust-region QPs it takes, Clarabel elsewhere); "auto": PIQP or the banded IPM by size
    # (backend.make_backend, backend.banded_ipm_applies) in a local solve, Clarabel in the global search's
    scale_floor: float = 1e-2  # smallest scale of a component (its own units)
    verbose: bool = False  # one line per iteration through ``log``
    work_limits: bool = True  # refuse a solve whose estimated memory or time is above the limits (problem/work.py)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None or f.name in ("hessian", "qp_backend"):
                continue
            if f.type in ("bool", "bool | None"):
                if not isinstance(v, bool):
                    raise InvalidParameterError(f.name, v, "must be True or False")
            elif f.type in ("int",):
                object.__setattr__(self, f.name, count(f.name, v))
            elif isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) or not (
                    math.isfinite(v) or (f.name in _MAY_BE_INF and v == math.inf)):
                what = "must be a finite number or inf" if f.name in _MAY_BE_INF else "must be a finite number"
                raise InvalidParameterError(f.name, v, what)
            elif v < 0 or (v == 0 and f.name != "proximal"):
                raise InvalidParameterError(f.name, v, "must be >= 0" if f.name == "proximal" else "must be > 0")
        if self.hessian not in (None, "cost", "exact"):
            raise InvalidParameterError("hessian", self.hessian, "must be 'cost', 'exact' or None")
        kinds = get_args(QPBackendKind)
        if self.qp_backend not in kinds:
            raise InvalidParameterError("qp_backend", self.qp_backend,
                                        "must be " + ", ".join(f"'{k}'" for k in kinds[:-1]) + f" or '{kinds[-1]}'")

    def for_problem(self, flat_cost: bool, linear_dynamics: bool = False) -> SCPSettings:
        """These settings with every ``None`` resolved for a cost with flat directions (free
        final time) or without, and dynamics affine in (x, u) or not (``proximal`` is resolved
        by the loop, which knows J0)."""
        return _resolved(self, bool(flat_cost), bool(linear_dynamics))

    def _resolve(self, flat_cost: bool, linear_dynamics: bool) -> SCPSettings:
        return replace(
            self,
            trust_radius=self.trust_radius if self.trust_radius is not None else (1.0 if flat_cost else 4.0),
            hessian=self.hessian if self.hessian is not None else ("cost" if flat_cost else "exact"),
            lean_qp=self.lean_qp if self.lean_qp is not None else not flat_cost or linear_dynamics,
            qp_refinement=(self.qp_refinement if self.qp_refinement is not None
                           else flat_cost and not linear_dynamics))


@functools.lru_cache(maxsize=64)
def _resolved(settings: SCPSettings, flat_cost: bool, linear_dynamics: bool) -> SCPSettings:
    """:meth:`SCPSettings.for_problem`, once per (settings, kind): each QP variant asks, and a
    ``replace`` validates every field again (0.1 ms)."""
    return settings._resolve(flat_cost, linear_dynamics)
