"""Other arms through the whole stack (issue 42): Luus's minimum-time arm from its link parameters,
the acrobot's swing-up (underactuated: τ1 ≡ 0) with its energy bound, a user's own model through
``solve``, underactuated tracking, and the CLI's arm flags and files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scp_arm import (
    Arm,
    Constraints,
    InvalidParameterError,
    JointBC,
    Manipulator,
    Problem,
    SCPSettings,
    Status,
    load,
    preset,
    solve,
)
from scp_arm.cli import main
from scp_arm.problem.bounds import energy_lower_bound


def luus(N: int, **kw) -> Problem:
    """Luus's minimum-time move (Weinreb–Bryson; PROPT/PSOPT's two-link arm): rest to rest from
    θ = (0, 0.5) to (0.522, 0.5), |τ_i| ≤ 1, the horizontal arm."""
    return Problem(name="luus", arm=Arm.luus(), control="torque", objective="time",
                   start=JointBC((0.0, 0.5), label="theta0"), goal=JointBC((0.522, 0.5), label="thetaf"),
                   T=3.0, N=N, constraints=Constraints(tau_max=1.0), **kw)


def swing_up(N: int = 50, **kw) -> Problem:
    """The acrobot's swing-up: hanging to upright at rest in 4 s, |τ2| ≤ 10, the elbow driven."""
    return Problem(name="swing-up", arm=Arm.acrobot(), control="torque", start=JointBC((-math.pi / 2, 0.0)),
                   goal=JointBC((math.pi / 2, 0.0)), T=4.0, N=N, constraints=Constraints(tau_max=10.0), **kw)


# ------------------------------------------------------------------ Luus's arm
@pytest.mark.peer
@pytest.mark.slow
@pytest.mark.parametrize("N,T_ref", [(50, 2.98262830), (100, 2.98242035)])
def test_luus_minimum_time_from_its_own_link_parameters(N, T_ref):
    from scp_arm.methods.guesses import initial_guess
    from scp_arm.outputs.peers import solve_ipopt

    r = solve(luus(N))
    assert r.status is Status.OPTIMAL and r.verification.max_flow_defect <= 1e-6
    assert r.T == pytest.approx(T_ref, abs=1e-7)  # ≈ 2.98, the published minimum time
    # the same transcription solved by IPOPT: the raw grid of 4 RK4 steps, from the same guess
    raw = luus(N, flow_tol=None, substeps=4)
    ours = solve(raw, starts=1)
    g = initial_guess(raw)
    peer = solve_ipopt(raw, g.x, g.u, T_guess=g.T)
    assert peer.success and ours.status is Status.OPTIMAL
    assert ours.T == pytest.approx(peer.objective, rel=1e-6)
    # the resolved answer against IPOPT on 16 uniform substeps (both the arm's exact flow to ~1e-7)
    fine = solve_ipopt(luus(N, flow_tol=None, substeps=16), r.x, r.u, T_guess=r.T)
    assert r.T == pytest.approx(fine.objective, rel=1e-6)


# ------------------------------------------------------------------ the acrobot
def test_the_energy_bound_of_a_damped_swing_up():
    p = swing_up()
    bound = energy_lower_bound(p)
    arm = p.arm
    dv = 2 * ((arm.m1 * arm.lc1 + arm.m2 * arm.l1) * arm.g + arm.m2 * arm.lc2 * arm.g)  # hanging to upright
    assert bound is not None and bound.value == pytest.approx(4 * 0.1 * dv / 4.0, rel=1e-14)
    assert energy_lower_bound(preset("torque")) is None  # no damping on the seed's arm: no bound claimed
    assert energy_lower_bound(p.replace(goal=JointBC((-math.pi / 2, 0.3)))) is not None
    assert energy_lower_bound(p.replace(start=p.goal, goal=p.start)) is None  # falling: ΔV < 0


def test_an_undriven_joints_torque_is_exactly_zero_and_the_local_solve_honest():
    r = solve(swing_up(N=16), starts=1, scp_settings=SCPSettings(max_iterations=30))
    assert np.all(r.u[:, 0] == 0.0)
    # from the straight line the swing-up is out of reach of one local solve: said so, not "optimal"
    assert r.status is not Status.OPTIMAL or r.verification.passed


@pytest.mark.slow
@pytest.mark.peer
def test_the_acrobot_swing_up_by_the_default_cli_is_at_least_as_good_as_ipopt_from_20_starts(tmp_path, capsys):
    from scp_arm.outputs.peers import ipopt_multistart

    out = tmp_path / "swing.json"
    code = main(["solve", "torque", "--arm", "acrobot", "--theta0", str(-math.pi / 2), "0", "--thetaf",
                 str(math.pi / 2), "0", "--T", "4", "--N", "50", "--tau-max", "10", "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "energy bound J >= 4.905" in text
    r = load(out)
    assert r.status is Status.OPTIMAL and r.problem.arm == Arm.acrobot()
    assert np.all(r.u[:, 0] == 0.0) and r.verification.max_flow_defect <= 1e-6
    assert r.energy_bound is not None and r.energy_bound.ratio >= 1.0
    # IPOPT from 20 starts on the same transcription (16 uniform RK4 substeps: the exact flow to ~2e-6)
    peer = ipopt_multistart(r.problem.replace(flow_tol=None, substeps=16), starts=20)
    assert peer.best is not None
    assert r.objective <= peer.best.objective * (1 + 1e-6)  # measured: 13.3350391 against 13.3350421


# ------------------------------------------------------------------ a user's own model
class DelegatingModel(Manipulator):
    """A model of the user's own: the protocol's primitives only (here taken from a rigid arm), so
    that forward dynamics, Jacobians and Hessians are the protocol's generic derivation."""

    def __init__(self, arm: Arm) -> None:
        self._arm, self.l1, self.l2, self.actuated = arm, arm.l1, arm.l2, arm.actuated

    def mass_matrix(self, theta):
        return self._arm.mass_matrix(theta)

    def bias(self, theta, dtheta):
        return self._arm.bias(theta, dtheta)

    def inverse_dynamics_jacobian(self, theta, dtheta, ddtheta):
        return self._arm.inverse_dynamics_jacobian(theta, dtheta, ddtheta)

    def inverse_dynamics_hessian(self, theta, dtheta, ddtheta, w):
        return self._arm.inverse_dynamics_hessian(theta, dtheta, ddtheta, w)

    def potential(self, theta):
        return self._arm.potential(theta)


def test_a_user_model_runs_through_solve_without_touching_the_package():
    arm = Arm(m1=2.0, m2=1.2, l1=0.6, l2=0.4, lc1=0.3, lc2=0.2, I1=0.06, I2=0.016, b1=0.05, b2=0.02, J1=0.01)
    mine = DelegatingModel(arm)
    p_arm, p_mine = preset("torque", arm, N=30), preset("torque", mine, N=30)
    r_arm, r_mine = solve(p_arm, starts=1), solve(p_mine, starts=1)
    assert r_mine.status is Status.OPTIMAL and r_arm.status is Status.OPTIMAL
    assert r_mine.objective == pytest.approx(r_arm.objective, rel=1e-8)
    np.testing.assert_allclose(r_mine.x, r_arm.x, atol=1e-7)
    assert r_mine.problem.to_dict()["arm"]["kind"] == "custom"
    with pytest.raises(InvalidParameterError, match="user's own model"):
        from scp_arm.results.json_io import result_from_dict

        result_from_dict(json.loads(r_mine.to_json()))


def test_the_peers_refuse_a_model_they_cannot_write():
    pytest.importorskip("casadi")
    from scp_arm.errors import UnsupportedProblemError
    from scp_arm.outputs.peers import IpoptPeer

    with pytest.raises(UnsupportedProblemError, match="model of your own"):
        IpoptPeer(preset("torque", DelegatingModel(Arm()), N=10).replace(flow_tol=None))


# ------------------------------------------------------------------ tracking an underactuated motion
def test_tracking_an_underactuated_motion_never_drives_the_free_joint():
    from scp_arm import simulate

    # a pendubot's small move: the shoulder driven, the elbow free
    p = Problem(name="pendubot", arm=Arm.pendubot(), control="torque", start=JointBC((-math.pi / 2, 0.0)),
                goal=JointBC((-math.pi / 2 + 0.4, -0.4)), T=2.0, N=30, constraints=Constraints(theta2_margin=None))
    r = solve(p)
    assert r.status is Status.OPTIMAL and np.all(r.u[:, 1] == 0.0)
    ctrl = r.tracking()
    assert np.all(ctrl.K[:, 1, :] == 0.0)  # no gain on the undriven elbow
    assert simulate(r, controller=ctrl).final_error < 1e-6  # the nominal motion, closed loop
    x0 = r.x[0] + np.array([0.01, 0.0, 0.0, 0.0])
    closed, opened = simulate(r, controller=ctrl, x0=x0), simulate(r, x0=x0)
    assert np.all(closed.u[:, 1] == 0.0)  # the feedback never drives the free elbow
    # one motor for two joints: the feedback halves the start error's effect (measured 0.0147 against 0.0292)
    assert closed.final_error < 0.6 * opened.final_error


# ------------------------------------------------------------------ the CLI
def test_the_cli_takes_named_arms_files_and_parameter_flags(tmp_path, capsys):
    out = tmp_path / "r.json"
    code = main(["solve", "torque", "--arm", "acrobot", "--actuated", "both", "--b1", "0.3", "--payload", "0.2",
                 "--N", "20", "--starts", "1", "--json", str(out)])
    assert code == 0, capsys.readouterr()
    arm = load(out).problem.arm
    assert arm == Arm.acrobot(actuated="both", b1=0.3, payload=0.2)
    spec = tmp_path / "rig.toml"
    spec.write_text("m1 = 2.0\nm2 = 0.5\nl1 = 0.4\nl2 = 0.3\nlc1 = 0.2\nI1 = 0.01\n", encoding="utf-8")
    code = main(["solve", "accel", "--arm", str(spec), "--lc2", "0.1", "--I2", "0.002", "--json", str(out)])
    assert code == 0
    assert load(out).problem.arm == Arm(m1=2.0, m2=0.5, l1=0.4, l2=0.3, lc1=0.2, I1=0.01, lc2=0.1, I2=0.002)


@pytest.mark.parametrize("argv,fragment", [
    (["solve", "accel", "--arm", "acrobot"], "needs both joints driven"),
    (["solve", "torque", "--arm", "scara"], "must be one of"),
    (["solve", "torque", "--I1", "-1"], "I1"),
    (["solve", "torque", "--lc2", "0"], "singular mass matrix"),
])
def test_bad_arms_on_the_cli_are_one_line_and_exit_2(argv, fragment, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]


def test_a_horizontal_arm_has_no_floor_the_time_presets_ground_is_off_unless_asked(capsys):
    from scp_arm.problem.presets import has_floor

    assert not has_floor(Arm.luus()) and has_floor(Arm())
    assert not preset("time", Arm.luus()).constraints.ground and preset("time").constraints.ground
    args = ["solve", "time", "--arm", "luus", "--control", "torque", "--tau-max", "1", "--theta0", "0", "0.5",
            "--thetaf", "0.522", "0.5", "--N", "20", "--starts", "1"]
    assert main(args) == 0
    free = float(capsys.readouterr().out.split("T = ")[1].split()[0])
    assert main([*args, "--ground"]) == 0  # asked for: the elbow kept at y >= 0 (θ1 >= 0) costs time
    grounded = float(capsys.readouterr().out.split("T = ")[1].split()[0])
    assert grounded > free + 0.1


def test_luus_minimum_time_at_n_50_is_2_9826283():
    # the fast check (the comparison with IPOPT on the same transcription runs in the slow set)
    r = solve(luus(50), starts=1)
    assert r.status is Status.OPTIMAL and r.verification.max_flow_defect <= 1e-6
    assert r.T == pytest.approx(2.98262830, abs=1e-7)
