"""The convex subproblem of one SCP iteration, with a sparsity pattern fixed for the whole run.

Variables y = [dx (N+1)·nx | du N·nu | dp np | ν⁺ N·nx | ν⁻ N·nx | s_g (N+1)·m | s_c N·q]:

    min  ½ dᵀ H d + ∇Jᵀ d + λ (wᵀ(ν⁺ + ν⁻) + Σ s)     (d = (dx, du, dp))
    s.t. dx_{k+1} − A_k dx_k − B_k du_k − P_k dp − ν⁺ + ν⁻ = defect_k     (dynamics)
         dx_0, dx_N fixed where the boundary conditions are given
         lb ≤ d ≤ ub  (the NLP's bounds ∩ the trust region η·scale)
         G_k dx_k − s_g ≤ −g_k,   C_x dx_k + C_u du_k − s_c ≤ −c_k,   ν±, s ≥ 0

Three variants of one subproblem share the rows and multipliers: the SCvx QP
(``virtual``, ``trust``), the QP without ν and without the slacks s (``virtual=False``: every
inequality row exact) and that QP without the trust-region rows too (``trust=False``: rows
only for finite bounds). Where a smaller variant is feasible and its solution lies inside the
trust region it is the SCvx QP's solution too (ν = 0, s = 0 there).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from .active_set import ActiveSetBackend, StageLayout
from .backend import QPBackend, QPSolution, banded_ipm_applies, make_backend
from .hessians import reduced_hessian_positive
from .program import NLP, Evaluation
from .settings import SCPSettings
from .sparsity import Ints, Pattern, Triplets
from .step import Shift, Step, Weights
from .types import Array

__all__ = ["SubQP"]




@dataclass(frozen=True, eq=False)
class _Structure:
    """What a QP variant's construction computes apart from values: its attributes (index
    arrays, slots, layout; shared read-only), the constant entries of A, the cost's Hessian
    blocks, and its patterns A, P and H with zero values (each QP gets clones)."""

    attributes: dict[str, object]
    vals: Array
    cost_hess: Array
    patterns: tuple[Pattern, Pattern, Pattern]


class SubQP:
    """One variant of the subproblem, in the backend's form (see the module docstring)."""

    #: the structure of recently built QPs (everything but the values), per process: every SCP run
    #: of a search, and every re-solve of one structure, builds its variants from it
    _structures: ClassVar[OrderedDict[tuple[object, ...], _Structure]] = OrderedDict()
    _STRUCTURES_KEPT: ClassVar[int] = 16
    #: the attributes that carry values (each QP its own), not structure
    _VALUES: ClassVar[frozenset[str]] = frozenset({
        "nlp", "vals", "_A", "A", "_P", "P", "_H", "q", "b", "prox", "aug_rho", "aug_ineq", "cost_hess",
        "backend", "_band"})

    def __init__(self, nlp: NLP, settings: SCPSettings, virtual: bool = True, trust: bool = True,
                 backend: QPBackend | None = None) -> None:
        resolved = settings.for_problem(nlp.flat_cost, nlp.linear_dynamics)
        key = self._structure_key(nlp, resolved, virtual, trust)
        hit = SubQP._structures.get(key) if backend is None else None
        if hit is not None:
            SubQP._structures.move_to_end(key)
            self._from_structure(nlp, hit)
        else:
            self._build(nlp, virtual, trust, resolved)
            if backend is None:
                SubQP._structures[key] = _Structure(
                    {k: v for k, v in self.__dict__.items() if k not in SubQP._VALUES}, self.vals.copy(),
                    self.cost_hess.copy(), (self._A.clone(), self._P.clone(), self._H.clone()))
                while len(SubQP._structures) > SubQP._STRUCTURES_KEPT:
                    SubQP._structures.popitem(last=False)
        self.q = np.zeros(self.n)
        self.b = np.zeros(self.m)
        self.aug_rho = 0.0
        self.aug_ineq: tuple[Array, Array] | None = None  # active inequality rows augmented in P
        self.set_hessian(self.cost_hess)
        rows = nlp.n_state_ineq + nlp.n_stage_ineq > 0
        interior = make_backend(self.m_eq, self.m, self.n, settings.qp_tol, bool(resolved.qp_refinement),
                                settings.qp_backend, flat_cost=nlp.flat_cost, virtual=virtual, general_rows=rows)
        if backend is None and not virtual and not trust and nlp.n_p == 0:
            # a round is one banded solve, worth more against an interior-point solve as N grows
            # (measured: N = 50 a round 0.5 ms, Clarabel 2.4 ms; N = 800 8 ms against 70–140 ms)
            assert self._stage_layout is not None
            backend = ActiveSetBackend(self._stage_layout, interior, settings.qp_tol, min(20, 6 + nlp.N // 50))
        if backend is None and trust and banded_ipm_applies(settings.qp_backend, self.n, virtual, nlp.n_p > 0, rows):
            from .banded_ipm import BandedIPMBackend

            assert self._stage_layout is not None
            backend = BandedIPMBackend(self._stage_layout, interior, settings.qp_tol)
        self.backend = backend or interior

    @staticmethod
    def _structure_key(nlp: NLP, resolved: SCPSettings, virtual: bool, trust: bool) -> tuple[object, ...]:
        """Everything the structure depends on: sizes, Jacobian masks, which boundary values and
        bounds are finite, the cost's curvature, the Hessian kind, the variant."""
        masks = tuple((k, v.shape, v.tobytes()) for k, v in sorted(nlp.jacobian_masks().items()))
        return (nlp.N, nlp.nx, nlp.nu, nlp.n_p, nlp.n_state_ineq, nlp.n_stage_ineq, masks,
                np.isfinite(nlp.x0).tobytes(), np.isfinite(nlp.xN).tobytes(), np.isfinite(nlp.z_hi).tobytes(),
                np.isfinite(nlp.z_lo).tobytes(), np.asarray(nlp.cost_hess_u, dtype=float).tobytes(),
                resolved.hessian, virtual, trust)

    def _from_structure(self, nlp: NLP, st: _Structure) -> None:
        """This QP from a cached structure: shared (read-only) index arrays, its own values."""
        self.__dict__.update(st.attributes)
        self.nlp = nlp
        self.vals = st.vals.copy()
        self.cost_hess = st.cost_hess.copy()
        self._A, self._P, self._H = (pat.clone() for pat in st.patterns)
        self.A, self.P = self._A.matrix, self._P.matrix
        self.prox = np.zeros(self.n_box)

    def _build(self, nlp: NLP, virtual: bool, trust: bool, resolved: SCPSettings) -> None:
        self.nlp, self.virtual, self.trust = nlp, virtual, trust
        self.mask = nlp.jacobian_masks()
        self._layout()
        trip = Triplets()
        self.m_eq = self._equality_rows(trip)
        self.m = self._inequality_rows(trip, self.m_eq)
        self._slots = trip.slots
        self._A = Pattern(np.concatenate(trip.rows), np.concatenate(trip.cols), (self.m, self.n))
        self.A = self._A.matrix
        self.vals = trip.values()
        # the cost Hessian alone (no exact curvature, no augmentation) is diagonal: so is P then
        self.diagonal_p = resolved.hessian != "exact"
        self._hessian_pattern()
        self._stage_layout = self.stage_layout() if not virtual and nlp.n_p == 0 else None

    # ------------------------------------------------------------------ structure
    def _layout(self) -> None:
        nlp = self.nlp
        N, nx = nlp.N, nlp.nx
        # ν and the inequality rows' slacks are in the SCvx QP only: the variants without them are
        # tried when the last linearisation was feasible, and keep every row exactly (a variant
        # that is then infeasible hands over to the next one). Measured on ee-pose, both IK
        # branches, N = 50…400: 20–29 % fewer interior-point iterations than with the slacks
        soft = 1 if self.virtual else 0
        sizes = [(N + 1) * nx, N * nlp.nu, nlp.n_p, soft * N * nx, soft * N * nx,
                 soft * (N + 1) * nlp.n_state_ineq, soft * N * nlp.n_stage_ineq]
        offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.o_x, self.o_u, self.o_p, self.o_vp, self.o_vm, self.o_sg, self.o_sc, self.n = (int(o) for o in offs)
        self.n_box = self.o_vp  # dx, du, dp carry the trust-region box
        self.bc0 = np.flatnonzero(np.isfinite(nlp.x0))
        self.bcN = np.flatnonzero(np.isfinite(nlp.xN))

    def stage_layout(self) -> StageLayout:
        """The KKT unknowns in stage order: x_k, u_k, stage k's inequality multipliers, λ_k
        (a variant without ν and without parameters: its KKT matrix is then banded)."""
        nlp = self.nlp
        N, nx, nu, mg, mc = nlp.N, nlp.nx, nlp.nu, nlp.n_state_ineq, nlp.n_stage_ineq
        if self.virtual or nlp.n_p:
            raise ValueError("the banded layout is for QPs without virtual controls and parameters")
        s = 2 * nx + nu + mg + mc
        # (node, component) of every variable; a run is one component at consecutive nodes
        kx, i = np.divmod(np.arange((N + 1) * nx), nx)
        ku, j = np.divmod(np.arange(N * nu), nu)
        var_pos = np.empty(self.n, dtype=np.int64)
        var_pos[self.o_x:self.o_u] = kx * s + i
        var_pos[self.o_u:self.o_p] = ku * s + nx + j
        row_pos = np.full(self.m, -1, dtype=np.int64)
        row_pos[:N * nx] = kx[:N * nx] * s + nx + nu + mg + mc + i[:N * nx]  # λ_k after stage k's rows
        if mg:
            k, a = np.divmod(np.arange((N + 1) * mg), mg)
            row_pos[self.row_g:self.row_g + (N + 1) * mg] = k * s + nx + np.where(k < N, nu, 0) + a  # no u_N
        if mc:
            k, a = np.divmod(np.arange(N * mc), mc)
            row_pos[self.row_c:self.row_c + N * mc] = k * s + nx + nu + mg + a
        n_bc = self.bc0.size + self.bcN.size
        nh, nl = self.box_hi.size, self.box_lo.size
        gen = np.arange(self.row_g, self.m)
        var_comp, var_node = np.concatenate([i, nx + j]), np.concatenate([kx, ku])
        kg, ag = np.divmod(np.arange((N + 1) * mg), mg)  # and of every inequality row
        kc, ac = np.divmod(np.arange(N * mc), mc)
        gen_comp, gen_node = np.concatenate([ag, mg + ac]), np.concatenate([kg, kc])
        return StageLayout(
            n=self.n, m=self.m, n_kkt=N * s + nx + mg, var_pos=var_pos, row_pos=row_pos,
            bc_rows=N * nx + np.arange(n_bc),
            bc_vars=np.concatenate([self.o_x + self.bc0, self.o_x + N * nx + self.bcN]),
            hi_rows=self.m_eq + np.arange(nh), hi_vars=self.box_hi,
            lo_rows=self.m_eq + nh + np.arange(nl), lo_vars=self.box_lo,
            dyn_rows=np.arange(N * nx), gen_rows=gen,
            var_run=np.lexsort((var_node, var_comp)), var_node=var_node,
            gen_run=np.lexsort((gen_node, gen_comp)), gen_node=gen_node)

    def _x_cols(self, k: Ints) -> Ints:
        """Columns of dx_k, ``k.shape + (nx,)``."""
        return self.o_x + k[..., None] * self.nlp.nx + np.arange(self.nlp.nx)

    def _u_cols(self, k: Ints) -> Ints:
        return self.o_u + k[..., None] * self.nlp.nu + np.arange(self.nlp.nu)

    def _equality_rows(self, trip: Triplets) -> int:
        """Dynamics rows (k·nx + i) and boundary-condition rows; returns the row count."""
        N, nx, n_p = self.nlp.N, self.nlp.nx, self.nlp.n_p
        k = np.arange(N)
        rdyn = k[:, None] * nx + np.arange(nx)  # (N, nx)
        trip.add("dyn_next", rdyn, self._x_cols(k + 1), 1.0)
        mask = self.mask
        trip.add("dyn_A", rdyn[:, :, None], self._x_cols(k)[:, None, :], mask=mask["A"])
        trip.add("dyn_B", rdyn[:, :, None], self._u_cols(k)[:, None, :], mask=mask["B"])
        if n_p:
            trip.add("dyn_P", rdyn[:, :, None], self.o_p + np.arange(n_p)[None, None, :], mask=mask["P"])
        if self.virtual:
            trip.add("dyn_vp", rdyn, self.o_vp + rdyn, -1.0)
            trip.add("dyn_vm", rdyn, self.o_vm + rdyn, 1.0)
        row = N * nx
        trip.add("bc0", row + np.arange(self.bc0.size), self.o_x + self.bc0, 1.0)
        row += self.bc0.size
        trip.add("bcN", row + np.arange(self.bcN.size), self.o_x + N * nx + self.bcN, 1.0)
        return row + self.bcN.size

    def _inequality_rows(self, trip: Triplets, row: int) -> int:
        """Box rows d ≤ ub, −d ≤ −lb; ν±, s ≥ 0; linearised inequalities. Returns the row count."""
        nlp = self.nlp
        N, mg, mc = nlp.N, nlp.n_state_ineq, nlp.n_stage_ineq
        all_box = np.arange(self.n_box)
        self.box_hi = all_box if self.trust else np.flatnonzero(np.isfinite(nlp.z_hi))
        self.box_lo = all_box if self.trust else np.flatnonzero(np.isfinite(nlp.z_lo))
        for name, idx, sign in (("box_hi", self.box_hi, 1.0), ("box_lo", self.box_lo, -1.0)):
            trip.add(name, row + np.arange(idx.size), idx, sign)
            row += idx.size
        nv = self.n - self.o_vp
        trip.add("nonneg", row + np.arange(nv), self.o_vp + np.arange(nv), -1.0)
        row += nv
        self.row_g = self.row_c = row
        if mg:
            kk = np.arange(N + 1)
            rg = row + kk[:, None] * mg + np.arange(mg)  # (N+1, mg)
            trip.add("g_x", rg[:, :, None], self._x_cols(kk)[:, None, :], mask=self.mask["G"])
            if self.virtual:
                trip.add("g_s", rg, self.o_sg + (rg - row), -1.0)
            row += (N + 1) * mg
        self.row_c = row
        if mc:
            k = np.arange(N)
            rc = row + k[:, None] * mc + np.arange(mc)
            trip.add("c_x", rc[:, :, None], self._x_cols(k)[:, None, :], mask=self.mask["Cx"])
            trip.add("c_u", rc[:, :, None], self._u_cols(k)[:, None, :], mask=self.mask["Cu"])
            if self.virtual:
                trip.add("c_s", rc, self.o_sc + (rc - row), -1.0)
            row += N * mc
        return row

    def _hessian_pattern(self) -> None:
        """P is the union of fixed patterns (upper triangle), values summed: (1) one
        (nx+nu+np)-square block per interval over (dx_k, du_k, dp), the Hessian; (2) one block
        over (dx_k, du_k, dx_{k+1}, dp), the augmentation ρC_kᵀC_k; (3) the boundary-condition
        variables' diagonal, ρEᵀE; (4) a diagonal on (dx, du, dp) (proximal term, active bounds).
        With the cost Hessian only (``diagonal_p``) P is diagonal: (1) shrinks to the blocks'
        diagonals, (2) and (3) are absent."""
        nlp = self.nlp
        N, nx, nu, n_p = nlp.N, nlp.nx, nlp.nu, nlp.n_p
        k = np.arange(N)
        par = np.broadcast_to(self.o_p + np.arange(n_p), (N, n_p))
        blk = np.concatenate([self._x_cols(k), self._u_cols(k), par], axis=1)  # (N, nz)
        ablk = np.concatenate([self._x_cols(k), self._u_cols(k), self._x_cols(k + 1), par], axis=1)
        nz, na = nx + nu + n_p, 2 * nx + nu + n_p
        self._tri = np.triu_indices(nz)
        aa, ab = (m.ravel() for m in np.meshgrid(np.arange(na), np.arange(na), indexing="ij"))
        keep = ablk[0, aa] <= ablk[0, ab]  # same relative order at every k
        self._aug = (aa[keep], ab[keep])
        self._n_aug = N * self._aug[0].size
        self._bc_idx = np.concatenate([self.o_x + self.bc0, self.o_x + N * nx + self.bcN])
        diag = np.arange(self.n_box)
        if self.diagonal_p:  # (1') the blocks' diagonals and (4)
            prow = pcol = np.concatenate([blk.ravel(), diag])
        else:
            prow = np.concatenate([blk[:, self._tri[0]].ravel(), ablk[:, self._aug[0]].ravel(), self._bc_idx, diag])
            pcol = np.concatenate([blk[:, self._tri[1]].ravel(), ablk[:, self._aug[1]].ravel(), self._bc_idx, diag])
        self._P = Pattern(prow, pcol, (self.n, self.n))
        self.P = self._P.matrix
        self.prox = np.zeros(self.n_box)
        fa, fb = (m.ravel() for m in np.meshgrid(np.arange(nz), np.arange(nz), indexing="ij"))
        self._full = (fa, fb)
        self._H = Pattern(blk[:, fa].ravel(), blk[:, fb].ravel(), (self.n_box, self.n_box))
        self.cost_hess = np.zeros((N, nz, nz))
        self.cost_hess[:, nx + np.arange(nu), nx + np.arange(nu)] = nlp.cost_hess_u

    # ------------------------------------------------------------------- values
    def set_jacobians(self, ev: Evaluation) -> None:
        """The linearisation's Jacobians into A."""
        s, m = self._slots, self.mask
        self.vals[s["dyn_A"]] = -ev.A[:, m["A"]].ravel()
        self.vals[s["dyn_B"]] = -ev.B[:, m["B"]].ravel()
        if self.nlp.n_p:
            self.vals[s["dyn_P"]] = -ev.P[:, m["P"]].ravel()
        if ev.G is not None:
            self.vals[s["g_x"]] = ev.G[:, m["G"]].ravel()
        if ev.Cx is not None and ev.Cu is not None:
            self.vals[s["c_x"]] = ev.Cx[:, m["Cx"]].ravel()
            self.vals[s["c_u"]] = ev.Cu[:, m["Cu"]].ravel()
        self._A.fill(self.vals)

    def set_hessian(self, hess: Array, ev: Evaluation | None = None, rho: float = 0.0,
                    active: Array | None = None) -> None:
        """P from per-interval Hessian blocks ``(N, nz, nz)``, plus ρ(CᵀC + EᵀE) when ρ > 0.

        C_k = [−A_k, −B_k, I, −P_k] is the dynamics Jacobian of interval k (from ``ev``) and E
        selects the boundary-condition variables and, with ``active`` (a 0/1 mask over (dx, du,
        dp)), the variables on a bound. On the linearised constraints the term ½ρ‖Cd − r‖² +
        ½ρ‖Ed − e‖² vanishes, so no feasible step's model changes, while P becomes positive
        definite (Finsler) when the Lagrangian is positive on their null space.
        """
        self.aug_rho = rho
        if self.diagonal_p:
            if rho > 0.0 or np.any(hess[:, ~np.eye(hess.shape[1], dtype=bool)]):
                raise ValueError("this QP was built for a diagonal Hessian (SCPSettings.hessian 'cost')")
            self._P.fill(np.concatenate([np.diagonal(hess, axis1=1, axis2=2).ravel(), self.prox]))
            return
        if rho > 0.0 and ev is not None:
            nx = ev.A.shape[1]
            parts = [-ev.A, -ev.B, np.broadcast_to(np.eye(nx), ev.A.shape)]
            if ev.P.shape[2]:
                parts.append(-ev.P)
            ck = np.concatenate(parts, axis=2)  # (N, nx, 2nx+nu+np)
            vals_aug = (rho * np.einsum("kia,kib->kab", ck, ck))[:, self._aug[0], self._aug[1]].ravel()
        else:
            vals_aug = np.zeros(self._n_aug)
        diag = self.prox if active is None else self.prox + rho * active
        ta, tb = self._tri
        self._P.fill(np.concatenate([hess[:, ta, tb].ravel(), vals_aug, np.full(self._bc_idx.size, rho), diag]))

    def set_curvature(self, hess: Array) -> None:
        """P from per-interval Hessian blocks ``(N, nz, nz)`` alone: no augmentation, no proximal
        diagonal (the polish's exact Lagrangian Hessian, which may be indefinite)."""
        if self.diagonal_p:
            raise ValueError("this QP was built for a diagonal Hessian (SCPSettings.hessian 'cost')")
        self.aug_rho = 0.0
        ta, tb = self._tri
        self._P.fill(np.concatenate([hess[:, ta, tb].ravel(), np.zeros(self._n_aug + self._bc_idx.size + self.n_box)]))

    def fill_rhs(self, ev: Evaluation, x: Array, u: Array, p: Array, eta: float, w: Weights,
                 shift: Shift | None = None) -> None:
        """b and q for the linearisation ``ev`` at z̄ = (x, u, p) and trust radius ``eta``."""
        nlp, N = self.nlp, self.nlp.N
        self.b[: N * nlp.nx] = (ev.defect if shift is None else shift.dyn).ravel()
        i = N * nlp.nx
        self.b[i:i + self.bc0.size] = nlp.x0[self.bc0] - x[0, self.bc0]
        i += self.bc0.size
        self.b[i:i + self.bcN.size] = nlp.xN[self.bcN] - x[N, self.bcN]
        i += self.bcN.size
        zbar = np.concatenate([x.ravel(), u.ravel(), p])
        ub, lb = nlp.z_hi - zbar, nlp.z_lo - zbar
        if self.trust:
            ub, lb = np.minimum(ub, eta * w.scale), np.maximum(lb, -eta * w.scale)
        nh, nl = self.box_hi.size, self.box_lo.size
        self.b[i:i + nh] = ub[self.box_hi]
        self.b[i + nh:i + nh + nl] = -lb[self.box_lo]
        self.b[i + nh + nl:i + nh + nl + self.n - self.o_vp] = 0.0
        g = ev.g if shift is None else shift.g
        if g is not None:
            self.b[self.row_g:self.row_g + g.size] = -g.ravel()
        c = ev.c if shift is None else shift.c
        if c is not None:
            self.b[self.row_c:self.row_c + c.size] = -c.ravel()
        self._fill_q(u, w)

    def _fill_q(self, u: Array, w: Weights) -> None:
        nlp = self.nlp
        self.q[:] = 0.0
        self.q[:self.o_vp] = nlp.cost_gradient(u)
        if self.virtual:
            self.q[self.o_vp:self.o_vm] = w.penalty * w.nu_weight
            self.q[self.o_vm:self.o_sg] = w.penalty * w.nu_weight
        self.q[self.o_sg:] = w.penalty
        if self.aug_rho > 0.0:  # the linear part of ½ρ‖C d − r‖² + ½ρ‖E d − e‖² (+ active inequalities)
            nb = self.n_box
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging iterate's QP fails, not warns
                self.q[:nb] -= self.aug_rho * (self.A[: self.m_eq, :nb].T @ self.b[: self.m_eq])
                idx = self._augmented_rows()
                if idx.size:
                    self.q[:nb] -= self.aug_rho * (self.A[idx, :nb].T @ self.b[idx])

    def _augmented_rows(self) -> Ints:
        if self.aug_ineq is None:
            return np.zeros(0, dtype=np.int64)
        act_g, act_c = self.aug_ineq
        rows = [np.zeros(0, dtype=np.int64)]
        if act_g.size:
            rows.append(self.row_g + np.flatnonzero(act_g[: self.nlp.N].ravel()))
        if act_c.size:
            rows.append(self.row_c + np.flatnonzero(act_c.ravel()))
        return np.concatenate(rows)

    # ------------------------------------------------------------------- queries
    def solve(self) -> QPSolution:
        """Solve with the current values."""
        return self.backend.solve(self.P, self.q, self.A, self.b)

    def split(self, y: Array) -> Step:
        nlp = self.nlp
        N, nx = nlp.N, nlp.nx
        nu = ((y[self.o_vp:self.o_vm] - y[self.o_vm:self.o_sg]).reshape(N, nx) if self.virtual
              else np.zeros((N, nx)))
        return Step(y[self.o_x:self.o_u].reshape(N + 1, nx), y[self.o_u:self.o_p].reshape(N, nlp.nu),
                    y[self.o_p:self.o_vp], nu, float(np.sum(y[self.o_sg:])))

    def _band_map(self) -> tuple[Ints, Ints, Ints, int]:
        """Where P's stored entries on (dx, du) go in LAPACK's upper banded storage when the
        variables are taken stage by stage (x_0, u_0, x_1, …, x_N): (entries, band rows,
        columns, bandwidth). The stage order makes the block-tridiagonal P banded."""
        nlp, nb = self.nlp, self.n_box
        nx, nu, N = nlp.nx, nlp.nu, nlp.N
        perm = np.empty(nb, dtype=np.int64)
        k, i = np.divmod(np.arange((N + 1) * nx), nx)
        perm[self.o_x:self.o_u] = k * (nx + nu) + i
        k, j = np.divmod(np.arange(N * nu), nu)
        perm[self.o_u:self.o_p] = k * (nx + nu) + nx + j
        cols = np.repeat(np.arange(self.n), np.diff(self.P.indptr))
        sel = np.flatnonzero((self.P.indices < nb) & (cols < nb))
        r, c = perm[self.P.indices[sel]], perm[cols[sel]]
        r, c = np.minimum(r, c), np.maximum(r, c)
        bw = int(np.max(c - r, initial=0))
        return sel, bw + r - c, c, bw

    def box_hessian_positive(self) -> bool:
        """Is P, restricted to (dx, du, dp), positive definite? (ν and slacks carry no curvature.)

        Without parameters: a banded Cholesky factorisation in stage order (O(N), no sparse
        matrix is built); with them: the inertia of a sparse LDLᵀ-type factorisation."""
        nb = self.n_box
        if self.nlp.n_p == 0:
            if not hasattr(self, "_band"):
                self._band = self._band_map()
            sel, br, bc, bw = self._band
            vals = self.P.data[sel]
            if not np.all(np.isfinite(vals)):
                return False
            ab = np.zeros((bw + 1, nb))
            np.add.at(ab, (br, bc), vals)
            try:
                scipy.linalg.cholesky_banded(ab, lower=False, check_finite=False)
            except np.linalg.LinAlgError:
                return False
            return True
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

    def bound_duals(self, z: Array, zbar: Array, radius: Array) -> tuple[Array, Array]:
        """Masks over (dx, du, dp) of the bounds whose rows carry a positive multiplier in the QP
        just solved — where the row is the NLP's bound, not the trust region (room ≤ radius)."""
        nb, nh = self.n_box, self.box_hi.size
        zh, zl = z[self.m_eq:self.m_eq + nh], z[self.m_eq + nh:self.m_eq + nh + self.box_lo.size]
        tol = 1e-8 * (1.0 + float(np.max(np.abs(z[: self.m_eq]), initial=0.0)))
        room_hi, room_lo = self.nlp.z_hi - zbar, zbar - self.nlp.z_lo
        hi, lo = np.zeros(nb, dtype=bool), np.zeros(nb, dtype=bool)
        hi[self.box_hi] = (zh > tol) & (room_hi[self.box_hi] <= radius[self.box_hi])
        lo[self.box_lo] = (zl > tol) & (room_lo[self.box_lo] <= radius[self.box_lo])
        return hi, lo
