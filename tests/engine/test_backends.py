"""The interior-point QP backends behind the SCP subproblem: PIQP against Clarabel (the reference)
on the engine's own QPs, the QP's KKT conditions at PIQP's answer, the hand-over, the choice by size."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import qp_kkt

from scp_arm import Constraints, InvalidParameterError, PoseBC, SCPSettings, Status, preset, solve
from scp_arm.scp import backend as be
from scp_arm.scp.backend import ClarabelBackend, PiqpBackend, make_backend

pytest.importorskip("piqp")

PROBLEMS = {
    "torque": preset("torque", N=40).replace(flow_tol=None),  # bounds only: trust box, θ2 limits
    "ground": preset("ee-pose", N=30, goal=PoseBC(0.4, 0.4, None, label="posef")),  # general rows (ground)
    "stage rows": preset("torque", N=30, constraints=Constraints(amax=(8.0, 8.0), ground=True)).replace(flow_tol=None),
}


def _captured(problem, monkeypatch):
    """Every QP PIQP is given in one local solve with PIQP named (every variant, general rows too)."""
    seen = []
    orig = PiqpBackend.solve

    def recording(self, P, q, A, b):
        out = orig(self, P, q, A, b)
        seen.append((self.m_eq, self.m, self.tol, P.copy(), q.copy(), A.copy(), b.copy(), out, self.fallbacks))
        return out

    monkeypatch.setattr(PiqpBackend, "solve", recording)
    r = solve(problem, starts=1, jobs=1, verify_continuous=False, scp_settings=SCPSettings(qp_backend="piqp"))
    monkeypatch.undo()
    return r, seen


@pytest.mark.parametrize("name", PROBLEMS)
def test_piqp_answers_the_engines_qps_as_clarabel_does(name, monkeypatch):
    r, seen = _captured(PROBLEMS[name], monkeypatch)
    assert r.status is Status.OPTIMAL
    assert seen, "no QP went to PIQP"
    compared = 0
    for m_eq, m, tol, P, q, A, b, out, fallbacks in seen:
        ref = ClarabelBackend(m_eq, m, tol, False).solve(P, q, A, b)
        if out.status == "PrimalInfeasible":  # a variant without ν whose linearisation is infeasible
            assert not ref.solved
            continue
        assert out.solved and ref.solved
        if fallbacks:
            continue  # handed over: Clarabel's own answer
        assert out.status == "Solved"
        scale = 1.0 + abs(ref.objective)
        assert abs(out.objective - ref.objective) <= 1e-8 * scale
        # the multipliers mapped back to A's rows: the QP's KKT conditions at PIQP's point
        zs = 1.0 + np.max(np.abs(out.z))
        bs = 1.0 + np.max(np.abs(b))
        stat, eq, ineq, sign, comp = qp_kkt(P, q, A, b, m_eq, out.y, out.z)
        assert stat <= 1e-7 * zs and eq <= 1e-8 * bs and ineq <= 1e-8 * bs
        assert sign == 0.0 and comp <= 1e-7 * zs * bs
        compared += 1
    assert compared >= 2


def _tiny(rows, rhs, m_eq, p=2.0, c=-4.0):
    """min ½p y² + c y subject to the given rows (one variable)."""
    P = sp.csc_matrix(np.array([[p]]))
    A = sp.csc_matrix(np.array(rows, dtype=float).reshape(-1, 1))
    return P, np.array([c]), A, np.array(rhs, dtype=float), m_eq


def test_a_bound_set_by_two_rows_gives_its_multiplier_to_one():
    # min (y − 2)² − 4: y ≤ 1 twice (as y ≤ 1 and 2y ≤ 2) and y ≤ 3: y = 1, stationarity
    # 2(y − 2) + z1 + 2 z2 + z3 = 0 holds with the multiplier on one of the tied rows only
    P, q, A, b, m_eq = _tiny([1.0, 2.0, 1.0, -1.0], [1.0, 2.0, 3.0, 5.0], 0)
    out = PiqpBackend(m_eq, 4, 1e-10, ClarabelBackend(m_eq, 4, 1e-10, False)).solve(P, q, A, b)
    assert out.status == "Solved" and out.y[0] == pytest.approx(1.0, abs=1e-9)
    assert np.count_nonzero(out.z[:2]) == 1 and out.z[2] == 0.0  # one tied row holds it, y ≤ 3 none
    assert 0.0 <= out.z[3] <= 1e-8  # the far lower bound y ≥ −5: an interior point's residue
    assert float(2 * (out.y[0] - 2.0) + (A.T @ out.z)[0]) == pytest.approx(0.0, abs=1e-8)


def test_an_infeasible_qp_is_a_status_and_a_failed_solve_goes_to_clarabel(monkeypatch):
    P, q, A, b, m_eq = _tiny([1.0, 1.0], [1.0, 0.0], 1)  # y = 1 and y ≤ 0
    bk = PiqpBackend(m_eq, 2, 1e-10, ClarabelBackend(m_eq, 2, 1e-10, False))
    out = bk.solve(P, q, A, b)
    assert out.status == "PrimalInfeasible" and not out.solved and bk.fallbacks == 0
    # a solve that does not converge within PIQP's iterations is Clarabel's
    monkeypatch.setattr(be, "PIQP_MAX_ITER", 1)
    P, q, A, b, m_eq = _tiny([1.0, -1.0], [0.5, 3.0], 0)
    bk = PiqpBackend(m_eq, 2, 1e-10, ClarabelBackend(m_eq, 2, 1e-10, False))
    out = bk.solve(P, q, A, b)
    assert bk.fallbacks == 1 and out.status == "Solved" and out.y[0] == pytest.approx(0.5, abs=1e-8)
    # a bound row whose entry is zero in this QP cannot be a bound: Clarabel
    monkeypatch.setattr(be, "PIQP_MAX_ITER", 40)
    bk = PiqpBackend(0, 2, 1e-10, ClarabelBackend(0, 2, 1e-10, False))
    A0 = sp.csc_matrix((np.array([0.0, -1.0]), np.array([0, 1]), np.array([0, 2])), shape=(2, 1))
    out = bk.solve(P, q, A0, np.array([0.5, 3.0]))
    assert bk.fallbacks == 1 and out.y[0] == pytest.approx(2.0, abs=1e-7)


def test_a_run_does_not_depend_on_what_ran_before_in_the_process():
    # the index maps are shared between QPs of one pattern, the solver is each backend's own: the
    # same QP gives the same bits in a fresh backend and in one whose pattern was seen before
    P, q, A, b, m_eq = _tiny([1.0, -1.0], [1.0, 3.0], 0)
    first = PiqpBackend(m_eq, 2, 1e-10, ClarabelBackend(m_eq, 2, 1e-10, False))
    first.solve(P, np.array([3.0]), A, b)
    again = PiqpBackend(m_eq, 2, 1e-10, ClarabelBackend(m_eq, 2, 1e-10, False)).solve(P, q, A, b)
    first_twice = first.solve(P, q, A, b)
    PiqpBackend._shared.clear()
    fresh = PiqpBackend(m_eq, 2, 1e-10, ClarabelBackend(m_eq, 2, 1e-10, False)).solve(P, q, A, b)
    assert np.array_equal(again.y, fresh.y) and np.array_equal(again.z, fresh.z)
    assert first_twice.y[0] == pytest.approx(fresh.y[0], abs=1e-9)


def test_the_backend_is_chosen_by_size_and_cost():
    assert isinstance(make_backend(4, 10, 300, 1e-10, False), PiqpBackend)
    assert isinstance(make_backend(4, 10, be.PIQP_MAX_VARIABLES + 1, 1e-10, False), ClarabelBackend)
    assert isinstance(make_backend(4, 10, be.PIQP_MAX_VARIABLES + 1, 1e-10, False, "piqp"), PiqpBackend)
    assert isinstance(make_backend(4, 10, 300, 1e-10, False, flat_cost=True), ClarabelBackend)
    assert isinstance(make_backend(4, 10, 300, 1e-10, True), ClarabelBackend)  # iterative refinement asked
    assert isinstance(make_backend(4, 10, 300, 1e-10, False, virtual=True), ClarabelBackend)  # the SCvx QP
    assert isinstance(make_backend(4, 10, 300, 1e-10, False, general_rows=True), ClarabelBackend)  # the ground
    assert isinstance(make_backend(4, 10, 300, 1e-10, False, "clarabel"), ClarabelBackend)
    with pytest.raises(InvalidParameterError, match="qp_backend"):
        SCPSettings(qp_backend="osqp")  # type: ignore[arg-type]


def test_both_backends_reach_the_same_local_optimum():
    p = preset("torque", N=60).replace(flow_tol=None)
    a = solve(p, starts=1, verify_continuous=False, scp_settings=SCPSettings(qp_backend="clarabel"))
    b = solve(p, starts=1, verify_continuous=False, scp_settings=SCPSettings(qp_backend="piqp"))
    assert a.status is Status.OPTIMAL and b.status is Status.OPTIMAL
    assert b.objective == pytest.approx(a.objective, rel=1e-9)
    assert np.max(np.abs(b.x - a.x)) <= 1e-6


def test_the_result_names_the_backends_that_answered_its_qps():
    p = preset("torque", N=40).replace(flow_tol=None)
    r = solve(p, starts=1, verify_continuous=False)
    counts = {k: int(v) for k, v in r.timings.items() if k.startswith("qps_")}
    assert set(counts) == {"qps_piqp", "qps_banded_ipm", "qps_active_set", "qps_clarabel"}
    assert sum(counts.values()) == r.iterations  # every convex solve answered by exactly one backend
    assert counts["qps_piqp"] > 0 and r.solver.startswith("scp+piqp")
    c = solve(p, starts=1, verify_continuous=False, scp_settings=SCPSettings(qp_backend="clarabel"))
    assert "piqp" not in c.solver and c.timings["qps_piqp"] == 0 and c.timings["qps_clarabel"] > 0
    g = solve(p.replace(constraints=Constraints(ground=True)), starts=1, verify_continuous=False)
    assert g.timings["qps_piqp"] == 0  # the ground's general rows: Clarabel (make_backend)
