"""The sequential-convex-programming engine (SCvx style), shared by every nonconvex problem.

It solves a multiple-shooting nonlinear program over nodes k = 0..N,

    minimise    J(x, u, p) = Σ ½ w_u u² + c_pᵀ p              (convex: see NLP)
    subject to  x_{k+1} = F(x_k, u_k, p),   k = 0..N−1       (nonlinear dynamics)
                x_0[i] = x0[i], x_N[i] = xN[i]  where given  (boundary conditions)
                lo ≤ (x, u, p) ≤ hi                           (bounds, convex)
                g(x_k) ≤ 0 (k = 0..N),  c(x_k, u_k) ≤ 0 (k = 0..N−1)   (nonconvex inequalities)

by a sequence of convex QPs. At the iterate z̄ the dynamics and the nonconvex inequalities are
linearised; virtual controls ν on the dynamics and slacks s on the inequalities carry an ℓ1
penalty λ; an ∞-norm trust region, scaled per component, bounds the step.

* Acceptance: a filter on (θ, J), θ the scaled ℓ1 infeasibility, with sufficient decrease —
  ρ = actual/predicted decrease of J for cost steps, of θ for restoration steps — and a
  second-order correction (the same QP, right-hand side shifted by the error just measured)
  when a step is rejected. A ratio test on an ℓ1 merit stalls on the torque problem (Maratos).
* QP Hessian: the cost's, and once the iterate is nearly feasible the exact Lagrangian Hessian
  (dynamics and active nonconvex inequalities, weighted by the last QP's multipliers) made
  convex by ρ(CᵀC + EᵀE + GₐᵀGₐ): zero on the linearised constraints, positive definite by
  Finsler's lemma when the Lagrangian is positive on their null space (checked by inertia).
* Smaller QPs: once a QP needed no virtual controls the next one is solved without them, and
  without trust-region rows when the last step stayed inside the region; a smaller QP whose
  step leaves the region, or that fails, hands over to the full one (same solution otherwise).
* Polish: Newton–Lagrange steps on the KKT system of the identified active set, accepted only
  with right-signed multipliers and a positive reduced Hessian.

The QP has the same sparsity at every iteration: it is assembled once as sparse matrices for
Clarabel and each iteration overwrites values (``solver.update``) — nothing is re-canonicalised.

Shapes: x ``(N+1, nx)``, u ``(N, nu)``, p ``(np,)``; the engine knows no arm and no problem.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .model import Array
from .result import IterationRecord

__all__ = ["NLP", "SCPOutcome", "SCPSettings", "dynamics_hessian", "inequality_hessian", "psd_part",
           "reduced_hessian_positive", "solve_scp"]


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class SCPSettings:
    """Tuning of the SCP loop; units are scaled (each component divided by its scale)."""

    max_iterations: int = 100  # convex solves allowed, SOC solves included; range (10, 1000)
    penalty: float | None = None  # ℓ1 weight λ on scaled virtual controls in the QP; None: 1e3·(1 + |J0|)
    filter_beta: float = 0.99  # filter: a trial is acceptable when θ ≤ β θ_j ...; range (0.9, 0.9999)
    filter_gamma: float = 1e-5  # ... or J ≤ J_j − γ θ (θ: scaled ℓ1 infeasibility); range (1e-8, 1e-2)
    theta_growth: float = 4.0  # a cost step may multiply the infeasibility θ by this before the radius shrinks
    theta_small: float = 1e-3  # ... unless θ stays below this (scaled ℓ1 units); (1e-6, 1e-1)
    f_type_kappa: float = 1e-4  # a step is cost-reducing ("f-type") when ΔJ_pred ≥ κ θ²; range (1e-6, 1)
    theta_max_factor: float = 1e4  # largest infeasibility admitted: factor × θ(initial guess)
    trust_radius: float | None = None  # initial ∞-norm radius η0 (scaled), range (1e-3, 10); None: 4, or 1
    #   when the cost has flat directions (measured: 4 saves a third of the solves on fixed-time torque moves,
    #   and the torque-limited time-optimal move does not converge from it in 100 solves)
    trust_min: float = 1e-8  # η_min: below it the loop has stalled; range (1e-10, 1e-4)
    trust_max: float = 10.0  # η_max; range (1, 100)
    rho1: float = 0.1  # f-type steps need ρ = actual/predicted cost decrease ≥ rho1; below: shrink; (0.01, 0.3)
    rho2: float = 0.7  # ρ ≥ rho2: accept and grow; range (0.5, 0.9)
    shrink: float = 2.0  # radius divisor on shrink; range (1.5, 10)
    grow: float = 2.0  # radius factor on growth; range (1.5, 10)
    second_order_correction: bool = True  # re-solve with the measured defect when ρ < rho1
    hessian: str | None = None  # None: "exact", or "cost" when the cost has flat directions (free final time:
    #   measured 86 → 49 solves for the torque-limited move, 24 → 20 for the time preset at N = 800, same T);
    #   QP Hessian: "cost" (cost only), "exact" (cost + Σ μᵀ∇²F, convexified by ρCᵀC when
    #   positive on the constraints' null space, else "cost"), "lagrangian" (PSD part per interval; for study)
    proximal: float | None = None  # weight w of ½w‖d/scale‖² in the QP; None: 0, or 1e-6(1+|J0|)
    #   when J has flat directions (free final time)
    exact_below: float = 1e-1  # use the exact Hessian once the defect is below this [state units]
    aug_factor: float = 1e2  # ρ = factor · (1 + max|H|) in the augmentation ρCᵀC (then 100ρ); (10, 1e6);
    #   larger ρ conditions the QP worse: at N = 800 the torque move took 23 solves with 1e3, 13 with 1e2
    polish: bool = True  # Newton–Lagrange steps on the identified active set once SCP is close
    polish_defect: float = 1e-4  # try the polish once the defect is below this [state units]; (1e-6, 1e-2)
    polish_rounds: int = 12  # active-set corrections (add violated, release wrong-sign bounds); (1, 20)
    polish_max_move: float = 1.0  # the polished point must lie within this scaled ∞-distance of the SCP iterate
    hessian_eps: float = 1e-7  # relative step of the forward differences of the exact Jacobians in ∇²(μᵀF)
    defect_tol: float = 1e-8  # max |F(x_k, u_k, p) − x_{k+1}| for convergence [state units]
    constraint_tol: float = 1e-8  # max nonconvex-inequality violation for convergence
    predicted_tol: float = 1e-10  # predicted decrease of J / (1 + |J|) below which the iterate is stationary
    step_tol: float = 1e-9  # scaled ∞-norm step below which the iterate is stationary
    qp_tol: float = 1e-10  # Clarabel gap and feasibility tolerance; range (1e-12, 1e-7)
    lean_qp: bool | None = None  # try the QP without virtual controls (and trust-region rows) when they cannot
    #   bind; None: yes, unless the cost has flat directions (free final time: there it took 88 instead of
    #   21 solves at N = 400, measured)
    qp_refinement: bool | None = None  # Clarabel's iterative refinement of each KKT solve; None: only when
    #   the cost has flat directions (free final time)
    scale_floor: float = 1e-2  # smallest scale of a component (units of that component)
    verbose: bool = False  # one line per iteration through ``log``
    multistart: bool = True  # pose problems: three deterministic initial guesses per IK branch; False: one
    relaxation_first: bool = True  # free final time: return the convex relaxation's optimum without SCP when
    #   it satisfies every constraint (it is then globally optimal); False: always run SCP


    def for_problem(self, flat_cost: bool) -> SCPSettings:
        """These settings with every ``None`` default resolved for a cost with flat directions
        (free final time) or without (the measured choices are noted at the fields)."""
        return replace(
            self,
            trust_radius=self.trust_radius if self.trust_radius is not None else (1.0 if flat_cost else 4.0),
            hessian=self.hessian if self.hessian is not None else ("cost" if flat_cost else "exact"),
            lean_qp=self.lean_qp if self.lean_qp is not None else not flat_cost,
            qp_refinement=self.qp_refinement if self.qp_refinement is not None else flat_cost)


# ------------------------------------------------------------------------------- NLP
@dataclass
class NLP:
    """The nonlinear program in the engine's terms (no arm, no problem semantics).

    ``dynamics(x, u, p)`` with x ``(N, nx)`` (nodes 0..N−1), u ``(N, nu)`` returns
    (F ``(N, nx)``, ∂F/∂x ``(N, nx, nx)``, ∂F/∂u ``(N, nx, nu)``, ∂F/∂p ``(N, nx, np)``).
    ``cost_hess_u`` ``(N, nu)``: J = Σ cost_hess_u/2·u² + Σ cost_lin_p·p (+ constants).
    ``state_ineq(x)`` with x ``(N+1, nx)`` returns (g ``(N+1, m)``, ∂g/∂x ``(N+1, m, nx)``), g ≤ 0.
    ``stage_ineq(x, u)`` with x ``(N, nx)`` returns (c ``(N, q)``, ∂c/∂x, ∂c/∂u), c ≤ 0.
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
    cost_hess_u: Array
    cost_lin_p: Array
    state_ineq: Callable[[Array], tuple[Array, Array]] | None = None
    n_state_ineq: int = 0
    stage_ineq: Callable[[Array, Array], tuple[Array, Array, Array]] | None = None
    n_stage_ineq: int = 0
    x_scale: Array | None = None  # characteristic size of each state component (floor of the scaling)
    u_scale: Array | None = None  # ... of each control component
    p_scale: Array | None = None  # ... of each parameter

    def cost(self, u: Array, p: Array) -> float:
        return float(0.5 * np.sum(self.cost_hess_u * u * u) + self.cost_lin_p @ p)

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


@dataclass
class SCPOutcome:
    """What the engine returns; the caller wraps it into a :class:`~scp_arm.result.Result`."""

    status: str  # "optimal", "max_iterations", "solver_error"
    message: str
    x: Array
    u: Array
    p: Array
    cost: float
    iterations: int
    history: list[IterationRecord] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    penalty: float = math.nan


# ------------------------------------------------------------------------- the QP
class _Pattern:
    """A CSC matrix with a fixed sparsity pattern filled from COO values (duplicates summed)."""

    def __init__(self, rows: Array, cols: Array, shape: tuple[int, int]) -> None:
        key = np.asarray(cols, dtype=np.int64) * shape[0] + np.asarray(rows, dtype=np.int64)
        uniq, self.idx = np.unique(key, return_inverse=True)
        self.nnz = uniq.size
        r, c = uniq % shape[0], uniq // shape[0]
        indptr = np.searchsorted(c, np.arange(shape[1] + 1))
        self.matrix = sp.csc_matrix((np.zeros(self.nnz), r, indptr), shape=shape)

    def fill(self, vals: Array) -> None:
        self.matrix.data[:] = np.bincount(self.idx, weights=vals, minlength=self.nnz)


class _SubQP:
    """The convex subproblem with a fixed sparsity pattern, in Clarabel's form
    min ½yᵀPy + qᵀy  s.t.  Ay + s = b, s ∈ {0}^m_eq × R+^m_ineq.

    y = [dx (N+1)·nx | du N·nu | dp np | ν⁺ N·nx | ν⁻ N·nx | s_g (N+1)·m | s_c N·q].

    Three variants of one subproblem (same rows for dynamics, boundary conditions and
    inequalities, same multipliers): ``virtual`` and ``trust`` (the SCvx QP); without ν
    (``virtual=False``: for iterates whose linearisation is feasible — 40 % of the rows go);
    and without ν and trust-region rows (``trust=False``: rows only for the finite bounds; half
    the size again). Where the smaller QP's solution has ν = 0 and lies inside the trust
    region it is the SCvx QP's solution too (convexity: the dropped constraints are inactive).
    """

    def __init__(self, nlp: NLP, settings: SCPSettings, virtual: bool = True, trust: bool = True) -> None:
        self.nlp, self.settings = nlp, settings
        self.virtual, self.trust = virtual, trust
        N, nx, nu, n_p = nlp.N, nlp.nx, nlp.nu, nlp.n_p
        mg, mc = nlp.n_state_ineq, nlp.n_stage_ineq
        nvirt = N * nx if virtual else 0
        sizes = [(N + 1) * nx, N * nu, n_p, nvirt, nvirt, (N + 1) * mg, N * mc]
        offs = np.concatenate([[0], np.cumsum(sizes)])
        self.o_x, self.o_u, self.o_p, self.o_vp, self.o_vm, self.o_sg, self.o_sc, self.n = offs
        self.n = int(self.n)
        self.n_box = int(offs[3])  # dx, du, dp carry the trust-region box
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals_slots: list[tuple[str, slice]] = []
        self._slots: dict[str, slice] = {}
        nnz = 0

        def add(name: str, r: np.ndarray, c: np.ndarray) -> None:
            nonlocal nnz
            rows.append(np.asarray(r, dtype=np.int64).ravel())
            cols.append(np.asarray(c, dtype=np.int64).ravel())
            k = rows[-1].size
            self._slots[name] = slice(nnz, nnz + k)
            vals_slots.append((name, self._slots[name]))
            nnz += k

        k = np.arange(N)
        ix = np.arange(nx)
        # (a) dynamics rows r = k·nx + i:  dx_{k+1} − A dx_k − B du_k − P dp − ν⁺ + ν⁻ = r_k
        rdyn = (k[:, None] * nx + ix[None, :])  # (N, nx)
        add("dyn_next", rdyn, self.o_x + (k[:, None] + 1) * nx + ix[None, :])
        add("dyn_A", np.repeat(rdyn[:, :, None], nx, 2), self.o_x + k[:, None, None] * nx + ix[None, None, :]
            + 0 * rdyn[:, :, None])
        iu = np.arange(nu)
        add("dyn_B", np.repeat(rdyn[:, :, None], nu, 2), self.o_u + k[:, None, None] * nu + iu[None, None, :]
            + 0 * rdyn[:, :, None])
        if n_p:
            ip = np.arange(n_p)
            add("dyn_P", np.repeat(rdyn[:, :, None], n_p, 2), self.o_p + ip[None, None, :] + 0 * rdyn[:, :, None])
        if virtual:
            add("dyn_vp", rdyn, self.o_vp + rdyn)
            add("dyn_vm", rdyn, self.o_vm + rdyn)
        row = N * nx
        # (b) boundary conditions
        self.bc0 = np.flatnonzero(np.isfinite(nlp.x0))
        self.bcN = np.flatnonzero(np.isfinite(nlp.xN))
        add("bc0", row + np.arange(self.bc0.size), self.o_x + self.bc0)
        row += self.bc0.size
        add("bcN", row + np.arange(self.bcN.size), self.o_x + N * nx + self.bcN)
        row += self.bcN.size
        self.m_eq = row
        # (c, d) trust-region box on dx, du, dp: d ≤ ub, −d ≤ −lb (without the trust region:
        # rows only where the NLP has a finite bound)
        nb = self.n_box
        all_box = np.arange(nb)
        self.box_hi = all_box if trust else np.flatnonzero(np.isfinite(nlp.z_hi))
        self.box_lo = all_box if trust else np.flatnonzero(np.isfinite(nlp.z_lo))
        add("box_hi", row + np.arange(self.box_hi.size), self.box_hi)
        row += self.box_hi.size
        add("box_lo", row + np.arange(self.box_lo.size), self.box_lo)
        row += self.box_lo.size
        # (e) ν± ≥ 0 and slacks ≥ 0: −v ≤ 0
        nv = self.n - self.o_vp
        add("nonneg", row + np.arange(nv), self.o_vp + np.arange(nv))
        row += nv
        # (f) state inequalities: G_k dx_k − s_g ≤ −g
        if mg:
            kk = np.arange(N + 1)
            rg = row + kk[:, None] * mg + np.arange(mg)[None, :]  # (N+1, mg)
            add("g_x", np.repeat(rg[:, :, None], nx, 2), self.o_x + kk[:, None, None] * nx + ix[None, None, :]
                + 0 * rg[:, :, None])
            add("g_s", rg, self.o_sg + (rg - row))
            self.row_g = row
            row += (N + 1) * mg
        # (g) stage inequalities: C_x dx_k + C_u du_k − s_c ≤ −c
        if mc:
            rc = row + k[:, None] * mc + np.arange(mc)[None, :]
            add("c_x", np.repeat(rc[:, :, None], nx, 2), self.o_x + k[:, None, None] * nx + ix[None, None, :]
                + 0 * rc[:, :, None])
            add("c_u", np.repeat(rc[:, :, None], nu, 2), self.o_u + k[:, None, None] * nu + iu[None, None, :]
                + 0 * rc[:, :, None])
            add("c_s", rc, self.o_sc + (rc - row))
            self.row_c = row
            row += N * mc
        self.m = row
        self._A = _Pattern(np.concatenate(rows), np.concatenate(cols), (self.m, self.n))
        self.A = self._A.matrix
        self.vals = np.zeros(nnz)
        # constant entries
        self.vals[self._slots["dyn_next"]] = 1.0
        if virtual:
            self.vals[self._slots["dyn_vp"]] = -1.0
            self.vals[self._slots["dyn_vm"]] = 1.0
        self.vals[self._slots["bc0"]] = 1.0
        self.vals[self._slots["bcN"]] = 1.0
        self.vals[self._slots["box_hi"]] = 1.0
        self.vals[self._slots["box_lo"]] = -1.0
        self.vals[self._slots["nonneg"]] = -1.0
        if mg:
            self.vals[self._slots["g_s"]] = -1.0
        if mc:
            self.vals[self._slots["c_s"]] = -1.0
        # P: the union of three fixed patterns (upper triangle), values summed:
        #  (1) one (nx+nu+np)-square block per interval over (dx_k, du_k, dp): the Hessian;
        #  (2) one (2nx+nu)-square block per interval over (dx_k, du_k, dx_{k+1}): ρ C_kᵀC_k,
        #      the augmentation that makes an exact Lagrangian Hessian convex (see set_hessian);
        #  (3) the diagonal of the boundary-condition variables: ρ EᵀE.
        nz = nx + nu + n_p
        blk = np.concatenate([self.o_x + k[:, None] * nx + ix[None, :], self.o_u + k[:, None] * nu + iu[None, :],
                              np.broadcast_to(self.o_p + np.arange(n_p), (N, n_p))], axis=1)  # (N, nz)
        ta, tb = np.triu_indices(nz)
        self._tri = (ta, tb)
        ablk = np.concatenate([self.o_x + k[:, None] * nx + ix[None, :], self.o_u + k[:, None] * nu + iu[None, :],
                               self.o_x + (k[:, None] + 1) * nx + ix[None, :],
                               np.broadcast_to(self.o_p + np.arange(n_p), (N, n_p))], axis=1)  # (N, 2nx+nu+np)
        na = 2 * nx + nu + n_p
        aa, ab = np.meshgrid(np.arange(na), np.arange(na), indexing="ij")
        keep = ablk[0, aa.ravel()] <= ablk[0, ab.ravel()]  # same relative order at every k
        self._aug = (aa.ravel()[keep], ab.ravel()[keep])
        self._bc_idx = np.concatenate([self.o_x + self.bc0, self.o_x + N * nx + self.bcN])
        diag = np.arange(self.n_box)  # (4) a proximal diagonal on (dx, du, dp)
        prow = np.concatenate([blk[:, ta].ravel(), ablk[:, self._aug[0]].ravel(), self._bc_idx, diag])
        pcol = np.concatenate([blk[:, tb].ravel(), ablk[:, self._aug[1]].ravel(), self._bc_idx, diag])
        self.prox = np.zeros(self.n_box)
        self._P = _Pattern(prow, pcol, (self.n, self.n))
        self._n_aug = N * self._aug[0].size
        fa, fb = np.meshgrid(np.arange(nz), np.arange(nz), indexing="ij")
        self._full = (fa.ravel(), fb.ravel())
        self._H = _Pattern(blk[:, fa.ravel()].ravel(), blk[:, fb.ravel()].ravel(), (self.n_box, self.n_box))
        self.P = self._P.matrix
        hess = np.zeros((N, nz, nz))
        hess[:, nx + iu, nx + iu] = nlp.cost_hess_u
        self.cost_hess = hess
        self.aug_rho = 0.0
        self.aug_ineq: tuple[Array, Array] | None = None  # active inequality rows augmented in P
        self.set_hessian(hess)
        self.q = np.zeros(self.n)
        self.b = np.zeros(self.m)
        self.set_hessian(hess)
        self.cones = [clarabel.ZeroConeT(self.m_eq), clarabel.NonnegativeConeT(self.m - self.m_eq)]
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        st.input_sparse_dropzeros = False
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = settings.qp_tol
        st.tol_ktratio = 1e-8
        st.max_iter = 200
        # iterative refinement of every KKT solve: 40 % of Clarabel's time on these QPs (measured,
        # torque N = 100: 11.4 → 6.9 ms, same iterations and objective to 1e-10); the SCP iterate's
        # accuracy comes from the nonlinear evaluation and the Newton polish, not from the QP's last digits
        # — except when the cost is flat in some direction (free final time): those QPs are nearly
        # degenerate LPs, and without refinement the SCP needed 60 instead of 11 solves (measured)
        st.iterative_refinement_enable = settings.for_problem(nlp.flat_cost).qp_refinement
        self._clarabel_settings = st
        self.solver: Any = None

    def set_jacobians(self, A: Array, B: Array, P: Array, G: Array | None, Cx: Array | None,
                      Cu: Array | None) -> None:
        s = self._slots
        self.vals[s["dyn_A"]] = -A.ravel()
        self.vals[s["dyn_B"]] = -B.ravel()
        if self.nlp.n_p:
            self.vals[s["dyn_P"]] = -P.ravel()
        if G is not None:
            self.vals[s["g_x"]] = G.ravel()
        if Cx is not None and Cu is not None:
            self.vals[s["c_x"]] = Cx.ravel()
            self.vals[s["c_u"]] = Cu.ravel()
        self._A.fill(self.vals)

    def set_hessian(self, hess: Array, A: Array | None = None, B: Array | None = None, rho: float = 0.0,
                    P: Array | None = None, active: Array | None = None) -> None:
        """P from per-interval Hessian blocks ``(N, nz, nz)``, plus ρ(CᵀC + EᵀE) when ρ > 0.

        C_k = [−A_k, −B_k, I] is the dynamics Jacobian of interval k and E selects the
        boundary-condition variables and, with ``active`` (a 0/1 mask over (dx, du, dp)), the
        variables sitting on a bound (their linearised constraint on the face is d = 0). On the
        linearised constraints (C d = r, E d = e) the term ½ρ‖Cd − r‖² + ½ρ‖Ed − e‖² vanishes,
        so it changes no feasible step's model, while making P positive definite (Finsler) when
        the Lagrangian Hessian is positive on their null space; ``fill_rhs`` adds the linear term.
        """
        ta, tb = self._tri
        self.aug_rho = rho
        if rho > 0.0 and A is not None and B is not None:
            nx = A.shape[1]
            parts = [-A, -B, np.broadcast_to(np.eye(nx), A.shape)]
            if P is not None and P.shape[2]:
                parts.append(-P)
            ck = np.concatenate(parts, axis=2)  # C_k = [−A, −B, I, −P], (N, nx, 2nx+nu+np)
            aug = rho * np.einsum("kia,kib->kab", ck, ck)
            vals_aug = aug[:, self._aug[0], self._aug[1]].ravel()
        else:
            vals_aug = np.zeros(self._n_aug)
        vals_bc = np.full(self._bc_idx.size, rho)
        diag = self.prox if active is None else self.prox + rho * active
        self._P.fill(np.concatenate([hess[:, ta, tb].ravel(), vals_aug, vals_bc, diag]))

    def box_hessian_positive(self) -> bool:
        """Is P, restricted to (dx, du, dp), positive definite? (ν and slacks carry no curvature.)"""
        nb = self.n_box
        pu = self.P[:nb, :nb]
        full = sp.csc_matrix(pu + pu.T - sp.diags(pu.diagonal()))
        if not np.all(np.isfinite(full.data)):
            return False
        return reduced_hessian_positive(full, sp.csc_matrix((0, nb)), rho=0.0)

    def full_hessian(self, hess: Array) -> sp.csc_matrix:
        """The symmetric (possibly indefinite) matrix of per-interval blocks on (dx, du, dp)."""
        fa, fb = self._full
        self._H.fill(hess[:, fa, fb].ravel())
        return self._H.matrix.copy()

    def solve(self) -> tuple[str, Array, Array, float]:
        """Solve with the current values; returns (status, y, dual z, objective)."""
        if self.solver is None:
            self.solver = clarabel.DefaultSolver(self.P, self.q, self.A, self.b, self.cones,
                                                 self._clarabel_settings)
        else:
            self.solver.update(P=self.P.data, q=self.q, A=self.A.data, b=self.b)
        sol = self.solver.solve()
        status = str(sol.status)
        return status, np.asarray(sol.x), np.asarray(sol.z), float(sol.obj_val)


def _bound_duals(qp: _SubQP, z: Array, room_hi: Array, room_lo: Array, radius: Array) -> tuple[Array, Array]:
    """Masks over (dx, du, dp) of the bounds whose rows carry a positive multiplier in the QP
    just solved — where the row is the NLP's bound, not the trust region (room ≤ radius)."""
    nb, nh = qp.n_box, qp.box_hi.size
    zh, zl = z[qp.m_eq:qp.m_eq + nh], z[qp.m_eq + nh:qp.m_eq + nh + qp.box_lo.size]
    tol = 1e-8 * (1.0 + float(np.max(np.abs(z[:qp.m_eq]), initial=0.0)))
    hi, lo = np.zeros(nb, dtype=bool), np.zeros(nb, dtype=bool)
    hi[qp.box_hi] = (zh > tol) & (room_hi[qp.box_hi] <= radius[qp.box_hi])
    lo[qp.box_lo] = (zl > tol) & (room_lo[qp.box_lo] <= radius[qp.box_lo])
    return hi, lo


def _within(parts: tuple[Array, Array, Array, Array], scale: Array, eta: float) -> bool:
    """Does the step (dx, du, dp, ·) lie inside the scaled ∞-norm trust region of radius eta?"""
    dx, du, dp, _ = parts
    return bool(np.max(np.abs(np.concatenate([dx.ravel(), du.ravel(), dp]) / scale)) <= eta)


# ------------------------------------------------------------------ second derivatives
def _forward_differences(grad: Callable[[Array, Array, int], Array], x: Array, u: Array,
                         eps: Array) -> tuple[Array, Array]:
    """A per-interval gradient and its forward-difference Jacobian over the first ``eps.size``
    components of (x_k, u_k), all ``eps.size + 1`` evaluations in one batched call (the rows are
    independent intervals). ``grad(xb, ub, copies)`` gets x, u stacked ``copies`` times and
    returns ``(copies·n, q)``. Returns (gradient ``(n, q)``, Jacobian ``(n, q, eps.size)``).
    The error O(eps) only shapes SCP's step: its fixed point is set by the exact Jacobians.
    """
    n, nx, nu, m = x.shape[0], x.shape[1], u.shape[1], eps.size
    shift = np.zeros((m + 1, nx + nu))
    shift[1:, :m] = np.diag(eps)
    xb = (x[None] + shift[:, None, :nx]).reshape(-1, nx)
    ub = (u[None] + shift[:, None, nx:]).reshape(-1, nu)
    g = grad(xb, ub, m + 1).reshape(m + 1, n, -1)
    return g[0], ((g[1:] - g[0]) / eps[:, None, None]).transpose(1, 2, 0)


def dynamics_hessian(nlp: NLP, x: Array, u: Array, p: Array, w: Array, eps: Array) -> Array:
    """∇²_{(x_k, u_k, p)} (w_kᵀ F(x_k, u_k, p)) for every interval, ``(N, nz, nz)``, symmetrised.

    Forward differences (steps ``eps`` per component) of the exact Jacobians — the Jacobians
    themselves are analytic; only this curvature model is differenced. x ``(N, nx)``.
    """
    nx, nu, n_p = nlp.nx, nlp.nu, nlp.n_p
    nz, n = nx + nu + n_p, x.shape[0]
    hess = np.zeros((n, nz, nz))

    def gradient(xx: Array, uu: Array, pp: Array, copies: int) -> Array:
        _, A, B, P = nlp.dynamics(xx, uu, pp)
        ww = np.tile(w, (copies, 1))
        grad = [np.einsum("ki,kij->kj", ww, A), np.einsum("ki,kij->kj", ww, B)]
        if n_p:
            grad.append(np.einsum("ki,kij->kj", ww, P))
        return np.concatenate(grad, axis=1)

    m = nx + nu
    g0, hess[:, :, :m] = _forward_differences(lambda xx, uu, c: gradient(xx, uu, p, c), x, u, eps[:m])
    for j in range(m, nz):  # the parameters, shared by every interval: one call each
        dp = np.zeros(n_p)
        dp[j - m] = eps[j]
        hess[:, :, j] = (gradient(x, u, p + dp, 1) - g0) / eps[j]
    return 0.5 * (hess + hess.transpose(0, 2, 1))


def inequality_hessian(nlp: NLP, x: Array, u: Array, lam_g: Array | None, lam_c: Array | None,
                       eps: Array) -> Array:
    """Σ λ ∇² of the nonconvex inequalities per interval, ``(N, nz, nz)`` over (x_k, u_k, p).

    ``lam_g`` ``(N+1, m)`` weighs the state inequalities at nodes 0..N−1 (node N has no interval
    block; its curvature is left out of the model), ``lam_c`` ``(N, q)`` the stage inequalities.
    Forward differences of their exact Jacobians. x ``(N+1, nx)``, u ``(N, nu)``.
    """
    nx, nu, n_p = nlp.nx, nlp.nu, nlp.n_p
    n = u.shape[0]
    hess = np.zeros((n, nx + nu + n_p, nx + nu + n_p))
    state_ineq, stage_ineq = nlp.state_ineq, nlp.stage_ineq
    if state_ineq is not None and lam_g is not None and np.any(lam_g[:n]):
        lg = lam_g[:n]

        def grad_g(xx: Array, _uu: Array, copies: int) -> Array:
            return np.einsum("ki,kij->kj", np.tile(lg, (copies, 1)), state_ineq(xx)[1])

        hess[:, :nx, :nx] = _forward_differences(grad_g, x[:n], u, eps[:nx])[1]
    if stage_ineq is not None and lam_c is not None and np.any(lam_c):
        lc = lam_c

        def grad_c(xx: Array, uu: Array, copies: int) -> Array:
            _, Cx, Cu = stage_ineq(xx, uu)
            ww = np.tile(lc, (copies, 1))
            return np.concatenate([np.einsum("ki,kij->kj", ww, Cx), np.einsum("ki,kij->kj", ww, Cu)], axis=1)

        hess[:, :nx + nu, :nx + nu] += _forward_differences(grad_c, x[:n], u, eps[:nx + nu])[1]
    return 0.5 * (hess + hess.transpose(0, 2, 1))


def psd_part(hess: Array) -> Array:
    """The projection of each symmetric block of ``(K, n, n)`` on the PSD cone (negative eigenvalues → 0)."""
    vals, vecs = np.linalg.eigh(hess)
    return np.einsum("kij,kj,klj->kil", vecs, np.maximum(vals, 0.0), vecs)


# ----------------------------------------------------------------------- Newton polish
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
        lu = spla.splu(m, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:
        return False
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return False  # pragma: no cover - SuperLU pivoted off the diagonal: no inertia to read
    return bool(np.all(lu.U.diagonal() > 0.0))


def _newton_polish(nlp: NLP, qp: _SubQP, x: Array, u: Array, p: Array, mu: Array, scale: Array,
                   st: SCPSettings, say: Callable[[str], None] | None = None,
                   hint: tuple[Array, Array] | None = None, ineq_hint: tuple[Array, Array] | None = None
                   ) -> tuple[bool, Array, Array, Array, str, int]:
    with np.errstate(all="ignore"):  # a diverging Newton run is detected and declined, not warned about
        return _newton_polish_impl(nlp, qp, x, u, p, mu, scale, st, say, hint, ineq_hint)


def _newton_polish_impl(nlp: NLP, qp: _SubQP, x: Array, u: Array, p: Array, mu: Array, scale: Array,
                        st: SCPSettings, say: Callable[[str], None] | None,
                        hint: tuple[Array, Array] | None = None, ineq_hint: tuple[Array, Array] | None = None
                        ) -> tuple[bool, Array, Array, Array, str, int]:
    """Newton–Lagrange steps on the KKT system of the active set identified by SCP.

    Bounds active at (x, u, p) and the boundary conditions fix their variables; active
    nonconvex inequalities become equalities. The Hessian is the exact Lagrangian Hessian
    (``dynamics_hessian`` with the current multipliers, not convexified). A bound whose
    multiplier comes out with the wrong sign is released, a violated bound is added, and the
    round repeated (``polish_rounds`` at most). Succeeds when the defect vanishes, no bound or inequality is violated,
    every active one has a multiplier of the right sign and the point moved only locally.
    Returns (ok, x, u, p, reason, newton_steps).
    """
    N, nx, nu = nlp.N, nlp.nx, nlp.nu
    nb = qp.n_box
    lo, hi = nlp.z_lo, nlp.z_hi
    z_start = np.concatenate([x.ravel(), u.ravel(), p])
    tol_act = 1e-7 * scale
    at_hi = hi - z_start <= tol_act
    at_lo = z_start - lo <= tol_act
    if hint is not None:  # the last QP's multipliers name the active bounds (sharper than proximity)
        at_hi, at_lo = np.logical_and(at_hi, hint[0]), np.logical_and(at_lo, hint[1])
    bc_fixed = np.zeros(nb, dtype=bool)
    bc_fixed[qp.o_x + qp.bc0] = True
    bc_fixed[qp.o_x + N * nx + qp.bcN] = True
    node_fixed: Any = np.all(bc_fixed[: (N + 1) * nx].reshape(N + 1, nx), axis=1)
    mg, mc = nlp.n_state_ineq, nlp.n_stage_ineq
    # active nonconvex inequalities (masks), except at nodes the boundary conditions fix (a zero
    # row there): near zero, and — given the last QP's multipliers — with a positive one
    g_act: Any = np.zeros((N + 1, mg), dtype=bool)
    c_act: Any = np.zeros((N, mc), dtype=bool)
    if nlp.state_ineq is not None:
        g_act = np.logical_and(nlp.state_ineq(x)[0] >= -1e-7, ~node_fixed[:, None])
        if ineq_hint is not None and ineq_hint[0].size:
            g_act = np.logical_and(g_act, ineq_hint[0])
    if nlp.stage_ineq is not None:
        c_act = nlp.stage_ineq(x[:-1], u)[0] >= -1e-7
        if ineq_hint is not None and ineq_hint[1].size:
            c_act = np.logical_and(c_act, ineq_hint[1])
    eps = np.concatenate([scale[:nx], scale[qp.o_u:qp.o_u + nu], scale[qp.o_p:]]) * st.hessian_eps
    g_rows = c_rows = ineq_rows = np.zeros(0, dtype=np.int64)

    def set_rows() -> None:
        nonlocal g_rows, c_rows, ineq_rows
        g_rows, c_rows = np.flatnonzero(g_act.ravel()), np.flatnonzero(c_act.ravel())
        ineq_rows = np.concatenate([qp.row_g + g_rows if mg else g_rows, qp.row_c + c_rows if mc else c_rows])

    def ineq_multipliers(lam_: Array) -> tuple[Array, Array]:
        lg, lc = np.zeros((N + 1) * mg), np.zeros(N * mc)
        lg[g_rows] = lam_[N * nx:N * nx + g_rows.size]
        lc[c_rows] = lam_[N * nx + g_rows.size:]
        return lg.reshape(N + 1, mg), lc.reshape(N, mc)
    steps = 0

    def unpack(z: Array) -> tuple[Array, Array, Array]:
        return z[:qp.o_u].reshape(N + 1, nx), z[qp.o_u:qp.o_p].reshape(N, nu), z[qp.o_p:]

    def linearise(z: Array) -> tuple[Array, sp.csc_matrix, Array]:
        """(constraint values c, their Jacobian on (dx, du, dp), the cost gradient)."""
        xx, uu, pp = unpack(z)
        F, A, B, P = nlp.dynamics(xx[:-1], uu, pp)
        vals = [(xx[1:] - F).ravel()]
        G = Cx = Cu = None
        if nlp.state_ineq is not None:
            g_all, G = nlp.state_ineq(xx)
            vals.append(g_all.ravel()[g_rows])
        if nlp.stage_ineq is not None:
            c_all, Cx, Cu = nlp.stage_ineq(xx[:-1], uu)
            vals.append(c_all.ravel()[c_rows])
        qp.set_jacobians(A, B, P, G, Cx, Cu)
        jac = qp.A[np.concatenate([np.arange(N * nx), ineq_rows]), :nb]
        grad = np.zeros(nb)
        grad[qp.o_u:qp.o_p] = (nlp.cost_hess_u * uu).ravel()
        grad[qp.o_p:] = nlp.cost_lin_p
        return np.concatenate(vals), jac, grad

    for _round in range(st.polish_rounds):
        set_rows()
        fixed = at_hi | at_lo | bc_fixed
        free = np.flatnonzero(~fixed)
        z = z_start.copy()
        z[at_hi] = hi[at_hi]
        z[at_lo] = lo[at_lo]
        lam = np.concatenate([mu.ravel(), np.zeros(ineq_rows.size)])
        hess_mat = None
        last_step = math.inf
        for _ in range(8):
            steps += 1
            c, jac, grad = linearise(z)
            if hess_mat is None or last_step > 1e-6:  # reuse the Hessian once the steps are small
                xx, uu, pp = unpack(z)
                hess = dynamics_hessian(nlp, xx[:-1], uu, pp, -lam[: N * nx].reshape(N, nx), eps) + qp.cost_hess
                if ineq_rows.size:
                    hess = hess + inequality_hessian(nlp, xx, uu, *ineq_multipliers(lam), eps)
                hess_mat = qp.full_hessian(hess)[free][:, free]
            cf = jac[:, free]
            kkt = sp.bmat([[hess_mat, cf.T], [cf, None]], format="csc")
            try:
                sol = spla.splu(kkt).solve(np.concatenate([-grad[free], -c]))
            except RuntimeError as exc:  # singular KKT matrix
                return False, x, u, p, f"singular KKT system: {exc}", steps
            if not np.all(np.isfinite(sol)):
                return False, x, u, p, "non-finite Newton step", steps
            d = sol[: free.size]
            if not np.all(np.isfinite(z[free] + d)) or np.max(np.abs(d) / scale[free]) > 1e3:
                return False, x, u, p, "the Newton iteration diverged", steps
            z[free] += d
            lam = sol[free.size:]
            last_step = float(np.max(np.abs(d) / scale[free]))
            if say is not None:
                say(f"     newton {steps}: |c| {np.max(np.abs(c)):.2e}  step {last_step:.2e}")
            if last_step <= 1e-12:
                break
            if np.any(z[qp.o_p:] < lo[qp.o_p:]) or np.any(z[qp.o_p:] > hi[qp.o_p:]):
                break  # a parameter left its bounds (h ≤ 0 has no dynamics): fix it and retry
        over, under = z > hi + 1e-12 * scale, z < lo - 1e-12 * scale
        if not (over.any() or under.any()):
            c, jac, grad = linearise(z)
            defect = float(np.max(np.abs(c[: N * nx])))
            if defect > 1e-2 * st.defect_tol:
                return False, x, u, p, f"Newton did not converge (defect {defect:.1e})", steps
        if say is not None:
            say(f"     round {_round}: {int(at_hi.sum() + at_lo.sum())} active bounds, "
                f"{int(over.sum() + under.sum())} violated")
        if over.any() or under.any():  # add the violated bounds to the active set, try again
            at_hi |= over
            at_lo |= under
            mu = lam[: N * nx]
            continue
        if float(np.max(np.abs(z - z_start) / scale)) > st.polish_max_move:
            return False, x, u, p, "the polish moved away from the SCP iterate", steps
        if not reduced_hessian_positive(hess_mat, jac[:, free]):
            return False, x, u, p, "second-order sufficiency not shown (reduced Hessian not positive)", steps
        xx, uu, pp = unpack(z)
        viol_g, viol_c = np.zeros_like(g_act), np.zeros_like(c_act)
        if nlp.state_ineq is not None:
            viol_g = (nlp.state_ineq(xx)[0] > 1e-2 * st.constraint_tol) & ~g_act
        if nlp.stage_ineq is not None:
            viol_c = (nlp.stage_ineq(xx[:-1], uu)[0] > 1e-2 * st.constraint_tol) & ~c_act
        if viol_g.any() or viol_c.any():  # add the violated inequalities to the active set, try again
            g_act |= viol_g
            c_act |= viol_c
            mu = lam[: N * nx]
            if say is not None:
                say(f"     round {_round}: {int(viol_g.sum() + viol_c.sum())} inequalities violated")
            continue
        lam_g, lam_c = ineq_multipliers(lam)
        tol_l = 1e-8 * (1.0 + float(np.max(np.abs(lam[N * nx:]), initial=0.0)))
        wrong_g, wrong_c = g_act & (lam_g < -tol_l), c_act & (lam_c < -tol_l)
        # multipliers of active bounds: (∇f + Jᵀλ)_b ≤ 0 at an upper bound, ≥ 0 at a lower bound
        r = grad + jac.T @ lam
        tol_r = 1e-8 * (1.0 + float(np.max(np.abs(grad))))
        wrong_hi = at_hi & ~bc_fixed & (r > tol_r)
        wrong_lo = at_lo & ~bc_fixed & (r < -tol_r)
        if say is not None:
            say(f"     round {_round}: {int(wrong_hi.sum() + wrong_lo.sum() + wrong_g.sum() + wrong_c.sum())} "
                "with wrong-signed multipliers")
        if not (wrong_hi.any() or wrong_lo.any() or wrong_g.any() or wrong_c.any()):
            return True, xx.copy(), uu.copy(), pp.copy(), "ok", steps
        if wrong_g.any() or wrong_c.any():  # release the wrong-signed inequalities first
            g_act &= ~wrong_g
            c_act &= ~wrong_c
            mu = lam[: N * nx]
            continue
        # release the wrong-signed bounds: all of them in the first rounds, then the one with the
        # most wrong-signed multiplier at a time (that avoids cycling)
        if _round < st.polish_rounds // 3:
            at_hi &= ~wrong_hi
            at_lo &= ~wrong_lo
        else:
            worst_idx = int(np.argmax(np.where(wrong_hi, r, 0.0) - np.where(wrong_lo, r, 0.0)))
            at_hi[worst_idx] = at_lo[worst_idx] = False
        mu = lam[: N * nx]
    return False, x, u, p, f"the active set did not settle in {st.polish_rounds} rounds", steps


# ------------------------------------------------------------------------- the loop
def solve_scp(nlp: NLP, x: Array, u: Array, p: Array | None = None, settings: SCPSettings | None = None,
              log: Callable[[str], None] | None = None) -> SCPOutcome:
    """Run SCvx from the initial guess (x ``(N+1, nx)``, u ``(N, nu)``, p ``(np,)``)."""
    st = (settings or SCPSettings()).for_problem(nlp.flat_cost)
    t_start = time.perf_counter()
    timings = {"jacobians": 0.0, "qp_build": 0.0, "qp_solve": 0.0}
    N, nx, nu, n_p = nlp.N, nlp.nx, nlp.nu, nlp.n_p
    x = np.array(x, dtype=float)
    u = np.array(u, dtype=float)
    p = np.zeros(0) if p is None else np.array(p, dtype=float)
    # the guess is made to satisfy boundary conditions and bounds exactly (they are convex)
    x[0] = np.where(np.isfinite(nlp.x0), nlp.x0, x[0])
    x[N] = np.where(np.isfinite(nlp.xN), nlp.xN, x[N])
    x = np.clip(x, nlp.x_lo, nlp.x_hi)
    u = np.clip(u, nlp.u_lo, nlp.u_hi)
    p = np.clip(p, nlp.p_lo, nlp.p_hi)
    t0 = time.perf_counter()
    qp = _SubQP(nlp, st)
    timings["qp_build"] += time.perf_counter() - t0
    # scales: the guess's magnitude per component, floored by the NLP's characteristic sizes
    sx = np.maximum(np.max(np.abs(x), axis=0), st.scale_floor if nlp.x_scale is None else nlp.x_scale)
    su = np.maximum(np.max(np.abs(u), axis=0), st.scale_floor if nlp.u_scale is None else nlp.u_scale)
    spp = np.maximum(np.abs(p), st.scale_floor if nlp.p_scale is None else nlp.p_scale)
    scale = np.concatenate([np.tile(sx, N + 1), np.tile(su, N), spp])
    wv = np.tile(1.0 / sx, N)  # penalty weight of each virtual control component
    # a proximal term ½w‖d/scale‖² regularises QPs whose cost has no curvature in some
    # directions (free final time: J = N h is linear); it vanishes at a fixed point (d = 0)
    prox_w = st.proximal if st.proximal is not None else (
        1e-6 * (1.0 + abs(nlp.cost(u, p))) if nlp.flat_cost else 0.0)
    prox_min = 1e-4 * prox_w  # the continuation below lowers the weight down to this
    if prox_w > 0.0:
        qp.prox = prox_w / (scale * scale)
    lam = st.penalty if st.penalty is not None else 1e3 * (1.0 + abs(nlp.cost(u, p)))
    assert st.trust_radius is not None
    eta = st.trust_radius
    history: list[IterationRecord] = []
    z_lo, z_hi = nlp.z_lo, nlp.z_hi

    def evaluate(xx: Array, uu: Array, pp: Array) -> dict[str, Any]:
        """Dynamics defect, Jacobians, inequality values and Jacobians, cost at (xx, uu, pp)."""
        t = time.perf_counter()
        F, A, B, P = nlp.dynamics(xx[:-1], uu, pp)
        ev: dict[str, Any] = {"defect": F - xx[1:], "A": A, "B": B, "P": P}
        if nlp.state_ineq is not None:
            ev["g"], ev["G"] = nlp.state_ineq(xx)
        if nlp.stage_ineq is not None:
            ev["c"], ev["Cx"], ev["Cu"] = nlp.stage_ineq(xx[:-1], uu)
        ev["cost"] = nlp.cost(uu, pp)
        timings["jacobians"] += time.perf_counter() - t
        return ev

    def merit(ev: dict[str, Any], lam_: float) -> float:
        m = ev["cost"] + lam_ * float(wv @ np.abs(ev["defect"]).ravel())
        if "g" in ev:
            m += lam_ * float(np.sum(np.maximum(ev["g"], 0.0)))
        if "c" in ev:
            m += lam_ * float(np.sum(np.maximum(ev["c"], 0.0)))
        return m

    def infeas(ev: dict[str, Any]) -> tuple[float, float]:
        d = float(np.max(np.abs(ev["defect"])))
        v = 0.0
        for key in ("g", "c"):
            if key in ev and ev[key].size:
                v = max(v, float(np.max(ev[key])))
        return d, max(v, 0.0)

    def fill_rhs(ev: dict[str, Any], shift_dyn: Array | None = None, shift_g: Array | None = None,
                 shift_c: Array | None = None, target: _SubQP | None = None) -> None:
        """b and q of ``target`` (default: the SCvx QP) for the linearisation in ev at z̄ = (x, u, p),
        trust radius eta."""
        t_ = qp if target is None else target
        r = -ev["defect"] if shift_dyn is None else shift_dyn
        # dynamics row: dx_{k+1} − A dx − B du − P dp − ν = F − x_{k+1} (= defect) ... sign:
        # x_{k+1}+dx_{k+1} = F + A dx + B du + P dp + ν  ⇒  dx_{k+1} − A dx − … − ν = defect
        t_.b[: N * nx] = -r.ravel()
        i = N * nx
        t_.b[i:i + t_.bc0.size] = nlp.x0[t_.bc0] - x[0, t_.bc0]
        i += t_.bc0.size
        t_.b[i:i + t_.bcN.size] = nlp.xN[t_.bcN] - x[N, t_.bcN]
        i += t_.bcN.size
        zbar = np.concatenate([x.ravel(), u.ravel(), p])
        if t_.trust:
            ub = np.minimum(z_hi - zbar, eta * scale)
            lb = np.maximum(z_lo - zbar, -eta * scale)
        else:
            ub, lb = z_hi - zbar, z_lo - zbar
        nh, nl = t_.box_hi.size, t_.box_lo.size
        t_.b[i:i + nh] = ub[t_.box_hi]
        t_.b[i + nh:i + nh + nl] = -lb[t_.box_lo]
        i += nh + nl
        t_.b[i:i + t_.n - t_.o_vp] = 0.0
        if nlp.state_ineq is not None:
            g = ev["g"] if shift_g is None else shift_g
            t_.b[t_.row_g:t_.row_g + g.size] = -g.ravel()
        if nlp.stage_ineq is not None:
            c = ev["c"] if shift_c is None else shift_c
            t_.b[t_.row_c:t_.row_c + c.size] = -c.ravel()
        t_.q[:] = 0.0
        t_.q[t_.o_u:t_.o_u + N * nu] = (nlp.cost_hess_u * u).ravel()
        t_.q[t_.o_p:t_.o_p + n_p] = nlp.cost_lin_p
        if t_.virtual:
            t_.q[t_.o_vp:t_.o_vm] = lam * wv
            t_.q[t_.o_vm:t_.o_sg] = lam * wv
        t_.q[t_.o_sg:] = lam
        if t_.aug_rho > 0.0:  # the linear part of ½ρ‖C d − r‖² + ½ρ‖E d − e‖² (+ active inequalities)
            nb = t_.n_box
            t_.q[:nb] -= t_.aug_rho * (t_.A[: t_.m_eq, :nb].T @ t_.b[: t_.m_eq])
            if t_.aug_ineq is not None:
                act_g, act_c = t_.aug_ineq
                rows = []
                if act_g.size:
                    rows.append(t_.row_g + np.flatnonzero(act_g[:N].ravel()))
                if act_c.size:
                    rows.append(t_.row_c + np.flatnonzero(act_c.ravel()))
                idx = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
                if idx.size:
                    t_.q[:nb] -= t_.aug_rho * (t_.A[idx, :nb].T @ t_.b[idx])

    def lagrangian_hessian(xx: Array, uu: Array, pp: Array, w: Array) -> Array:
        t = time.perf_counter()
        hess = dynamics_hessian(nlp, xx[:-1], uu, pp, w, np.concatenate([sx, su, spp]) * st.hessian_eps)
        hess = psd_part(hess + qp.cost_hess)
        timings["hessian"] = timings.get("hessian", 0.0) + time.perf_counter() - t
        return hess

    def split(y: Array, t_: _SubQP) -> tuple[Array, Array, Array, Array]:
        dx = y[t_.o_x:t_.o_u].reshape(N + 1, nx)
        du = y[t_.o_u:t_.o_p].reshape(N, nu)
        dp = y[t_.o_p:t_.o_vp]
        nu_ = (y[t_.o_vp:t_.o_vm] - y[t_.o_vm:t_.o_sg]).reshape(N, nx) if t_.virtual else np.zeros((N, nx))
        return dx, du, dp, nu_

    def run_qp(t_: _SubQP) -> tuple[str, Array, Array, float]:
        t = time.perf_counter()
        out = t_.solve()
        timings["qp_solve"] += time.perf_counter() - t
        return out

    variants: dict[str, _SubQP] = {"full": qp}

    def variant(kind: str) -> _SubQP:
        """The SCvx QP ("full"), or without ν ("no_virtual"), or without ν and trust region ("lean")."""
        if kind not in variants:
            t = time.perf_counter()
            v = _SubQP(nlp, st, virtual=False, trust=kind == "no_virtual")
            v.prox = qp.prox
            variants[kind] = v
            timings["qp_build"] += time.perf_counter() - t
        return variants[kind]

    def set_prox(w: float) -> None:
        for v in variants.values():
            v.prox = w / (scale * scale)

    def say(msg: str) -> None:
        if st.verbose and log is not None:
            log(msg)

    def theta(ev_: dict[str, Any]) -> float:
        """Scaled ℓ1 infeasibility: Σ |defect|/scale + Σ max(g, 0) + Σ max(c, 0)."""
        return (merit(ev_, 1.0) - ev_["cost"])

    def acceptable(th: float, f: float, filt: list[tuple[float, float]]) -> bool:
        if th > theta_max:
            return False
        return all(th <= st.filter_beta * tj or f <= fj - st.filter_gamma * th for tj, fj in filt)

    ev = evaluate(x, u, p)
    theta_max = max(st.theta_max_factor * theta(ev), 1.0)
    filt: list[tuple[float, float]] = []
    polish_below = st.polish_defect
    newton_steps = 0
    duals: Array | None = None  # dynamics multipliers of the last QP with ν = 0 (Clarabel's sign)
    mg, mc = nlp.n_state_ineq, nlp.n_stage_ineq
    ineq_duals: tuple[Array | None, Array | None] = (None, None)  # ... and of the nonconvex inequalities

    def active_rows(ev_: dict[str, Any]) -> tuple[Array, Array]:
        """Masks of the nonconvex inequalities active at z̄ with a positive multiplier."""
        out = []
        for key, lam_ in (("g", ineq_duals[0]), ("c", ineq_duals[1])):
            if key not in ev_ or lam_ is None:
                out.append(np.zeros((0, 0), dtype=bool))
                continue
            out.append((ev_[key] >= -1e-7) & (lam_ > 1e-9 * (1.0 + float(np.max(lam_)))))
        return out[0], out[1]

    def ineq_augmentation(ev_: dict[str, Any], act_g: Array, act_c: Array, rho_: float) -> Array:
        """ρ Σ GᵀG over the active inequality rows, as per-interval blocks ``(N, nz, nz)`` (node N
        has no block: it is left out, as its curvature is)."""
        out = np.zeros_like(qp.cost_hess)
        if act_g.size:
            G = ev_["G"][:N] * act_g[:N, :, None]
            out[:, :nx, :nx] += rho_ * np.einsum("kia,kib->kab", G, G)
        if act_c.size:
            C = np.concatenate([ev_["Cx"], ev_["Cu"]], axis=2) * act_c[:, :, None]
            out[:, :nx + nu, :nx + nu] += rho_ * np.einsum("kia,kib->kab", C, C)
        return out

    solves = 0
    lean_next: str | None = None  # the smaller QP variant to try first at the next iteration
    lean_failed = False  # the lean variant failed numerically once in this run
    lean_next = "no_virtual" if st.lean_qp else None  # the guess is usually near-feasible: try without ν first
    bound_hint: tuple[Array, Array] | None = None  # bounds active in the last QP (positive multiplier)
    lean_used = [0, 0]  # iterations whose step came from the SCvx QP, from a smaller variant
    status, message = "max_iterations", f"no convergence within {st.max_iterations} convex solves"
    it = 0
    while solves < st.max_iterations:
        it += 1
        t = time.perf_counter()
        hess_used = qp.cost_hess
        hess_args: tuple[Any, ...] = (qp.cost_hess,)  # what set_hessian receives, for every variant
        aug_rows: tuple[Array, Array] | None = None  # active inequality rows in the augmentation
        hess_before = timings.get("hessian", 0.0)
        if st.hessian == "lagrangian" and duals is not None:
            hess_used = lagrangian_hessian(x, u, p, -duals)
            hess_args = (hess_used,)
        elif st.hessian == "exact" and duals is not None and infeas(ev)[0] <= st.exact_below:
            th_ = time.perf_counter()
            eps_h = np.concatenate([sx, su, spp]) * st.hessian_eps
            hl = dynamics_hessian(nlp, x[:-1], u, p, -duals, eps_h) + qp.cost_hess
            hl = hl + inequality_hessian(nlp, x, u, ineq_duals[0], ineq_duals[1], eps_h)
            rho_aug = st.aug_factor * (1.0 + float(np.max(np.abs(hl))))
            zb = np.concatenate([x.ravel(), u.ravel(), p])
            on_bound = (z_hi - zb <= 1e-9 * scale) | (zb - z_lo <= 1e-9 * scale)
            if bound_hint is not None:  # augment only bounds the last QP held with a positive multiplier:
                on_bound &= np.logical_or(*bound_hint)  # ½ρd² on a bound about to be released slows it
            on_bound = on_bound.astype(float)
            act_g, act_c = active_rows(ev)
            # tries: the dynamics and boundary conditions augmented (zero on every linearised-feasible
            # step), with ρ and 100ρ (Finsler's ρ grows as the null-space curvature shrinks); then the
            # active bounds and inequalities too — that holds them (leaving one costs ½ρd²; measured
            # at N = 800 as 13 instead of 6 solves), so only when needed
            for rho_t, with_active in ((rho_aug, False), (100.0 * rho_aug, False), (rho_aug, True),
                                       (100.0 * rho_aug, True)):
                h_aug = hl + ineq_augmentation(ev, act_g, act_c, rho_t) if with_active else hl
                qp.set_hessian(h_aug, ev["A"], ev["B"], rho_t, ev["P"], on_bound if with_active else None)
                if qp.box_hessian_positive():  # P on (dx, du, dp) is the same in every variant
                    hess_used = hl
                    hess_args = (h_aug, ev["A"], ev["B"], rho_t, ev["P"], on_bound if with_active else None)
                    aug_rows = (act_g, act_c) if with_active else None
                    break
            else:
                say("     exact Hessian not positive on the constraints' null space: cost Hessian used")
            timings["hessian"] = timings.get("hessian", 0.0) + time.perf_counter() - th_
        timings["qp_build"] += time.perf_counter() - t - (timings.get("hessian", 0.0) - hess_before)
        # the smallest QP that can give the SCvx step: without ν once the linearisation was feasible,
        # without trust-region rows too when the last step stayed inside the region; a smaller
        # QP that fails (infeasible, or its step leaves the region) hands over to the next one
        eta_used = eta
        zbar_qp = np.concatenate([x.ravel(), u.ravel(), p])
        kinds = ["full"]
        if st.lean_qp and lean_next is not None:
            kinds = (["no_virtual", "full"] if lean_next == "no_virtual" or lean_failed
                     else ["lean", "no_virtual", "full"])
        for kind in kinds:
            cur = variant(kind)
            tb = time.perf_counter()
            cur.set_jacobians(ev["A"], ev["B"], ev["P"], ev.get("G"), ev.get("Cx"), ev.get("Cu"))
            cur.set_hessian(*hess_args)
            cur.aug_ineq = aug_rows
            fill_rhs(ev, target=cur)
            timings["qp_build"] += time.perf_counter() - tb
            qstatus, y, zdual, _qobj = run_qp(cur)
            solves += 1
            if qstatus in ("Solved", "AlmostSolved"):
                if cur.trust or _within(split(y, cur), scale, eta):
                    break
                qstatus = "LeftTrustRegion"
            elif kind == "lean":
                lean_failed = True  # numerically hard without the trust-region rows: not tried again
            say(f"     {kind} QP: {qstatus}, next")
            if solves >= st.max_iterations:
                break
        lean_used[cur is not qp] += 1
        if qstatus not in ("Solved", "AlmostSolved"):
            status, message = "solver_error", f"convex subproblem {it}: Clarabel status {qstatus}"
            break
        dx, du, dp, nu_ = split(y, cur)
        th_model = float(wv @ np.abs(nu_).ravel()) + float(np.sum(y[cur.o_sg:]))
        dz = np.concatenate([dx[:-1], du, np.broadcast_to(dp, (N, n_p))], axis=1)
        dq = -(float(np.sum(nlp.cost_hess_u * u * du)) + float(nlp.cost_lin_p @ dp)
               + 0.5 * float(np.einsum("ka,kab,kb->", dz, hess_used, dz)))  # predicted decrease of J's model
        th0, f0 = theta(ev), ev["cost"]
        prev_hint, bound_hint = bound_hint, _bound_duals(cur, zdual, z_hi - zbar_qp, zbar_qp - z_lo, eta_used * scale)
        settled = (prev_hint is not None and np.array_equal(prev_hint[0], bound_hint[0])
                   and np.array_equal(prev_hint[1], bound_hint[1]))
        if th_model <= 1e-9 * (1.0 + th0):
            duals = zdual[: N * nx].reshape(N, nx)
            ineq_duals = (zdual[cur.row_g:cur.row_g + (N + 1) * mg].reshape(N + 1, mg) if mg else None,
                          zdual[cur.row_c:cur.row_c + N * mc].reshape(N, mc) if mc else None)
        step = float(np.max(np.abs(np.concatenate([dx.ravel(), du.ravel(), dp]) / scale)))
        defect, viol = infeas(ev)
        # stationary and feasible: stop at z̄ (the verified iterate), not at z̄ + d
        stationary = abs(dq) <= st.predicted_tol * (1.0 + abs(f0)) or step <= st.step_tol
        if (stationary and defect <= st.defect_tol and viol <= st.constraint_tol and prox_w > prox_min
                and step > 1e3 * st.step_tol):
            # proximal continuation: a small predicted decrease with a real step means the proximal
            # term, not stationarity, holds the step back — weaken it (fixed points are unchanged)
            prox_w /= 100.0
            set_prox(prox_w)
            lean_next = None
            say(f"     proximal weight lowered to {prox_w:.1e}")
            continue
        if defect <= st.defect_tol and viol <= st.constraint_tol and stationary:
            history.append(IterationRecord(it, f0, th0, defect, eta, math.nan, True, time.perf_counter() - t))
            status, message = "optimal", (f"converged: predicted decrease {dq:.2e}, step {step:.2e}, "
                                          f"defect {defect:.2e}")
            say(f"{it:3d}  J {f0:.10g}  defect {defect:.2e}  radius {eta:.2e}  converged")
            break
        f_type = dq > 0 and dq >= st.f_type_kappa * th0 * th0

        def judge(ev_t: dict[str, Any], f_type: bool = f_type, th0: float = th0, f0: float = f0,
                  dq: float = dq, th_model: float = th_model,
                  filt: list[tuple[float, float]] = filt) -> tuple[bool, float, float]:
            """(accept?, ρ, ρ for the radius).

            Acceptance: the filter plus sufficient decrease — of J for cost steps (ρ = actual /
            predicted decrease of J), of θ for restoration steps. The radius follows ρ, except
            that a cost step which multiplies the infeasibility by more than ``theta_growth``
            (beyond ``theta_small``) counts as a poor model: the linearised dynamics were
            trusted too far.
            """
            th_t, f_t = theta(ev_t), ev_t["cost"]
            ok = acceptable(th_t, f_t, filt)
            if f_type:
                r = (f0 - f_t) / dq
                ok = ok and r >= st.rho1 and acceptable(th_t, f_t, [(th0, f0)])
                r_tr = r if th_t <= max(st.theta_growth * th0, st.theta_small) else 0.0
            else:
                r = r_tr = (th0 - th_t) / max(th0 - th_model, 1e-300)
                ok = ok and r >= st.rho1
            return ok, r, r_tr

        ev_new = evaluate(x + dx, u + du, p + dp)
        cand = (x + dx, u + du, p + dp)
        ok, rho, rho_tr = judge(ev_new)
        used_soc = False
        if not ok and st.second_order_correction and solves < st.max_iterations:
            # second-order correction: shift the linearised constraints by the error just measured
            lin_dyn = ev["defect"] + np.einsum("kij,kj->ki", ev["A"], dx[:-1]) + np.einsum(
                "kij,kj->ki", ev["B"], du) + (np.einsum("kij,j->ki", ev["P"], dp) if n_p else 0.0) - dx[1:]
            shift_dyn = ev["defect"] + (ev_new["defect"] - lin_dyn)
            shift_g = shift_c = None
            if "g" in ev:
                shift_g = ev_new["g"] - np.einsum("kij,kj->ki", ev["G"], dx)
            if "c" in ev:
                shift_c = ev_new["c"] - np.einsum("kij,kj->ki", ev["Cx"], dx[:-1]) - np.einsum(
                    "kij,kj->ki", ev["Cu"], du)
            fill_rhs(ev, -shift_dyn, shift_g, shift_c, target=cur)
            s_status, y2, _z2, _ = run_qp(cur)
            solves += 1
            if s_status in ("Solved", "AlmostSolved") and (cur.trust or _within(split(y2, cur), scale, eta)):
                dx2, du2, dp2, _ = split(y2, cur)
                ev2 = evaluate(x + dx2, u + du2, p + dp2)
                ok2, rho2, rho2_tr = judge(ev2)
                if ok2:
                    cand, ev_new, ok, rho, rho_tr, used_soc = (x + dx2, u + du2, p + dp2), ev2, ok2, rho2, rho2_tr, True
        polished = False
        if ok:
            if not f_type:
                filt = [(tj, fj) for tj, fj in filt if not (tj >= th0 and fj >= f0)] + [(th0, f0)]
            x, u, p = cand
            ev = ev_new
            # the polish needs the active set: wait until the QPs agree on the active bounds twice
            if (st.polish and duals is not None and th_model <= 1e-9 * (1.0 + th0) and settled
                    and infeas(ev)[0] <= polish_below):
                tp = time.perf_counter()
                good, xp, up, pp_, why, nsteps = _newton_polish(nlp, qp, x, u, p, duals, scale, st,
                                                                say if st.verbose else None, bound_hint,
                                                                active_rows(ev))
                timings["polish"] = timings.get("polish", 0.0) + time.perf_counter() - tp
                newton_steps += nsteps
                if good:
                    x, u, p = xp, up, pp_
                    ev = evaluate(x, u, p)
                    polished = True
                else:
                    polish_below = infeas(ev)[0] / 100.0
                    say(f"     polish declined: {why}")
            if rho_tr >= st.rho2:
                eta = min(eta * st.grow, st.trust_max)
            elif rho_tr < st.rho1:
                eta = max(min(eta, step) / st.shrink, st.trust_min)
        else:
            eta = max(min(eta, step) / st.shrink, st.trust_min)
        nu_zero = float(wv @ np.abs(nu_).ravel()) <= 1e-9 * (1.0 + th0)
        lean_next = None if not nu_zero else ("lean" if step < 0.999 * min(eta, eta_used) else "no_virtual")
        history.append(IterationRecord(it, ev["cost"], theta(ev), infeas(ev)[0], eta, rho, ok,
                                       time.perf_counter() - t))
        say(f"{it:3d}  J {ev['cost']:.10g}  defect {infeas(ev)[0]:.2e}  radius {eta:.2e}  rho {rho:+.3f}"
            f"  {'f' if f_type else 'h'}{'  soc' if used_soc else ''}{'' if ok else '  rejected'}"
            f"{'  polished' if polished else ''}{'  exact' if hess_used is not qp.cost_hess else ''}"
            f"{'' if cur is qp else '  ' + next(k for k, v in variants.items() if v is cur)}")
        if polished:
            defect, viol = infeas(ev)
            status, message = "optimal", (f"converged: Newton polish ({newton_steps} steps) on the active set after "
                                          f"{solves} convex solves; defect {defect:.2e}")
            break
        if eta <= st.trust_min and not ok:
            d_now = infeas(ev)[0]
            why = (" — the virtual controls do not vanish: no dynamically feasible trajectory was found "
                   "near this iterate (the constraints may admit none; this is not a proof)"
                   if d_now > st.defect_tol else "")
            status, message = "max_iterations", (f"stalled: trust region collapsed to {eta:.1e} at defect "
                                                 f"{d_now:.2e}{why}")
            break
    timings["total"] = time.perf_counter() - t_start
    timings["newton_steps"] = float(newton_steps)
    timings["steps_from_smaller_qp"] = float(lean_used[1])
    return SCPOutcome(status=status, message=message, x=x, u=u, p=p, cost=ev["cost"], iterations=solves,
                      history=history, timings=timings, penalty=lam)
