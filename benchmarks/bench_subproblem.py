"""Which route is faster for the SCP subproblem: CVXPY with Parameters (DPP) or sparse
matrices straight into Clarabel with value updates? Same QP, same solver, same data.

Run: python benchmarks/bench_subproblem.py [N] [QP tolerance]
"""

from __future__ import annotations

import sys
import time

import cvxpy as cp
import numpy as np

from scp_arm import preset
from scp_arm.methods.guesses import initial_guess
from scp_arm.problem.nlp import build_nlp
from scp_arm.scp import SCPSettings, evaluate
from scp_arm.scp.subqp import SubQP


def cvxpy_subproblem(n: int):
    """The SCP QP in CVXPY, DPP: per-interval Jacobians enter as Parameters multiplied elementwise."""
    dX, dU = cp.Variable((n + 1, 4)), cp.Variable((n, 2))
    vp, vm = cp.Variable((n, 4), nonneg=True), cp.Variable((n, 4), nonneg=True)
    A = [cp.Parameter((n, 4)) for _ in range(4)]  # A[j][k, i] = (A_k)[i, j]: column j of every A_k
    B = [cp.Parameter((n, 4)) for _ in range(2)]
    r = cp.Parameter((n, 4))
    ub_x, lb_x = cp.Parameter((n + 1, 4)), cp.Parameter((n + 1, 4))
    ub_u, lb_u = cp.Parameter((n, 2)), cp.Parameter((n, 2))
    g_u = cp.Parameter((n, 2))
    lam = cp.Parameter(nonneg=True)
    # (A_k dx_k)_i = Σ_j (A_k)[i, j] dx_k[j], vectorised over k with elementwise products
    adx = sum(cp.multiply(A[j], cp.reshape(dX[:-1, j], (n, 1), order="C") @ np.ones((1, 4))) for j in range(4))
    bdu = sum(cp.multiply(B[j], cp.reshape(dU[:, j], (n, 1), order="C") @ np.ones((1, 4))) for j in range(2))
    cons = [dX[1:] - adx - bdu - vp + vm == r, dX[0] == 0, dX[n] == 0,
            dX <= ub_x, dX >= lb_x, dU <= ub_u, dU >= lb_u]
    obj = (1.0 / n) * cp.sum_squares(dU) + cp.sum(cp.multiply(g_u, dU)) + lam * cp.sum(vp + vm)
    prob = cp.Problem(cp.Minimize(obj), cons)
    assert prob.is_dpp()
    return prob, dict(A=A, B=B, r=r, ub_x=ub_x, lb_x=lb_x, ub_u=ub_u, lb_u=lb_u, g_u=g_u, lam=lam)


def main(n: int = 100) -> None:
    problem = preset("torque", N=n).replace(flow_tol=None)  # one fixed grid
    nlp = build_nlp(problem)
    g = initial_guess(problem)
    x, u = g.x, g.u
    ev = evaluate(nlp, x, u, np.zeros(0))
    A, B, defect = ev.A, ev.B, ev.defect
    # direct route
    qp = SubQP(nlp, SCPSettings(qp_tol=float(sys.argv[2]) if len(sys.argv) > 2 else 1e-8))
    t0 = time.perf_counter()
    qp.set_jacobians(ev)
    qp.b[: n * 4] = defect.ravel()
    qp.b[qp.m_eq:qp.m_eq + 2 * qp.n_box] = 1.0
    qp.q[qp.o_u:qp.o_p] = (2.0 / n * u).ravel()
    qp.q[qp.o_vp:qp.o_sg] = 1e3
    qp.solve()
    first = time.perf_counter() - t0
    times = []
    for _ in range(10):
        t0 = time.perf_counter()
        qp.set_jacobians(ev)
        qp.solve()
        times.append(time.perf_counter() - t0)
    print(f"direct Clarabel, N={n}: first solve (setup + factorisation) {1e3 * first:.1f} ms, "
          f"update + re-solve median {1e3 * np.median(times):.1f} ms")
    # CVXPY DPP route
    t0 = time.perf_counter()
    prob, par = cvxpy_subproblem(n)
    build = time.perf_counter() - t0
    for j in range(4):
        par["A"][j].value = A[:, :, j]
    for j in range(2):
        par["B"][j].value = B[:, :, j]
    par["r"].value = defect
    par["ub_x"].value = np.ones((n + 1, 4))
    par["lb_x"].value = -np.ones((n + 1, 4))
    par["ub_u"].value = np.full((n, 2), 20.0)
    par["lb_u"].value = np.full((n, 2), -20.0)
    par["g_u"].value = 2.0 / n * u
    par["lam"].value = 1e3
    t0 = time.perf_counter()
    prob.solve(solver=cp.CLARABEL)
    compile_solve = time.perf_counter() - t0
    times = []
    for _ in range(10):
        t0 = time.perf_counter()
        par["r"].value = defect * 1.0001
        prob.solve(solver=cp.CLARABEL)
        times.append(time.perf_counter() - t0)
    print(f"CVXPY DPP + Clarabel, N={n}: build {1e3 * build:.1f} ms, first solve (compile) "
          f"{1e3 * compile_solve:.1f} ms, re-solve median {1e3 * np.median(times):.1f} ms "
          f"(solver alone {1e3 * prob.solver_stats.solve_time:.1f} ms)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100)
