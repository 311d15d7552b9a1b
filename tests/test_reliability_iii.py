"""The third hostile probe's defects (issue 44), each as a test: sweep pieces that are JSON but not
rows, numbers accepted one way everywhere, an API guess of NaN, bounded work (an estimate before a
solve, a time budget in the simulator) and the violation between the nodes on the summary line."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from scp_arm import Arm, InvalidParameterError, JointBC, SCPSettings, preset, simulate, solve
from scp_arm.errors import WorkLimitError
from scp_arm.problem.work import MAX_BYTES, MAX_SECONDS, check_work, estimate_work


def _cli(args: list[str], cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scp_arm.cli", *args], capture_output=True, text=True, cwd=cwd,
                          check=False)


@pytest.mark.parametrize("content", ["{}", "[]", "null", '{"row": {"key": 3}, "timing": null}', "not json {"])
def test_a_sweep_piece_that_is_not_a_row_is_refused_like_an_unreadable_one(tmp_path, content):
    pytest.importorskip("pyarrow")
    from scp_arm.outputs.sweep import ROWS_DIR, SweepPoint, run_sweep

    points = [SweepPoint({"T": t}, preset("accel", N=10, T=t)) for t in (1.5, 2.0)]
    run_sweep(points, tmp_path / "sw", jobs=1)
    (tmp_path / "sw" / "results.parquet").unlink()  # an unfinished run: its pieces are what it resumes from
    rows = tmp_path / "sw" / ROWS_DIR
    rows.mkdir(exist_ok=True)
    (rows / "bad.json").write_text(content, encoding="utf-8")
    with pytest.raises(OSError, match="--restart") as err:
        run_sweep(points, tmp_path / "sw", jobs=1)
    assert "bad.json" in str(err.value) and "\n" not in str(err.value)
    assert (rows / "bad.json").read_text(encoding="utf-8") == content  # never overwritten


def test_the_cli_resuming_on_a_piece_that_is_not_a_row_exits_4_in_one_line(tmp_path):
    pytest.importorskip("pyarrow")
    args = ["sweep", "accel", "--vary", "T=1.5,2.0", "--N", "10", "--jobs", "1", "--out", "sw"]
    assert _cli(args, tmp_path).returncode == 0
    (tmp_path / "sw" / "results.parquet").unlink()
    (tmp_path / "sw" / ".rows").mkdir(exist_ok=True)
    (tmp_path / "sw" / ".rows" / "bad.json").write_text("{}", encoding="utf-8")
    r = _cli(args, tmp_path)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 4 and len(err) == 1 and "bad.json" in err[0] and "--restart" in err[0], r.stderr


def test_numpy_integers_are_integers_and_strings_are_not_numbers():
    p = preset("torque", N=np.int64(12))
    r = solve(p, starts=np.int64(1), jobs=np.int32(1))
    assert r.N == 12
    assert SCPSettings(max_iterations=np.int64(50)).max_iterations == 50
    assert type(SCPSettings(max_iterations=np.int64(50)).max_iterations) is int


def test_strings_are_refused_for_every_numeric_parameter_alike():
    with pytest.raises(InvalidParameterError, match="given a str"):
        JointBC(("0.1", 0.5))
    with pytest.raises(InvalidParameterError, match="finite number"):
        Arm(m1="3")
    with pytest.raises(InvalidParameterError, match="finite number"):
        preset("torque", T="2")
    with pytest.raises(InvalidParameterError, match="integer"):
        preset("torque", N="20")
    with pytest.raises(InvalidParameterError, match="given a str"):
        solve(preset("torque", N=10), starts="1")
    with pytest.raises(InvalidParameterError, match="given a float"):
        solve(preset("torque", N=10), starts=1.0)


def test_an_api_guess_of_nan_is_refused_as_the_cli_refuses_it():
    p = preset("torque", N=10)
    x, u = np.zeros((11, 4)), np.full((10, 2), np.nan)
    with pytest.raises(InvalidParameterError, match="guess"):
        solve(p, guess=(x, u))


def test_the_work_estimate_refuses_a_search_of_a_hundred_thousand_intervals(tmp_path):
    big = preset("torque", N=100_000)
    est = estimate_work(big)
    assert est.memory_bytes > MAX_BYTES or est.seconds > MAX_SECONDS
    with pytest.raises(WorkLimitError, match="--force"):
        solve(big)
    r = _cli(["solve", "torque", "--N", "100000"], tmp_path)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and "N = 100000" in err[0] and "--force" in err[0]
    # within the limits nothing is said: the seed move, and a convex problem of any size
    assert check_work(preset("torque")).seconds < 60
    assert check_work(preset("accel", N=100_000)).seconds < 10


def test_a_simulation_past_its_time_budget_ends_with_a_reason():
    r = solve(preset("torque", N=20), starts=1)
    from dataclasses import replace

    absurd = replace(r, u=np.full((4, 2), 1e12))
    with pytest.raises(WorkLimitError, match="time budget"):
        simulate(absurd, time_budget_s=0.05)


def test_the_summary_line_shows_the_violation_between_the_nodes():
    r = solve(preset("torque", N=30), starts=1)
    v = r.verification
    assert v.max_refined_violation > 1e-3  # the seed's straight line crosses θ2's limit between coarse nodes
    assert f"violation {v.max_constraint_violation:.2e} (between nodes {v.max_refined_violation:.2e})" in r.summary()
    quick = solve(preset("torque", N=30), starts=1, verify_continuous=False)
    assert "between nodes" not in quick.summary() and math.isnan(quick.verification.max_refined_violation)
