"""The active-set QP backend on the banded KKT matrix, against Clarabel on the engine's own QPs."""

from __future__ import annotations

import numpy as np
import pytest

from scp_arm import Constraints, PoseBC, Status, preset, solve
from scp_arm.problem.nlp import build_nlp
from scp_arm.scp import active_set, polish
from scp_arm.scp.active_set import ActiveSetBackend
from scp_arm.scp.backend import ClarabelBackend
from scp_arm.scp.settings import SCPSettings
from scp_arm.scp.subqp import SubQP

PROBLEMS = {
    # the θ2 limit touched at one node on the way (the straight-line optimum)
    "torque": preset("torque", N=40).replace(flow_tol=None),
    # the elbow and the end effector kept above the ground: inequality rows in the KKT matrix, and
    # the end effector starts on the ground (a row on the fixed start state only: never active)
    "ground": preset("ee-pose", N=30, goal=PoseBC(0.4, 0.4, None, label="posef")),
    # acceleration limits under torque control: stage rows on (x_k, u_k), dozens of them active
    "stage rows": preset("torque", N=30, constraints=Constraints(amax=(8.0, 8.0), ground=True)).replace(flow_tol=None),
}


def _captured(problem, monkeypatch):
    """Every QP the active-set backend is given in one solve (copies of P, q, A, b)."""
    seen = []
    orig = ActiveSetBackend.solve

    def recording(self, P, q, A, b):
        seen.append((self, self.last, P.copy(), q.copy(), A.copy(), b.copy()))  # with its warm start
        return orig(self, P, q, A, b)

    monkeypatch.setattr(ActiveSetBackend, "solve", recording)
    r = solve(problem, starts=1, jobs=1, verify_continuous=False)
    monkeypatch.undo()
    return r, seen


@pytest.mark.parametrize("name", PROBLEMS)
def test_the_active_set_optimum_is_clarabels(name, monkeypatch):
    # the QPs the engine meets, solved again by both: the same optimal value, and the KKT
    # conditions of the QP at our point to round-off (the optimum need not be unique: with the
    # ground rows P is singular on some directions, and both answers are optimal)
    r, seen = _captured(PROBLEMS[name], monkeypatch)
    assert r.status is Status.OPTIMAL
    assert seen, "no QP went to the active-set backend"
    n_active = 0
    for backend, start, P, q, A, b in seen:
        fresh = ActiveSetBackend(backend.lay, backend.fallback, backend.tol)
        fresh.last = start
        ours = fresh.solve(P, q, A, b)
        m_eq = backend.lay.bc_rows[-1] + 1 if backend.lay.bc_rows.size else backend.lay.dyn_rows.size
        ref = ClarabelBackend(m_eq, A.shape[0], backend.tol, False).solve(P, q, A, b)  # the reference
        assert ref.solved
        if fresh.fallbacks:  # handed over: Clarabel's answer, nothing to compare
            continue
        assert ours.status == "Solved"
        scale_z = 1.0 + np.max(np.abs(ref.z))
        if ref.status == "Solved":  # an interior point's gap at tol 1e-10 of its own scaling: 1e-10 apart seen
            assert ours.objective == pytest.approx(ref.objective, rel=1e-8, abs=1e-9)
        else:  # Clarabel's "AlmostSolved" (set up on this QP alone): looser; ours is checked by its KKT below
            assert ours.objective <= ref.objective + 1e-6 * (1.0 + abs(ref.objective))
        s = b - A @ ours.y
        assert np.max(np.abs(s[:m_eq])) <= 1e-9 * (1.0 + np.max(np.abs(b)))
        assert np.min(s[m_eq:], initial=0.0) >= -1e-9 * (1.0 + np.max(np.abs(b)))
        assert np.min(ours.z[m_eq:], initial=0.0) >= 0.0
        grad = P @ ours.y + P.T @ ours.y - P.diagonal() * ours.y + q + A.T @ ours.z
        assert np.max(np.abs(grad)) <= 1e-8 * scale_z
        assert abs(float(ours.z[m_eq:] @ s[m_eq:])) <= 1e-8 * scale_z * (1.0 + np.max(np.abs(b)))
        n_active += int(np.sum(ours.z[m_eq:] > 0))
    assert n_active > 0, "no QP with an active bound or row was compared"


def test_the_layout_is_banded_and_one_to_one():
    ground = preset("torque", N=20, constraints=Constraints(ground=True)).replace(flow_tol=None)
    for problem in (ground, PROBLEMS["stage rows"]):
        nlp = build_nlp(problem)
        qp = SubQP(nlp, SCPSettings(), virtual=False, trust=False)
        lay = qp.stage_layout()
        pos = np.concatenate([lay.var_pos, lay.row_pos[lay.row_pos >= 0]])
        assert np.array_equal(np.sort(pos), np.arange(lay.n_kkt))  # every unknown once
        kkt = active_set.BandedKKT(lay, qp.P, qp.A)
        nx, nu = nlp.nx, nlp.nu
        # the augmentation couples x_k with x_{k+1}: at most one stage and a state apart
        assert kkt.kl <= 2 * nx + nu + nlp.n_state_ineq + nlp.n_stage_ineq + nx
    with pytest.raises(ValueError, match="without virtual controls"):
        SubQP(build_nlp(PROBLEMS["torque"]), SCPSettings()).stage_layout()


def test_a_cycle_or_a_singular_system_hands_the_qp_to_clarabel(monkeypatch):
    # the banded solve that fails is never an answer: the fallback solves, and its status counts
    problem = PROBLEMS["torque"]
    monkeypatch.setattr(active_set.BandedKKT, "solve", lambda self, rhs, unit: None)
    r = solve(problem, starts=1, jobs=1, verify_continuous=False)
    monkeypatch.undo()
    ref = solve(problem, starts=1, jobs=1, verify_continuous=False)
    assert r.status is Status.OPTIMAL
    assert r.objective == pytest.approx(ref.objective, rel=1e-9)


@pytest.mark.parametrize("name", ["torque", "ground"])
def test_the_banded_newton_polish_is_the_sparse_one(name, monkeypatch):
    # the polish's Newton steps on the banded KKT matrix and on SuperLU's assembled system
    banded = solve(PROBLEMS[name], starts=1, jobs=1, verify_continuous=False)
    monkeypatch.setattr(polish, "ActiveSetBackend", type("NotBanded", (), {}))  # the sparse path
    sparse = solve(PROBLEMS[name], starts=1, jobs=1, verify_continuous=False)
    assert banded.status is sparse.status is Status.OPTIMAL
    # (the stopping test meets round-off: one step more or less, summed over the IK branches)
    assert abs(banded.timings["newton_steps"] - sparse.timings["newton_steps"]) <= 1
    assert min(banded.timings["newton_steps"], sparse.timings["newton_steps"]) >= 1
    assert banded.objective == pytest.approx(sparse.objective, rel=1e-10)
    np.testing.assert_allclose(banded.x, sparse.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(banded.u, sparse.u, rtol=0, atol=1e-7)


def test_an_inaccurate_banded_solve_is_never_returned(monkeypatch):
    # a nearly singular KKT matrix solves without an error but inaccurately: the residual check
    # sees it and hands the QP over, so the answer is Clarabel's (the same optimum)
    problem = PROBLEMS["torque"]
    ref = solve(problem, starts=1, jobs=1, verify_continuous=False)
    orig = active_set.BandedKKT.solve
    handed = []

    def noisy(self, rhs, unit):
        w = orig(self, rhs, unit)
        return None if w is None else w * (1.0 + 1e-6 * np.cos(np.arange(w.size)))

    orig_fb = ActiveSetBackend.solve

    def counting(self, P, q, A, b):
        before = self.fallbacks
        out = orig_fb(self, P, q, A, b)
        handed.append(self.fallbacks > before)
        return out

    monkeypatch.setattr(active_set.BandedKKT, "solve", noisy)
    monkeypatch.setattr(ActiveSetBackend, "solve", counting)
    r = solve(problem, starts=1, jobs=1, verify_continuous=False)
    assert handed and all(handed)
    assert r.status is Status.OPTIMAL
    assert r.objective == pytest.approx(ref.objective, rel=1e-9)


def test_the_polish_stops_when_the_next_newton_step_would_be_below_rounding(monkeypatch):
    # on the seed move the polish's steps are 1.5e-4, 3.6e-9 (quadratic: the next one ≈ 1e-13):
    # it stops after two; a third (the old rule: a step must be ≤ 1e-12 or stop shrinking) changes
    # the point by 7e-13 (scaled) — the same optimum, the same KKT residual
    r = solve(preset("torque", N=50).replace(flow_tol=None), starts=1, jobs=1)
    assert r.status is Status.OPTIMAL and r.timings["newton_steps"] == 2
    assert r.verification.passed and r.verification.kkt_residual <= 1e-10
    monkeypatch.setattr(polish, "_STEP_FLOOR", 0.0)  # only the 1e-12 test: a third step
    three = solve(preset("torque", N=50).replace(flow_tol=None), starts=1, jobs=1)
    assert three.timings["newton_steps"] == 3
    assert r.objective == pytest.approx(three.objective, rel=1e-12)
    np.testing.assert_allclose(r.x, three.x, rtol=0, atol=1e-10)
