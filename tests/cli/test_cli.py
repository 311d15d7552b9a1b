"""The scp-arm command line: JSON contract, exit codes, bad input, files."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from scp_arm.cli import main

KEYS = {"problem", "status", "objective", "T", "N", "t", "x", "u", "iterations", "solve_time_s", "verification"}


def test_solve_accel_json_to_stdout(capsys):
    assert main(["solve", "accel", "--N", "50", "--json", "-"]) == 0
    out = capsys.readouterr()
    data = json.loads(out.out)
    assert KEYS <= set(data)
    assert {"max_dynamics_defect", "max_constraint_violation"} <= set(data["verification"])
    assert data["status"] == "optimal" and data["N"] == 50 and data["problem"] == "accel"
    assert len(data["x"]) == 51 and len(data["x"][0]) == 4 and len(data["u"]) == 50 and len(data["u"][0]) == 2
    assert data["objective"] == pytest.approx(12 * (0.81 + 1.96) / 16 * 2500 / 2499, rel=1e-8)
    assert "accel: optimal" in out.err  # the summary goes to stderr when stdout carries JSON


def test_solve_writes_json_and_plot_files(tmp_path, capsys):
    js, png = tmp_path / "r.json", tmp_path / "sub" / "fig.png"
    png.parent.mkdir()  # an output's folder must exist (it is not created silently)
    rc = main(["solve", "accel", "--N", "30", "--T", "3", "--theta0", "0", "0", "--thetaf", "1", "1",
               "--json", str(js), "--plot", str(png), "--solver", "osqp"])
    assert rc == 0
    data = json.loads(js.read_text())
    assert data["solver"] == "osqp" and data["T"] == 3.0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["fig.png", "r.json", "sub"]  # no temp files left
    assert "J = " in capsys.readouterr().out


def test_infeasible_exits_1_with_reason(tmp_path, capsys):
    rc = main(["solve", "accel", "--N", "11", "--T", str(2 * (1.4 / 2.0) ** 0.5), "--amax", "2",
               "--json", str(tmp_path / "r.json")])
    assert rc == 1
    assert "infeasible" in capsys.readouterr().err
    assert json.loads((tmp_path / "r.json").read_text())["status"] == "infeasible"


@pytest.mark.parametrize("args,needle", [
    (["--N", "1"], "N = 1"), (["--T", "0"], "T = 0"), (["--T", "nan"], "T = nan"),
    (["--m1", "-3"], "m1 = -3"), (["--l2", "0"], "l2 = 0"), (["--amax", "1"], "needs T >= "),
    (["--thetaf", "1", "3.1"], "thetaf"), (["--amax", "1", "2", "3"], "--amax"),
    (["--theta2-margin", "-1"], "theta2_margin"), (["--N", "abc"], "--N"), (["--solver", "ipopt"], "--solver"),
    (["--posef", "1"], "--posef"),
])
def test_bad_input_exits_2_with_one_line(args, needle, tmp_path, capsys):
    js = tmp_path / "never.json"
    try:
        rc = main(["solve", "accel", *args, "--json", str(js)])
    except SystemExit as ex:  # argparse's own errors (type and choice checks)
        rc = ex.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0]
    assert not js.exists()


def test_console_script_bad_input_has_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "scp_arm.cli", "solve", "accel", "--m2", "nan"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "scp-arm: error: m2 = nan is invalid: must be a finite number in [1e-06, 1e+06] [kg]"
    assert proc.stdout == ""


@pytest.mark.slow
@pytest.mark.peer
def test_bench_runs_at_a_tiny_size(tmp_path, capsys, monkeypatch):
    pytest.importorskip("casadi")
    # the benchmark command must not rot: one repetition at N = 10 (no timing is asserted)
    monkeypatch.setattr("scp_arm.outputs.bench.PROCESS_REPS", 1)  # the cli row's floor of repetitions too
    assert main(["bench", "--N", "10", "--reps", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for row in ("accel", "torque", "torque-sqp", "torque-fatrop", "time", "time-scp", "ee-pose", "ee-pose-1",
                "ee-pose-1-serial", "cli"):
        assert f"| {row} | 10 |" in out
    assert "| cli | 10 |" in out and "| bare imports (numpy, scipy, clarabel) |" in out
    assert (tmp_path / "bench.md").exists() and (tmp_path / "bench_scaling.png").exists()
    rows = {r["preset"]: r for r in json.loads((tmp_path / "bench.json").read_text())}
    assert rows["torque-fatrop"]["peer"] == "fatrop" and rows["torque-sqp"]["peer"] == "sqpmethod"
    assert all(math.isfinite(rows[r]["peer_objective"]) for r in ("torque", "torque-sqp", "torque-fatrop"))
    assert rows["cli"]["ours_objective"] == pytest.approx(rows["torque"]["ours_objective"], rel=1e-12)  # one solve
    assert rows["ee-pose-1-serial"]["ours_objective"] == rows["ee-pose-1"]["ours_objective"]  # the same answer


def test_bench_rows_run_at_their_own_grids_unless_grids_are_named(monkeypatch):
    import scp_arm.outputs.bench as bench

    seen: list[tuple[str, int]] = []
    monkeypatch.setattr(bench, "_measure", lambda name, n, reps: seen.append((name, n)))
    bench.run_bench(presets=("torque", "torque-search"))
    assert seen == [("torque", n) for n in bench.DEFAULT_NS] + [("torque-search", 60), ("torque-search", 100)]
    seen.clear()
    bench.run_bench((10,), presets=("torque", "torque-search"))
    assert seen == [("torque", 10), ("torque-search", 10)]


def test_bench_bad_input(capsys):
    assert main(["bench", "--N", "1"]) == 2
    assert "N >= 2" in capsys.readouterr().err


def test_torque_limit_unmet_from_the_straight_line_exits_3(capsys):
    assert main(["solve", "torque", "--N", "40", "--tau-max", "5", "--starts", "1"]) == 3
    err = capsys.readouterr().err
    assert "max_iterations" in err or "solver_error" in err

def test_verbose_cli_prints_one_line_per_iteration(tmp_path, capsys):
    png, conv = tmp_path / "t.png", tmp_path / "c.png"
    rc = main(["solve", "torque", "--N", "30", "--starts", "1", "--verbose", "--plot", str(png),
               "--convergence-plot", str(conv)])
    assert rc == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()[:3].strip().isdigit() and " J " in ln]
    assert len(lines) >= 2 and "radius" in lines[0]
    assert png.stat().st_size > 10_000 and conv.stat().st_size > 10_000


def test_unreachable_position_exits_1(capsys):
    assert main(["solve", "ee-pose", "--posef", "1.0", "0.6"]) == 1
    assert "outside the workspace" in capsys.readouterr().err

def test_cli_q5_exits_1_with_the_reason_and_json(tmp_path, capsys):
    js = tmp_path / "q5.json"
    assert main(["solve", "ee-pose", "--json", str(js)]) == 1
    assert "reachable yaws are 1.8653" in capsys.readouterr().err
    data = json.loads(js.read_text())
    assert data["status"] == "infeasible" and data["branches"] == [] and "infeasibility" in data


def test_torque_time_preset_needs_a_limit_on_the_cli(capsys):
    assert main(["solve", "time", "--control", "torque"]) == 2
    assert "tau_max" in capsys.readouterr().err


@pytest.mark.slow
def test_report_command_regenerates_the_folder(tmp_path, capsys):
    out = tmp_path / "rep"
    out.mkdir()
    (out / ".scp-arm-report").write_text("a previous report:\n- fig_old.png\n- global_search_study.md\n"
                                         "- global_search_study_seed2.md\n- resolved_study.md\n")
    (out / "fig_old.png").write_text("old")  # a file of the previous report (its manifest lists it)
    (out / "global_search_study.md").write_text("# the study's table")  # a slow command's output: kept
    (out / "global_search_study_seed2.md").write_text("# more moves")
    (out / "resolved_study.md").write_text("# the resolved study\n\n<!-- run 2026-12-20 -->\n")
    assert main(["report", "--out", str(out), "--N", "16", "--no-gif"]) == 0
    assert (out / "resolved_study.md").read_text() == "# the resolved study\n\n<!-- run 2026-12-20 -->\n"
    assert "[resolved_study.md](resolved_study.md)" in (out / "report.md").read_text()
    assert "(carried over: made by `python analysis/resolved_study.py --out report`, last run 2026-12-20)" \
        in (out / "report.md").read_text()
    assert (out / "global_search_study.md").read_text() == "# the study's table"
    assert (out / "global_search_study_seed2.md").read_text() == "# more moves"
    assert "[global_search_study.md](global_search_study.md) (and 30 more per seed: " \
           "[global_search_study_seed2.md](global_search_study_seed2.md))" in (out / "report.md").read_text()
    names = {p.name for p in out.iterdir()}
    assert "fig_old.png" not in names  # regenerated from nothing
    assert {"report.md", "results.json", "fig_accel.png", "fig_feasible_region.png", "fig_pose_analysis.png"} <= names
    text = (out / "report.md").read_text()
    assert "Mistakes in the seed report" in text and "NOT convex" in text and "0.7483314" in text
    data = json.loads((out / "results.json").read_text())
    assert data["ee-pose"]["status"] == "infeasible" and data["accel"]["status"] == "optimal"
    assert data["convexity"]["accel"]["convex"] is True and data["convexity"]["torque"]["convex"] is False
    assert not any(p.name.startswith(".rep.scp-arm-") for p in tmp_path.iterdir())  # no temporary folder left
    # following the motion (issue 35): the five cases, the 100 trials of both motions, the figure
    assert "## Following the motion" in text and "![the best motion" in text and "fig_following.png" in names
    follow = data["following"]
    assert [c["case"] for c in follow["named"]][:2] == ["nominal", "start 0.01 rad off in both joints"]
    assert len(follow["trials_best"]) == len(follow["trials_straight"]) == 100
    assert follow["named"][0]["closed_loop_final_error"] < 1e-6 < follow["named"][1]["open_loop_final_error"]



def test_version(capsys):
    import scp_arm

    with pytest.raises(SystemExit) as ex:
        main(["--version"])
    assert ex.value.code == 0
    assert capsys.readouterr().out.strip() == f"scp-arm {scp_arm.__version__}"


@pytest.mark.parametrize("kind", ["folder with other files", "file", "cwd"])
def test_report_never_replaces_what_is_not_a_report(kind, tmp_path, capsys, monkeypatch):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    target = {"folder with other files": str(mine), "file": str(mine / "thesis.tex"), "cwd": "."}[kind]
    monkeypatch.chdir(mine)
    assert main(["report", "--out", target, "--N", "10", "--no-gif"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "Traceback" not in err[0]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["mine", "thesis.tex"]  # untouched, no debris
    assert (mine / "thesis.tex").read_text() == "precious"


@pytest.mark.parametrize("flag,name,needle", [
    ("--plot", "p.xyz", "must end in one of"), ("--plot", "DIR", "not a folder"), ("--json", "DIR", "not a folder"),
    ("--json", "missing/x.json", "does not exist"), ("--json", "", "not a folder"),
    ("--convergence-plot", "c.txt", "must end in one of"),
])
def test_output_paths_are_checked_before_the_solve(flag, name, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "DIR").mkdir()
    assert main(["solve", "accel", "--N", "10", flag, name, "--json" if flag != "--json" else "--plot",
                 "r.json" if flag != "--json" else "p.png"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and flag in err[0]
    assert captured.out == ""  # refused before solving: no summary
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DIR"]  # nothing written, nothing created


@pytest.mark.slow
def test_ctrl_c_during_the_search_exits_130_with_one_line(tmp_path):
    import signal
    import time

    js = tmp_path / "r.json"
    # a search of seconds (both IK branches; the torque move's search is over in 0.5 s after the fork)
    # a test run started in the background by a non-interactive shell inherits SIGINT ignored (POSIX),
    # and Python keeps an ignored SIGINT ignored: give the run the default disposition, as a terminal would
    proc = subprocess.Popen([sys.executable, "-m", "scp_arm.cli", "solve", "ee-pose", "--posef", "0.4", "0.4",
                             "--N", "100", "--jobs", "2", "--json", str(js)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    from pathlib import Path

    def workers() -> int:  # forked worker processes of the run (Linux /proc)
        return sum(len(t.read_text().split()) for t in Path(f"/proc/{proc.pid}/task").glob("*/children"))

    deadline = time.monotonic() + 60.0
    while workers() == 0 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # imports take 1 s on an idle machine, several under load
    time.sleep(0.5)  # the search under way on the workers
    assert proc.poll() is None, "the run ended before the search started"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert err.strip() == "scp-arm: interrupted" and out == ""
    assert not js.exists() and list(tmp_path.iterdir()) == []


def test_the_console_script_exits_with_mains_status_after_freezing_the_heap(monkeypatch):
    import gc

    import scp_arm.cli as cli

    frozen = []
    monkeypatch.setattr(gc, "freeze", lambda: frozen.append(True))  # (not this test process's heap)
    monkeypatch.setattr(cli, "main", lambda argv=None: 3)
    with pytest.raises(SystemExit) as exc:
        cli.run()
    assert exc.value.code == 3 and len(frozen) == 2


def test_the_console_script_process_writes_its_whole_json(tmp_path):
    # the exit skips the last collections: everything printed and written is still complete
    js = tmp_path / "r.json"
    proc = subprocess.run([sys.executable, "-m", "scp_arm.cli", "solve", "torque", "--starts", "1", "--N", "20",
                           "--json", str(js)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(js.read_text())["status"] == "optimal"
    assert proc.stdout.startswith("torque: optimal")
