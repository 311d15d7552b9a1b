"""The banded interior point (scp_arm.scp.banded_ipm) on the engine's own trust-region QPs:
Clarabel's objective, the QP's KKT conditions at its answer, the hand-over, where it is used."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import qp_kkt

from scp_arm import Arm, Constraints, JointBC, SCPSettings, Status, preset, solve
from scp_arm.scp import banded_ipm as bi
from scp_arm.scp.backend import ClarabelBackend, banded_ipm_applies


def _captured(problem, monkeypatch):
    """Every QP the banded interior point is given in one local solve with it named."""
    seen = []
    orig = bi.BandedIPMBackend.solve

    def recording(self, P, q, A, b):
        before = self.fallbacks
        out = orig(self, P, q, A, b)
        fb = self.fallback
        seen.append((fb.cones, P.copy(), q.copy(), A.copy(), b.copy(), out, self.fallbacks > before))
        return out

    monkeypatch.setattr(bi.BandedIPMBackend, "solve", recording)
    r = solve(problem, starts=1, jobs=1, verify_continuous=False, scp_settings=SCPSettings(qp_backend="banded"))
    monkeypatch.undo()
    return r, seen


MOVES = {
    "seed move": preset("torque", N=40).replace(flow_tol=None),
    "other arm, swing": preset("torque", Arm(m1=2.0, m2=0.7, l1=0.5, l2=0.35), N=50,
                               start=JointBC((0.3, 1.2), label="theta0"),
                               goal=JointBC((2.4, -1.5), label="thetaf")).replace(flow_tol=None),
    "torque limits": preset("torque", N=40, constraints=Constraints(tau_max=(40.0, 15.0))).replace(flow_tol=None),
}


@pytest.mark.parametrize("name", MOVES)
def test_the_banded_ipm_answers_the_engines_qps_as_clarabel_does(name, monkeypatch):
    r, seen = _captured(MOVES[name], monkeypatch)
    assert r.status is Status.OPTIMAL
    assert seen, "no QP went to the banded interior point"
    answered = 0
    for cones, P, q, A, b, out, handed in seen:
        m_eq = cones[0].dim
        ref = ClarabelBackend(m_eq, A.shape[0], 1e-10, False).solve(P, q, A, b)
        assert out.solved and ref.solved
        if handed:
            continue  # Clarabel's own answer
        scale = 1.0 + abs(ref.objective)
        assert abs(out.objective - ref.objective) <= 1e-8 * scale
        zs, bs = 1.0 + np.max(np.abs(out.z)), 1.0 + np.max(np.abs(b))
        stat, eq, ineq, sign, comp = qp_kkt(P, q, A, b, m_eq, out.y, out.z)
        assert stat <= 1e-8 * zs and eq <= 1e-8 * bs and ineq == 0.0  # strictly inside the box
        assert sign == 0.0 and comp <= 1e-8 * zs * bs
        answered += 1
    assert answered >= 2 and answered == sum(not h for *_, h in seen)


def test_the_same_optimum_as_clarabel_and_a_result_that_names_it():
    p = preset("torque", N=60).replace(flow_tol=None)
    a = solve(p, starts=1, verify_continuous=False, scp_settings=SCPSettings(qp_backend="clarabel"))
    b = solve(p, starts=1, verify_continuous=True, scp_settings=SCPSettings(qp_backend="banded"))
    assert a.status is Status.OPTIMAL and b.status is Status.OPTIMAL and b.verification.passed
    assert b.objective == pytest.approx(a.objective, rel=1e-9)
    assert np.max(np.abs(b.x - a.x)) <= 1e-6
    assert "banded-ipm" in b.solver and b.timings["qps_banded_ipm"] > 0
    assert sum(v for k, v in b.timings.items() if k.startswith("qps_")) == b.iterations


def test_a_qp_it_cannot_solve_goes_to_clarabel(monkeypatch):
    monkeypatch.setattr(bi, "MAX_ITER", 2)  # no convergence in two iterations: every QP handed over
    r = solve(preset("torque", N=30).replace(flow_tol=None), starts=1, verify_continuous=False,
              scp_settings=SCPSettings(qp_backend="banded"))
    assert r.status is Status.OPTIMAL and r.timings["qps_banded_ipm"] == 0 and r.timings["qps_clarabel"] > 0
    ref = solve(preset("torque", N=30).replace(flow_tol=None), starts=1, verify_continuous=False,
                scp_settings=SCPSettings(qp_backend="clarabel"))
    assert r.objective == pytest.approx(ref.objective, rel=1e-10)


def test_where_the_banded_ipm_is_used():
    assert banded_ipm_applies("auto", 2404, virtual=False, parameters=False, general_rows=False)
    assert not banded_ipm_applies("auto", 604, virtual=False, parameters=False, general_rows=False)  # PIQP's
    assert banded_ipm_applies("banded", 604, virtual=False, parameters=False, general_rows=False)
    assert not banded_ipm_applies("clarabel", 2404, virtual=False, parameters=False, general_rows=False)
    for flags in ({"virtual": True}, {"parameters": True}, {"general_rows": True}):
        kw = {"virtual": False, "parameters": False, "general_rows": False, **flags}
        assert not banded_ipm_applies("banded", 2404, **kw)


def test_the_auto_choice_at_large_n_is_the_banded_ipm():
    # 1564 variables > PIQP's 1500
    r = solve(preset("torque", N=260).replace(flow_tol=None), starts=1, verify_continuous=False)
    assert r.status is Status.OPTIMAL and r.timings["qps_banded_ipm"] > 0 and r.timings["qps_piqp"] == 0
    ref = solve(preset("torque", N=260).replace(flow_tol=None), starts=1, verify_continuous=False,
                scp_settings=SCPSettings(qp_backend="clarabel"))
    assert r.objective == pytest.approx(ref.objective, rel=1e-9)
