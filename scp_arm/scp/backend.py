"""The QP backend behind the SCP subproblem: one small interface, Clarabel as its implementation.

A backend solves min ½yᵀPy + qᵀy s.t. Ay + s = b, s ∈ {0}^m_eq × R+^(m − m_eq), with P (upper
triangle) and A as CSC matrices whose sparsity never changes between calls: the first call sets
the solver up, later calls only overwrite values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import clarabel
import numpy as np
import scipy.sparse as sp

from ..model import Array

__all__ = ["ClarabelBackend", "QPBackend", "QPSolution"]


@dataclass(frozen=True)
class QPSolution:
    """status (the backend's word), primal y, dual z (one per row of A), objective."""

    status: str
    y: Array
    z: Array
    objective: float

    @property
    def solved(self) -> bool:
        return self.status in ("Solved", "AlmostSolved")


class QPBackend(Protocol):
    def solve(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution:
        """Solve with the current values (same sparsity as every earlier call)."""
        ...


class ClarabelBackend:
    """Clarabel's interior point, set up once and updated in place."""

    def __init__(self, m_eq: int, m: int, tol: float, refinement: bool) -> None:
        self.cones = [clarabel.ZeroConeT(m_eq), clarabel.NonnegativeConeT(m - m_eq)]
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        st.input_sparse_dropzeros = False
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
        st.tol_ktratio = 1e-8
        st.max_iter = 200
        st.max_threads = 1  # one thread per solve: the search runs starts on all cores instead
        # iterative refinement doubles the time of these QPs and is needed only for the nearly
        # degenerate ones of flat costs with a proximal term (free final time on (h, x, u))
        st.iterative_refinement_enable = refinement
        self.settings = st
        self.solver: Any = None

    def solve(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, b: Array) -> QPSolution:
        if self.solver is None:
            self.solver = clarabel.DefaultSolver(P, q, A, b, self.cones, self.settings)
        else:
            self.solver.update(P=P.data, q=q, A=A.data, b=b)
        sol = self.solver.solve()
        return QPSolution(str(sol.status), np.asarray(sol.x), np.asarray(sol.z), float(sol.obj_val))
