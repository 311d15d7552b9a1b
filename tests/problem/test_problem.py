"""Problem descriptions: presets and validation of bad input."""

from __future__ import annotations

import math

import pytest

from scp_arm import Constraints, ControlMode, InvalidParameterError, JointBC, Objective, PoseBC, preset


def test_presets_are_the_rows_of_spec_section_3():
    acc = preset("accel")
    assert acc.control is ControlMode.ACCEL and acc.objective is Objective.ENERGY
    assert acc.start.theta == (0.1, 0.5) and acc.goal.theta == (1.0, 1.9) and acc.T == 2.0
    assert acc.constraints.theta2_bounds == (-math.pi + 0.1, math.pi - 0.1)
    assert preset("torque").control is ControlMode.TORQUE
    tim = preset("time")
    assert tim.objective is Objective.TIME and tim.constraints.amax == (10.0, 10.0)
    assert tim.constraints.ground and tim.constraints.theta2_margin == 0.01
    ee = preset("ee-pose")
    assert isinstance(ee.start, PoseBC) and (ee.goal.x, ee.goal.y, ee.goal.yaw) == (0.4, 0.4, 1.8)
    assert ee.constraints.ground and ee.constraints.ground_margin == 0.0
    assert len(ee.nonconvex_parts()) == 3
    assert acc.nonconvex_parts() == []


@pytest.mark.parametrize("changes,param", [
    ({"N": 1}, "N"), ({"N": 2.5}, "N"), ({"N": True}, "N"),
    ({"T": 0.0}, "T"), ({"T": -1.0}, "T"), ({"T": math.nan}, "T"), ({"T": math.inf}, "T"),
    ({"substeps": 0}, "substeps"),
    ({"control": "thrust"}, "control"),
])
def test_bad_problem_input_names_the_parameter(changes, param):
    with pytest.raises(InvalidParameterError) as err:
        preset("accel", **changes)
    assert err.value.parameter == param


def test_nan_boundary_condition_is_bad_input():
    with pytest.raises(InvalidParameterError, match=r"theta0 = \[nan, 0\] is invalid"):
        JointBC((math.nan, 0.0), label="theta0")
    with pytest.raises(InvalidParameterError, match="posef.x"):
        PoseBC(math.inf, 0.0, label="posef")


@pytest.mark.parametrize("kwargs,param", [
    ({"theta2_margin": -0.1}, "theta2_margin"), ({"theta2_margin": 4.0}, "theta2_margin"),
    ({"amax": (0.0, 1.0)}, "amax"), ({"amax": (1.0, 2.0, 3.0)}, "amax"), ({"tau_max": -3.0}, "tau_max"),
    ({"vmax": math.nan}, "vmax"), ({"ground_margin": -0.01}, "ground_margin"),
])
def test_bad_constraints_name_the_parameter(kwargs, param):
    with pytest.raises(InvalidParameterError) as err:
        Constraints(**kwargs)
    assert err.value.parameter == param


def test_boundary_condition_outside_theta2_bounds_is_bad_input():
    with pytest.raises(InvalidParameterError, match=r"thetaf = \[1, 3.1\].*self-collision"):
        preset("accel", goal=JointBC((1.0, 3.1), label="thetaf"))


def test_boundary_condition_below_ground_is_bad_input():
    with pytest.raises(InvalidParameterError, match="below the ground"):
        preset("accel", start=JointBC((-0.2, 0.5), label="theta0"), constraints=Constraints(ground=True))


def test_rest_to_rest_too_short_for_amax_is_bad_input():
    t_min = 2 * math.sqrt(1.4 / 10.0)  # = 0.748331477 s, SPEC §3
    assert t_min == pytest.approx(0.748331477, abs=1e-9)
    with pytest.raises(InvalidParameterError, match="needs T >= 0.748331477"):
        preset("accel", T=0.7, constraints=Constraints(amax=10.0))
    preset("accel", T=0.75, constraints=Constraints(amax=10.0))  # just long enough


def test_velocity_limit_below_boundary_velocity_is_bad_input():
    with pytest.raises(InvalidParameterError, match="vmax"):
        preset("accel", start=JointBC((0.1, 0.5), (2.0, 0.0), label="theta0"), constraints=Constraints(vmax=1.0))


def test_problems_are_frozen_and_replace_revalidates():
    p = preset("accel")
    with pytest.raises(AttributeError):
        p.N = 3  # type: ignore[misc]
    with pytest.raises(InvalidParameterError):
        p.replace(N=0)
    assert p.replace(N=7).h == pytest.approx(2.0 / 7)


@pytest.mark.parametrize("make,needle", [
    (lambda: Constraints(ground="no"), "ground"),
    (lambda: Constraints(ground=float("nan")), "ground"),
    (lambda: JointBC(0.5), "two numbers"),
    (lambda: JointBC((0.1, 0.2), 1.0), "two numbers"),
    (lambda: preset("torque", substeps=float("nan")), "substeps"),
    (lambda: preset("torque", substeps=2.5), "substeps"),
    (lambda: preset("accel", arm="heavy"), "arm"),
])
def test_garbage_is_refused_with_the_packages_error(make, needle):
    with pytest.raises(InvalidParameterError, match=needle):
        make()
