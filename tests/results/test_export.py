"""Motions a controller can run (issue 47): the export at a control rate matches the exact flow, its
efforts are the arm's inverse dynamics, its JointTrajectory reads back, and the stream replayed on the
arm with its gains follows the plan where the open loop drifts."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scp_arm import Status, preset, solve
from scp_arm.cli import main
from scp_arm.results.export import JOINT_NAMES, replay


@pytest.fixture(scope="module")
def torque_result():
    r = solve(preset("torque", N=30), starts=1)
    assert r.status is Status.OPTIMAL
    return r


@pytest.fixture(scope="module")
def accel_result():
    r = solve(preset("accel"))
    assert r.status is Status.OPTIMAL
    return r


def _read_csv(path):
    text = path.read_text(encoding="utf-8").splitlines()
    comments = [line for line in text if line.startswith("#")]
    header = text[len(comments)].split(",")
    rows = np.array([[float(v) for v in line.split(",")] for line in text[len(comments) + 1:]])
    return comments, header, rows


def _check_stream(result, rows, header):
    t = rows[:, 0]
    assert t[0] == 0.0 and t[-1] == result.T and np.all(np.diff(t) > 0)  # monotone, T included
    assert np.all(np.isin(result.t, t))  # every node time is a row
    grid = np.arange(round(result.T * 500) + 1) / 500  # every i/500 s is a row (a node's where they meet)
    assert np.max(np.min(np.abs(grid[:, None] - t[None, :]), axis=1)) <= 1e-12
    assert len(t) <= len(grid) + result.N + 1
    col = {name: i for i, name in enumerate(header)}
    x = rows[:, [col["q1"], col["q2"], col["qd1"], col["qd2"]]]
    np.testing.assert_allclose(x, result.sample(t), rtol=0, atol=1e-9)  # the exact flow at every row
    arm = result.problem.arm
    qdd, tau = rows[:, [col["qdd1"], col["qdd2"]]], rows[:, [col["tau1"], col["tau2"]]]
    # τ = M(q) q̈ + c + g (+ friction) at every row
    np.testing.assert_allclose(arm.inverse_dynamics(x[:, :2], x[:, 2:], qdd), tau, rtol=0,
                               atol=1e-8 * (1 + np.abs(tau).max()))
    held = result.sample_controls(t)
    np.testing.assert_array_equal(tau if result.problem.control.value == "torque" else qdd, held)


@pytest.mark.parametrize("which", ["torque", "accel"])
def test_the_csv_at_500_hz_is_the_exact_flow_and_its_efforts_the_inverse_dynamics(which, torque_result,
                                                                                  accel_result, tmp_path, capsys):
    result = torque_result if which == "torque" else accel_result
    src, out = tmp_path / "r.json", tmp_path / "r.csv"
    src.write_text(result.to_json(), encoding="utf-8")
    assert main(["export", str(src), "--rate", "500", "--format", "csv", "--out", str(out)]) == 0
    assert "rows (500 Hz and every node" in capsys.readouterr().out
    comments, header, rows = _read_csv(out)
    assert header == ["t", "q1", "q2", "qd1", "qd2", "qdd1", "qdd2", "tau1", "tau2"]
    assert any("units" in c and "N·m" in c for c in comments) and any("shoulder, elbow" in c for c in comments)
    _check_stream(result, rows, header)


def _read_joint_trajectory(d: dict) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A JointTrajectory-shaped reader (ROS 2 field names and types), strict: every point has every field."""
    assert set(d) >= {"header", "joint_names", "points"} and set(d["header"]) == {"stamp", "frame_id"}
    names = d["joint_names"]
    t, q, qd, qdd, eff = [], [], [], [], []
    for p in d["points"]:
        assert set(p) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
        ts = p["time_from_start"]
        assert set(ts) == {"sec", "nanosec"} and isinstance(ts["sec"], int) and isinstance(ts["nanosec"], int)
        assert 0 <= ts["nanosec"] < 1_000_000_000
        t.append(ts["sec"] + 1e-9 * ts["nanosec"])
        for lst, key in ((q, "positions"), (qd, "velocities"), (qdd, "accelerations"), (eff, "effort")):
            assert len(p[key]) == len(names)
            lst.append(p[key])
    return names, np.array(t), np.array(q), np.array(qd), np.array(qdd), np.array(eff)


def test_the_joint_trajectory_round_trips_through_a_ros_shaped_reader(torque_result, tmp_path):
    src, out = tmp_path / "r.json", tmp_path / "jt.json"
    src.write_text(torque_result.to_json(), encoding="utf-8")
    assert main(["export", str(src), "--rate", "250", "--format", "joint-trajectory", "--gains",
                 "--out", str(out)]) == 0
    d = json.loads(out.read_text(encoding="utf-8"))
    names, t, q, _, _, eff = _read_joint_trajectory(d)
    stream = torque_result.export(250, gains=True)
    assert names == list(JOINT_NAMES)
    np.testing.assert_allclose(t, stream.t, atol=1e-9)
    np.testing.assert_array_equal(q, stream.q)
    np.testing.assert_array_equal(eff, stream.tau)
    assert np.asarray(d["feedback"]["K"]).shape == (len(t), 2, 4)
    plain = tmp_path / "plain.json"
    assert main(["export", str(src), "--rate", "250", "--format", "json", "--out", str(plain)]) == 0
    back = json.loads(plain.read_text(encoding="utf-8"))
    np.testing.assert_array_equal(np.asarray(back["qdd"]), stream.qdd)
    assert back["units"]["tau"] == "N·m" and "K" not in back


def test_the_stream_with_gains_replayed_under_a_start_error_follows_the_plan(torque_result, tmp_path):
    stream = torque_result.export(500, gains=True)
    arm = torque_result.problem.arm
    x0 = torque_result.x[0] + np.array([0.01, 0.01, 0.0, 0.0])
    closed = replay(stream, arm, x0)
    opened = replay(stream, arm, x0, feedback=False)
    closed_err = float(np.max(np.abs(closed[-1, :2] - torque_result.x[-1, :2])))
    open_err = float(np.max(np.abs(opened[-1, :2] - torque_result.x[-1, :2])))
    assert closed_err <= 1e-4 < 0.1 < open_err  # measured: 3.3e-8 rad against 29.8 rad open loop
    nominal = replay(stream, arm)  # no error: the held stream is the plan itself
    assert np.max(np.abs(nominal[-1] - torque_result.x[-1])) <= 1e-6


def test_an_accel_motion_is_exported_with_its_feedforward_torques_and_computed_torque_gains(accel_result):
    stream = accel_result.export(400, gains=True)
    assert stream.control == "accel"
    x0 = accel_result.x[0] + np.array([0.01, -0.01, 0.0, 0.0])
    closed = replay(stream, accel_result.problem.arm, x0)
    assert np.max(np.abs(closed[-1, :2] - accel_result.x[-1, :2])) <= 1e-4


@pytest.mark.slow
def test_the_seed_moves_global_optimum_exports_and_replays_within_1e_4(tmp_path):
    r = solve(preset("torque"))  # the default search: J = 1.3731881, the knife-edge swing
    assert r.status is Status.OPTIMAL and r.objective == pytest.approx(1.3731881, abs=1e-6)
    src, out = tmp_path / "r.json", tmp_path / "r.csv"
    src.write_text(r.to_json(), encoding="utf-8")
    assert main(["export", str(src), "--rate", "500", "--gains", "--out", str(out)]) == 0
    _, header, rows = _read_csv(out)
    _check_stream(r, rows, header)
    stream = r.export(500, gains=True)
    x0 = r.x[0] + np.array([0.01, 0.01, 0.0, 0.0])
    closed = replay(stream, r.problem.arm, x0)
    opened = replay(stream, r.problem.arm, x0, feedback=False)
    assert np.max(np.abs(closed[-1, :2] - r.x[-1, :2])) <= 1e-4
    assert np.max(np.abs(opened[-1, :2] - r.x[-1, :2])) > 1.0  # off the knife edge (measured 10.9 rad; closed 6.8e-9)


@pytest.mark.parametrize("args,fragment,code", [
    (["--rate", "0"], "must be a finite number > 0", 2),
    (["--rate", "nan"], "must be a finite number > 0", 2),
    (["--rate", "5"], "at least the grid's rate", 2),
    (["--rate", "500", "--out", "/nonexistent/dir/x.csv"], "does not exist", 2),
])
def test_bad_export_input_is_one_line_and_writes_nothing(torque_result, tmp_path, capsys, args, fragment, code):
    src = tmp_path / "r.json"
    src.write_text(torque_result.to_json(), encoding="utf-8")
    argv = ["export", str(src), *args]
    if "--out" not in args:
        argv += ["--out", str(tmp_path / "x.csv")]
    assert main(argv) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]
    assert not (tmp_path / "x.csv").exists()


def test_an_infeasible_or_demoted_result_is_not_exported(tmp_path, capsys):
    infeasible = solve(preset("ee-pose"))
    src = tmp_path / "inf.json"
    src.write_text(infeasible.to_json(), encoding="utf-8")
    assert main(["export", str(src), "--rate", "500", "--out", str(tmp_path / "x.csv")]) == 2
    assert "must be optimal to be exported" in capsys.readouterr().err
    d = json.loads(solve(preset("torque", N=20), starts=1).to_json())
    d["objective"] *= 0.5  # claims a better motion than its controls give
    src.write_text(json.dumps(d), encoding="utf-8")
    assert main(["export", str(src), "--rate", "500", "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "must be optimal" in err and "re-checked" in err
    assert not (tmp_path / "x.csv").exists()
    assert math.isnan(float("nan"))
