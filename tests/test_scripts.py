"""Every script under analysis/ and benchmarks/ runs (smoke, at small sizes, in a temporary folder)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run(script: str, *args: str, cwd: Path) -> str:
    proc = subprocess.run([sys.executable, str(ROOT / script), *args], cwd=cwd, capture_output=True, text=True,
                          check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_convexity_figures_script_writes_both_figures(tmp_path):
    out = run("analysis/convexity_figures.py", "--out", str(tmp_path / "figs"), "--N", "20", cwd=tmp_path)
    for name in ("fig_feasible_region.png", "fig_pose_analysis.png"):
        assert (tmp_path / "figs" / name).read_bytes()[:4] == b"\x89PNG"
    assert "time: NOT convex" in out and "< 0 at their midpoint" in out
    assert "misses the nearest by 0.0653 rad" in out  # the IK proof of the ee-pose infeasibility
    assert {p.name for p in tmp_path.iterdir()} == {"figs"}  # nothing else written


def test_subproblem_benchmark_runs(tmp_path):
    out = run("benchmarks/bench_subproblem.py", "10", cwd=tmp_path)
    assert "direct Clarabel, N=10" in out and "CVXPY DPP + Clarabel, N=10" in out


@pytest.mark.peer
def test_torque_benchmark_runs(tmp_path):
    pytest.importorskip("casadi")
    out = run("benchmarks/bench_torque.py", "1", "20", cwd=tmp_path)
    row = next(line for line in out.splitlines() if line.startswith("| 20 |"))
    j_ours, j_ipopt = (float(c) for c in row.split("|")[2:4])
    assert j_ours == pytest.approx(j_ipopt, rel=1e-6)  # the same optimum from the same guess


def test_peer_benchmark_runs(tmp_path):
    pytest.importorskip("casadi")
    out = run("benchmarks/bench_peers.py", "1", "20", cwd=tmp_path)
    row = next(line for line in out.splitlines() if line.startswith("| 20 |"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    j_ours, j_ipopt = float(cells[3]), float(cells[6])
    assert j_ours == pytest.approx(j_ipopt, rel=1e-6)  # the same optimum from the same guess at N = 20
    assert len(cells) == 16  # and cells for the SQP (it diverges here: "failed (...)") and FATROP
    assert float(cells[12]) == pytest.approx(j_ours, rel=1e-6)  # FATROP: the same optimum


@pytest.mark.slow
@pytest.mark.peer
def test_global_search_study_script_runs(tmp_path):
    pytest.importorskip("casadi")
    run("analysis/global_search_study.py", "--out", str(tmp_path), "--per-group", "1", "--peer-starts", "2",
        "--starts", "2", cwd=tmp_path)
    text = (tmp_path / "global_search_study.md").read_text()
    for group in ("default arm", "ground", "other arm", "all"):
        assert f"| {group} | " in text
    import json

    rows = json.loads((tmp_path / "global_search_study.json").read_text())
    assert len(rows) == 3 and all(r["best"] <= min(r["ours"], r["ipopt"], r["single"]) for r in rows)


@pytest.mark.slow
@pytest.mark.peer
def test_resolved_study_script_runs(tmp_path):
    pytest.importorskip("casadi")
    run("analysis/resolved_study.py", "--out", str(tmp_path), "--per-group", "1", "--peer-starts", "2",
        "--peer-substeps", "8", cwd=tmp_path)
    import json

    rows = json.loads((tmp_path / "resolved_study.json").read_text())
    assert len(rows) == 3 and all(r["best"] <= min(r["ours"], r["ours_warm_from_ipopt"]) for r in rows)
    assert all(r["ours_status"] == "optimal" and r["ours_flow"] <= 1e-6 for r in rows)
    text = (tmp_path / "resolved_study.md").read_text()
    assert "| move | group |" in text and "within 1e-05 relative" in text


@pytest.mark.slow
def test_sweep_benchmark_runs(tmp_path):
    pytest.importorskip("pyarrow")
    out = run("benchmarks/bench_sweep.py", "--moves", "4", "--N", "12", "--reps", "1", cwd=tmp_path)
    assert "results identical to the serial loop: True" in out
    assert "solve_many" in out and "run_sweep (parquet)" in out
    assert {p.name for p in tmp_path.iterdir()} == set()  # the sweep ran in a temporary folder
