"""Accuracy on request (--flow-tol), warm starts from a previous result (--guess), the warning."""

from __future__ import annotations

import json

import pytest

from scp_arm import InvalidParameterError, preset, solve
from scp_arm.cli import main


def test_flow_tol_refines_the_substeps_until_the_flow_defect_is_below_it() -> None:
    coarse = solve(preset("torque", N=40), starts=1)
    assert coarse.verification.max_flow_defect > 1e-3  # one RK4 step per interval: coarse here
    fine = solve(preset("torque", N=40), starts=1, flow_tol=1e-6)
    assert fine.verification.max_flow_defect <= 1e-6 and fine.verification.passed
    assert fine.problem.substeps == 16 and "refined to 16 RK4 substeps" in fine.optimality
    assert fine.verification.open_loop_drift < 1e-3 < coarse.verification.open_loop_drift
    assert fine.objective == pytest.approx(coarse.objective, rel=1e-2)  # the same motion, better integrated
    with pytest.raises(InvalidParameterError):
        solve(preset("accel"), flow_tol=1e-6)  # exact ZOH: nothing to refine
    with pytest.raises(InvalidParameterError):
        solve(preset("torque"), flow_tol=0.0)


def test_guess_from_a_previous_result(tmp_path, capsys) -> None:
    first = tmp_path / "a.json"
    assert main(["solve", "torque", "--N", "40", "--starts", "1", "--json", str(first)]) == 0
    assert "--flow-tol" in capsys.readouterr().err  # the warning names the flag
    d = json.loads(first.read_text())
    again = tmp_path / "b.json"
    assert main(["solve", "torque", "--N", "40", "--guess", str(first), "--json", str(again)]) == 0
    e = json.loads(again.read_text())
    assert e["objective"] == pytest.approx(d["objective"], rel=1e-12) and e["iterations"] <= 2  # already there
    finer = tmp_path / "c.json"
    assert main(["solve", "torque", "--N", "60", "--guess", str(first), "--json", str(finer)]) == 0
    assert json.loads(finer.read_text())["N"] == 60
    assert main(["solve", "accel", "--guess", str(first)]) == 2  # the wrong control mode
    (tmp_path / "bad.json").write_text("{}")
    assert main(["solve", "torque", "--guess", str(tmp_path / "bad.json")]) == 2
