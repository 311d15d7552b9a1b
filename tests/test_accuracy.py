"""Accuracy on request (--flow-tol), warm starts from a previous result (--guess), the warning."""

from __future__ import annotations

import json

import pytest

from scp_arm import InvalidParameterError, preset, solve
from scp_arm.cli import main


def test_flow_tol_sets_how_closely_the_motion_follows_the_exact_flow() -> None:
    coarse = solve(preset("torque", N=40), starts=1, flow_tol=None)
    assert coarse.verification.max_flow_defect > 1e-3  # one RK4 step per interval: coarse here
    fine = solve(preset("torque", N=40), starts=1)  # the default: flow_tol 1e-6
    assert fine.verification.max_flow_defect <= 1e-6 and fine.verification.passed
    assert isinstance(fine.problem.substeps, tuple) and "substeps" in fine.summary()
    loose = solve(preset("torque", N=40), starts=1, flow_tol=1e-4)
    assert 1e-6 < loose.verification.max_flow_defect <= 1e-4 or loose.verification.max_flow_defect <= 1e-6
    assert sum(loose.problem.substeps) < sum(fine.problem.substeps)  # looser: fewer steps
    assert fine.verification.open_loop_drift < 1e-3 < coarse.verification.open_loop_drift
    assert fine.objective == pytest.approx(coarse.objective, rel=1e-2)  # the same motion, better integrated
    with pytest.raises(InvalidParameterError):
        solve(preset("accel"), flow_tol=1e-6)  # exact ZOH: nothing to refine
    with pytest.raises(InvalidParameterError):
        solve(preset("torque"), flow_tol=0.0)


def test_guess_from_a_previous_result(tmp_path, capsys) -> None:
    first = tmp_path / "a.json"
    assert main(["solve", "torque", "--N", "40", "--starts", "1", "--flow-tol", "none", "--json", str(first)]) == 0
    assert "--flow-tol" in capsys.readouterr().err  # the raw grid's warning names the flag
    d = json.loads(first.read_text())
    again = tmp_path / "b.json"
    assert main(["solve", "torque", "--N", "40", "--flow-tol", "none", "--guess", str(first), "--json",
                 str(again)]) == 0
    e = json.loads(again.read_text())
    assert e["objective"] == pytest.approx(d["objective"], rel=1e-12) and e["iterations"] <= 2  # already there
    finer = tmp_path / "c.json"
    assert main(["solve", "torque", "--N", "60", "--guess", str(first), "--json", str(finer)]) == 0
    assert json.loads(finer.read_text())["N"] == 60
    assert main(["solve", "accel", "--guess", str(first)]) == 2  # the wrong control mode
    (tmp_path / "bad.json").write_text("{}")
    assert main(["solve", "torque", "--guess", str(tmp_path / "bad.json")]) == 2


def test_the_closed_form_continuous_check_under_acceleration_control_equals_an_ode_solve() -> None:
    """The accel verification's flow and open-loop figures are closed forms now; an independent
    DOP853 integration of θ̈ = u on a perturbed (not optimal) trajectory gives the same numbers."""
    import numpy as np
    from scipy.integrate import solve_ivp
    from scipy.linalg import expm

    from scp_arm.problem.transcription import LinearStep
    from scp_arm.results.verify import verify

    problem = preset("accel", N=25, T=1.7)
    r = solve(problem)
    rng = np.random.default_rng(3)
    u = r.u + rng.normal(0.0, 0.3, r.u.shape)
    h = problem.h

    def flow(x0: np.ndarray, uk: np.ndarray) -> np.ndarray:
        s = solve_ivp(lambda _t, y: np.concatenate([y[2:], uk]), (0.0, h), x0, method="DOP853", rtol=1e-12,
                      atol=1e-14)
        return s.y[:, -1]

    flows = np.array([flow(r.x[k], u[k]) for k in range(problem.N)])
    chain = [r.x[0]]
    for k in range(problem.N):
        chain.append(flow(chain[-1], u[k]))
    v = verify(problem, r.x, u, kkt=False)
    assert v.max_flow_defect == pytest.approx(float(np.max(np.abs(flows - r.x[1:]))), rel=1e-9)
    assert v.open_loop_drift == pytest.approx(float(np.max(np.abs(np.array(chain) - r.x))), rel=1e-9)
    step = LinearStep.of(problem.model, h)  # closed form, no matrix exponential
    fx, fu = problem.model.jacobians(np.zeros(4), np.zeros(2))
    e = expm(np.block([[fx, fu], [np.zeros((2, 6))]]) * h)  # the ZOH by the matrix exponential
    ad, bd = e[:4, :4], e[:4, 4:]
    assert np.max(np.abs(step.ad - ad)) < 1e-15 and np.max(np.abs(step.bd - bd)) < 1e-15


@pytest.mark.parametrize("n", [40, 100, 400])
def test_the_torque_reference_flow_equals_an_ode_solve(n: int) -> None:
    """The torque verification's flow (RK4, substeps doubled from 1 per sample until two agree
    to 1e-10) against DOP853 at rtol 1e-12 from every node, and the open-loop drift against one
    DOP853 run from x0: the arm is open-loop unstable and amplifies the flow's 1e-10 relative error
    (measured ×1e4 at N = 400), so the drift is a figure of four digits."""
    import numpy as np
    from scipy.integrate import solve_ivp

    from scp_arm.results.verify import verify

    problem = preset("torque", N=n).replace(flow_tol=None)  # the raw grid: a flow defect to measure
    r = solve(problem, starts=1, verify_continuous=False)
    arm, h = problem.arm, problem.h

    def flow(x0: np.ndarray, uk: np.ndarray, t: float) -> np.ndarray:
        s = solve_ivp(lambda _t, y: arm.forward_dynamics(y, uk), (0.0, t), x0, method="DOP853", rtol=1e-12,
                      atol=1e-13)
        return s.y[:, -1]

    flows = np.array([flow(r.x[k], r.u[k], h) for k in range(n)])
    chain = [r.x[0]]
    for k in range(n):
        chain.append(flow(chain[-1], r.u[k], h))
    v = verify(problem, r.x, r.u, kkt=False)
    assert abs(v.max_flow_defect - float(np.max(np.abs(flows - r.x[1:])))) <= 1e-9
    assert v.open_loop_drift == pytest.approx(float(np.max(np.abs(np.array(chain) - r.x))), rel=1e-4)
