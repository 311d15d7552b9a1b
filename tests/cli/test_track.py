"""``scp-arm track RESULT.json``: the table of open- and closed-loop runs, its exit status, its
JSON and figure, and bad input refused in one line (issue 35)."""

from __future__ import annotations

import json

import pytest

from scp_arm import preset, solve
from scp_arm.cli import main


@pytest.fixture(scope="module")
def result_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("track") / "r.json"
    path.write_text(solve(preset("torque", N=20), starts=1).to_json())
    return path


def test_track_prints_the_cases_and_exits_0_when_the_closed_loop_arrives(result_file, tmp_path, capsys):
    out_json, png = tmp_path / "t.json", tmp_path / "t.png"
    code = main(["track", str(result_file), "--mass-error", "m2=0.01", "--x0-error", "0.01", "--trials", "2",
                 "--jobs", "1", "--json", str(out_json), "--plot", str(png)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "| nominal |" in text and "| m2 +1 %, start +0.01 rad |" in text and "2 random trials" in text
    d = json.loads(out_json.read_text())
    assert d["arrived"] and len(d["cases"]) == 4 and d["cases"][0]["name"] == "nominal"
    assert d["cases"][0]["closed_loop"]["final_error"] < 1e-6 < d["cases"][1]["open_loop"]["final_error"]
    assert png.stat().st_size > 10_000


def test_track_exits_3_when_a_closed_loop_run_misses_the_tolerance(result_file, capsys):
    assert main(["track", str(result_file), "--mass-error", "m2=0.2", "--tol", "1e-9", "--jobs", "1"]) == 3
    assert "in 0 of 2 runs (exit 3)" in capsys.readouterr().out


@pytest.mark.parametrize(("args", "match"), [
    (["--mass-error", "m3=0.1"], "--mass-error = 'm3=0.1' is invalid: takes NAME=E with NAME one of m1, m2"),
    (["--mass-error", "m2=0.1", "--mass-error", "m2=0.2"], "is given twice"),
    (["--x0-error", "-0.1"], "--x0-error = -0.1 is invalid"),
    (["--tol", "0"], "--tol = 0 is invalid: must be a finite number > 0"),
    (["--Q", "1", "1", "1", "-1"], "Q = 'smallest eigenvalue -1' is invalid"),
])
def test_track_refuses_bad_input_in_one_line(result_file, capsys, args, match):
    assert main(["track", str(result_file), "--jobs", "1", *args]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1


def test_track_refuses_a_result_that_is_not_optimal(result_file, tmp_path, capsys):
    d = json.loads(result_file.read_text())
    d["status"] = "max_iterations"
    bad = tmp_path / "stopped.json"
    bad.write_text(json.dumps(d))
    assert main(["track", str(bad)]) == 2
    assert "must be optimal to be tracked" in capsys.readouterr().err
    assert main(["track", str(tmp_path)]) == 2
