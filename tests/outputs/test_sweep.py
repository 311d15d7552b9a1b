"""Sweeps, solve_many and the time–energy front: the same rows on any workers, equal to single
solves, resumable after a crash, and folders that are not a sweep's are never touched."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from scp_arm import InvalidParameterError, JointBC, preset, solve, solve_many
from scp_arm.cli import main
from scp_arm.outputs.sweep import ROWS_DIR, SweepPoint, read_rows, run_sweep

pytest.importorskip("pyarrow")

DONE_WHEN = ["sweep", "torque", "--vary", "T=1.5,2.0", "--vary", "N=30,40", "--starts", "1", "--no-progress"]


def _single(row: dict) -> object:
    return solve(preset("torque", N=row["N"], T=row["vary_T"]), starts=1)


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "sweep"
    assert main([*DONE_WHEN, "--jobs", "2", "--out", str(out)]) == 0
    return out


def test_sweep_rows_are_verified_and_equal_single_solves(local_sweep: Path) -> None:
    rows = read_rows(local_sweep / "results.parquet")
    assert [(r["vary_T"], r["vary_N"]) for r in rows] == [(1.5, 30), (1.5, 40), (2.0, 30), (2.0, 40)]
    for r in rows:
        assert r["status"] == "optimal" and r["verified"]
        assert r["max_dynamics_defect"] <= 1e-8 and r["max_constraint_violation"] <= 1e-8
        single = _single(r)
        assert r["objective"] == single.objective  # the same computation, to the last bit
        assert np.array_equal(np.array(r["x"]), single.x) and np.array_equal(np.array(r["u"]), single.u)
        assert r["T"] == r["vary_T"] and r["N"] == r["vary_N"] == len(r["u"]) == len(r["x"]) - 1
        assert json.loads(r["problem"])["N"] == r["N"]
    assert (local_sweep / "summary.png").stat().st_size > 1000
    import pyarrow.parquet as pq

    names = pq.read_schema(local_sweep / "results.parquet").names  # a reader's order: what varied, then the answer
    assert names[:6] == ["row", "vary_T", "vary_N", "status", "objective", "T"] and names[-3:] == ["t", "x", "u"]
    assert not (local_sweep / ROWS_DIR).exists()  # the pieces are merged and removed
    timings = read_rows(local_sweep / "timings.parquet")
    assert [t["row"] for t in timings] == [0, 1, 2, 3] and all(t["solve_time_s"] > 0 for t in timings)


def test_dask_sweep_writes_the_same_file(local_sweep: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        assert main([*DONE_WHEN, "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "d")]) == 0
    import pyarrow.parquet as pq

    assert pq.read_table(tmp_path / "d" / "results.parquet").equals(pq.read_table(local_sweep / "results.parquet"))
    assert (tmp_path / "d" / "results.parquet").read_bytes() == (local_sweep / "results.parquet").read_bytes()


def test_solve_many_equals_single_solves_in_order() -> None:
    problems = [preset("accel", N=20), preset("torque", N=20, T=1.8), preset("torque", N=24)]
    many = solve_many(problems, jobs=2, starts=1)
    for p, r in zip(problems, many):
        single = solve(p, starts=1)
        assert r.problem == single.problem and r.objective == single.objective and np.array_equal(r.x, single.x)
        assert r.problem.replace(substeps=p.substeps) == p  # the problem given, on the grid it was resolved on


def _points(n: int) -> list[SweepPoint]:
    return [SweepPoint({"T": T}, preset("torque", N=20, T=T)) for T in np.linspace(1.6, 2.4, n)]


def test_interrupted_sweep_resumes_without_recomputing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import scp_arm.outputs.sweep as sw

    real, calls = sw._solve_one, []

    def flaky(task: object) -> object:
        calls.append(task)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task)  # type: ignore[arg-type]

    monkeypatch.setattr(sw, "_solve_one", flaky)
    out = tmp_path / "s"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(_points(5), out, jobs=1, solve_options={"starts": 1})
    assert len(list((out / ROWS_DIR).glob("*.json"))) == 2 and not (out / "results.parquet").exists()
    monkeypatch.setattr(sw, "_solve_one", real)
    again = run_sweep(_points(5), out, jobs=1, solve_options={"starts": 1})
    assert (again.solved, again.reused) == (3, 2)
    fresh = run_sweep(_points(5), tmp_path / "fresh", jobs=1, solve_options={"starts": 1})
    assert again.rows == fresh.rows
    assert run_sweep(_points(5), out, jobs=1, solve_options={"starts": 1}).solved == 0  # finished: nothing to do


def test_killed_sweep_process_resumes(tmp_path: Path) -> None:
    out = tmp_path / "k"
    cmd = [sys.executable, "-m", "scp_arm.cli", "sweep", "torque", "--N", "30", "--starts", "1", "--jobs", "1",
           "--vary", "T=1.5,1.7,1.9,2.1,2.3,2.5,2.7,2.9", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / ROWS_DIR).is_dir() and len(list((out / ROWS_DIR).glob("*.json"))) >= 2:
            break
        time.sleep(0.01)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    saved = len(list((out / ROWS_DIR).glob("*.json"))) if (out / ROWS_DIR).is_dir() else 8
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"({8 - saved} solved now, {saved} found saved)" in done.stdout
    rows = read_rows(out / "results.parquet")
    assert [r["vary_T"] for r in rows] == [1.5, 1.7, 1.9, 2.1, 2.3, 2.5, 2.7, 2.9]
    assert all(r["status"] == "optimal" for r in rows)
    assert not list(out.glob(".*.parquet*"))  # no temporary files left


def test_sweep_refuses_folders_that_are_not_its_own(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    assert main(["sweep", "accel", "--vary", "T=1,2", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "other files" in capsys.readouterr().err and (tmp_path / "keep.txt").read_text() == "mine"
    out = tmp_path / "s"
    assert main(["sweep", "accel", "--N", "10", "--vary", "T=1,2", "--out", str(out), "--no-progress"]) == 0
    assert main(["sweep", "accel", "--N", "10", "--vary", "T=1,3", "--out", str(out), "--no-progress"]) == 2
    assert "different sweep" in capsys.readouterr().err
    assert [r["vary_T"] for r in read_rows(out / "results.parquet")] == [1.0, 2.0]


def _exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return int(exc.code or 0)


@pytest.mark.parametrize(("vary", "message"), [
    ("T", "NAME=V1,V2"), ("speed=1,2", "must be one of"), ("T=1,,2", "comma-separated"),
    ("T=-1,2", "T = -1 is invalid"), ("theta0=0.1,0.2", "expected 2 arguments"), ("ground=maybe", "yes or no")])
def test_bad_vary_is_exit_2(vary: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _exit_code(["sweep", "accel", "--vary", vary, "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing written before the points are valid


def test_vary_takes_pairs_and_the_ground(tmp_path: Path) -> None:
    out = tmp_path / "p"
    assert main(["sweep", "torque", "--N", "20", "--starts", "1", "--jobs", "1", "--no-progress", "--out", str(out),
                 "--vary", "theta0=0.1:0.5,0.3:0.6", "--vary", "ground=no,yes"]) == 0
    rows = read_rows(out / "results.parquet")
    assert [(r["vary_theta0"], r["vary_ground"]) for r in rows] == [
        ([0.1, 0.5], False), ([0.1, 0.5], True), ([0.3, 0.6], False), ([0.3, 0.6], True)]
    assert [json.loads(r["problem"])["constraints"]["ground"] for r in rows] == [False, True, False, True]
    single = solve(preset("torque", N=20, start=JointBC((0.3, 0.6), label="theta0")), starts=1)
    assert rows[2]["objective"] == single.objective


def test_pareto_accel_starts_at_the_certified_minimum_time(tmp_path: Path) -> None:
    assert main(["pareto", "accel", "--amax", "10", "--points", "6", "--out", str(tmp_path)]) == 0
    lines = (tmp_path / "pareto.csv").read_text().splitlines()[1:]
    T = [float(line.split(",")[0]) for line in lines]
    J = [float(line.split(",")[1]) for line in lines]
    # rest to rest under |θ̈| ≤ 10: T* = 2√(|Δθ|/amax) for the joint that moves most (Δθ2 = 1.4 rad)
    assert T[0] == pytest.approx(2 * math.sqrt(1.4 / 10), abs=1e-9)
    assert T[-1] == pytest.approx(2.0)
    assert all(a > b for a, b in itertools.pairwise(J))  # more time, less energy
    p = preset("accel")
    assert J[-1] == pytest.approx(solve(p.replace(constraints=p.constraints.__class__(
        theta2_margin=p.constraints.theta2_margin, amax=(10.0, 10.0)))).objective, rel=1e-12)
    text = (tmp_path / "pareto.md").read_text()
    assert "certified globally minimal" in text and (tmp_path / "pareto.png").stat().st_size > 1000


def test_pareto_without_a_limit_takes_the_documented_one(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from scp_arm import pareto_front
    from scp_arm.cli.parser import PARETO_DEFAULT_LIMITS

    with pytest.raises(InvalidParameterError, match="--tau-max = None is invalid: the front needs a limit"):
        pareto_front(preset("torque", N=16))  # the API says what to give ...
    assert main(["pareto", "accel", "--N", "16", "--points", "2", "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err  # ... the command takes the documented default and says so
    assert f"no limit given: --amax {PARETO_DEFAULT_LIMITS['accel']:g} (the default" in err
    assert "0.7483314774" in (tmp_path / "a" / "pareto.md").read_text()  # T* of |θ̈| <= 10


def test_pareto_torque_continuation(tmp_path: Path) -> None:
    from scp_arm import pareto_front
    from scp_arm.problem.definition import Constraints

    front = pareto_front(preset("torque", N=30, constraints=Constraints(tau_max=(40.0, 15.0))), points=4,
                         starts=1)
    assert all(p.verified for p in front.points) and not front.t_min_certified
    assert all(p.optimality.startswith("local (continuation from T = ") for p in front.points)
    J = [p.objective for p in front.points]
    assert all(a > b for a, b in itertools.pairwise(J))
    assert front.points[0].T == front.t_min


@pytest.mark.slow
def test_pareto_torque_is_built_on_the_search() -> None:
    # issue 34: J at the problem's own T is solve()'s, and towards T* each point is the lower of
    # continuation and the search (here continuation alone would stay in a 10 % dearer basin at 0.94 s)
    from scp_arm import Constraints, pareto_front, solve

    problem = preset("torque", N=50, constraints=Constraints(tau_max=30.0))
    front = pareto_front(problem, points=5)
    assert front.points[-1].T == problem.T and front.points[-1].objective == solve(problem).objective
    last = front.points[-1].optimality
    assert last.startswith("local (best of ") and "search at this T" in last
    assert front.points[2].objective == pytest.approx(253.354, rel=1e-4)
