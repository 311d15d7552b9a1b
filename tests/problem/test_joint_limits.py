"""Joint limits per joint, asymmetric (issue 43, its first terms): θ1 and θ2 boxes through the convex
QP (Clarabel, OSQP, the banded KKT check), the SCP and the search, the verification, the CLI and the
JSON; boundary conditions outside them refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scp_arm import Constraints, InvalidParameterError, JointBC, Status, load, preset, solve
from scp_arm.cli import main


def overshooting_accel(**limits):
    """The accel move from a moving start (θ̇1 = 3 rad/s): unconstrained, θ1 overshoots to 1.30 rad."""
    return preset("accel", start=JointBC((0.1, 0.5), (3.0, 0.0)), constraints=Constraints(**limits))


def test_a_binding_theta1_limit_stays_one_convex_qp_and_agrees_across_solvers():
    free = solve(overshooting_accel())
    assert free.x[:, 0].max() > 1.2
    p = overshooting_accel(theta1_limits=(-0.2, 1.05), theta2_limits=(0.3, 2.5))
    assert p.nonconvex_parts() == []
    a, b = solve(p, solver="clarabel"), solve(p, solver="osqp")
    for r in (a, b):
        assert r.status is Status.OPTIMAL and r.optimality.startswith("global")
        assert r.x[:, 0].max() <= 1.05 + 1e-9 and r.verification.kkt_residual <= 1e-9
    assert a.objective == pytest.approx(b.objective, rel=1e-9)
    assert a.objective == pytest.approx(7.798639722, rel=1e-9) and a.objective > free.objective
    assert "theta1" in a.verification.violations


@pytest.mark.peer
def test_the_limited_qp_is_ipopts_optimum():
    from scp_arm.outputs.peers import solve_ipopt

    p = overshooting_accel(theta1_limits=(-0.2, 1.05))
    r = solve(p)
    peer = solve_ipopt(p, r.x, r.u)
    assert peer.success and r.objective == pytest.approx(peer.objective, rel=1e-6)


def test_limits_that_forbid_the_swing_past_hanging_change_the_seed_moves_answer():
    p = preset("torque", N=40, constraints=Constraints(theta1_limits=(-0.3, math.pi)))
    r = solve(p)
    assert r.status is Status.OPTIMAL and r.verification.max_flow_defect <= 1e-6
    assert r.x[:, 0].min() >= -0.3 - 1e-8  # no swing down past hanging
    swing = solve(preset("torque", N=40))
    assert swing.x[:, 0].min() < -1.0 and r.objective > 10 * swing.objective


def test_boundary_conditions_outside_the_limits_are_refused():
    with pytest.raises(InvalidParameterError, match="θ1 = 1 lies outside the joint limits"):
        preset("accel", constraints=Constraints(theta1_limits=(0.0, 0.9)))
    with pytest.raises(InvalidParameterError, match="θ2 = 1.9 lies outside"):
        preset("accel", constraints=Constraints(theta2_limits=(0.0, 1.5)))
    with pytest.raises(InvalidParameterError, match="lo < hi"):
        Constraints(theta1_limits=(1.0, 0.5))
    with pytest.raises(InvalidParameterError, match="no room"):
        Constraints(theta2_margin=0.1, theta2_limits=(3.05, 3.1))


def test_the_cli_takes_joint_limits_and_the_json_keeps_them(tmp_path, capsys):
    out = tmp_path / "r.json"
    code = main(["solve", "accel", "--theta0", "0.1", "0.5", "--thetaf", "1.0", "1.9", "--theta1-limits", "0", "1.2",
                 "--theta2-limits", "0.2", "2.0", "--json", str(out)])
    assert code == 0, capsys.readouterr()
    back = load(out)
    assert back.problem.constraints.theta1_limits == (0.0, 1.2)
    assert back.problem.constraints.theta2_bounds == (0.2, 2.0)
    assert json.loads(out.read_text())["problem_definition"]["constraints"]["theta1_limits"] == [0.0, 1.2]
    assert main(["solve", "accel", "--theta1-limits", "0.5", "0.9"]) == 2
    assert "θ1 = 0.1 lies outside" in capsys.readouterr().err


def test_a_time_optimal_move_within_joint_limits_keeps_its_certificate():
    p = preset("time", constraints=Constraints(theta2_margin=0.01, ground=True, amax=(10.0, 10.0),
                                               theta1_limits=(0.0, 1.1)))
    r = solve(p)
    assert r.status is Status.OPTIMAL and r.T == pytest.approx(0.748331477, abs=1e-9)
    assert np.all(r.x[:, 0] >= -1e-12) and np.all(r.x[:, 0] <= 1.1 + 1e-12)
