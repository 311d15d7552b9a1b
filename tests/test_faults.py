"""The fault suite: "optimal" means optimal (the KKT gate), a feasible problem is never called
infeasible, absurd input is exit 2 with one line, and no run deletes or leaves behind files."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from scp_arm import Constraints, JointBC, Status, preset, solve
from scp_arm.methods.accel_qp import AccelQP, QPSettings, polish_active_set
from scp_arm.problem.units import torque_unit
from scp_arm.results.finalize import finalize
from scp_arm.results.result import KKT_TOL


def closed_form_j(T: float, N: int = 100) -> float:
    """Rest to rest over Δθ = (0.9, 1.4) rad without active bounds: J = 12‖Δθ‖²/T⁴ · N²/(N² − 1)."""
    return 12 * (0.9**2 + 1.4**2) / T**4 * N**2 / (N**2 - 1)


@pytest.mark.parametrize("solver", ["clarabel", "osqp"])
@pytest.mark.parametrize("T", [1e-4, 0.05, 0.5, 2.0, 60.0, 100.0, 200.0, 500.0])
def test_accel_qp_equals_the_closed_form_at_any_horizon(solver: str, T: float) -> None:
    r = solve(preset("accel", T=T), solver=solver)
    assert r.status is Status.OPTIMAL, r.message  # never "infeasible" (T = 1e-4 was), never a solver error
    assert r.objective == pytest.approx(closed_form_j(T), rel=1e-9)
    assert r.verification.kkt_residual <= KKT_TOL


def test_kkt_gate_refuses_a_feasible_point_that_is_not_optimal() -> None:
    from scp_arm.problem.accel_kkt import active_set_solve, equality_solve, joint_qps

    problem = preset("accel", constraints=Constraints(amax=(2.2, 2.2)), goal=JointBC((1.0, 2.0), label="thetaf"))
    good = AccelQP(problem).solve(verify_continuous=False)
    assert good.status is Status.OPTIMAL and good.verification.kkt_residual <= KKT_TOL
    # hold θ̈2 on its bound at the first and last seven nodes (the optimum touches it at the ends only):
    # feasible, but its multipliers have the wrong sign — J is higher than the optimum
    n, h = problem.N, problem.h
    q1, q2 = joint_qps(problem)
    a = 2.2 * h**2  # the bound in the per-interval units: amax h²
    fixed, values = np.zeros(q2.size, dtype=bool), np.zeros(q2.size)
    ends, end_values = q2.ends()
    fixed[ends], values[ends] = True, end_values
    first, last = 2 * n + 2 + np.arange(7), 2 * n + 2 + np.arange(n - 7, n)
    fixed[first], values[first] = True, a
    fixed[last], values[last] = True, -a
    y2 = equality_solve(q2, fixed, values)[0]
    y1 = active_set_solve(q1)
    ys = np.stack([y1, y2], axis=1)
    x, u = np.hstack([ys[:n + 1], ys[n + 1:2 * n + 2] / h]), ys[2 * n + 2:] / h**2
    assert np.max(np.abs(u)) <= 2.2 + 1e-12  # feasible ...
    bad = finalize(problem, status=Status.OPTIMAL, message="claimed", x=x, u=u, T=problem.T, solver="test",
                   iterations=1, solve_time_s=0.0, verify_continuous=False)
    assert bad.objective > good.objective * (1 + 1e-6)  # ... and worse
    assert bad.verification.feasible and not bad.verification.first_order
    assert bad.status is Status.SOLVER_ERROR and "KKT residual" in bad.message


def test_a_loose_solver_tolerance_is_never_a_wrong_optimum() -> None:
    for tol in (1e-2, 1e-4):
        r = solve(preset("accel", T=100.0), qp_settings=QPSettings(clarabel_tol=tol))
        if r.status is Status.OPTIMAL:
            assert r.objective == pytest.approx(closed_form_j(100.0), rel=1e-9)


def test_polish_returns_none_for_nonsense_and_the_optimum_for_a_rough_point() -> None:
    problem = preset("accel", N=40)
    exact = solve(problem)
    n = problem.N
    h = problem.h
    th, v, w = exact.x[:, :2], exact.x[:, 2:] * h, exact.u * h * h
    rng = np.random.default_rng(0)
    rough = polish_active_set(problem, th + 1e-5 * rng.standard_normal(th.shape), v, w)
    assert rough is not None
    np.testing.assert_allclose(rough[2] / h**2, exact.u, rtol=0, atol=1e-9)
    assert len(rough[0]) == n + 1


@pytest.mark.parametrize("case", ["torque", "ground", "time", "time-scp", "amax"])
def test_every_kind_of_optimum_passes_the_kkt_gate(case: str) -> None:
    problem = {"torque": preset("torque", N=40), "ground": preset("torque", N=40, constraints=Constraints(ground=True)),
               "time": preset("time", N=40), "time-scp": preset("time", N=40),
               "amax": preset("torque", N=40, constraints=Constraints(amax=(8.0, 8.0)))}[case]
    r = solve(problem, starts=1, relaxation_first=case != "time-scp")
    assert r.status is Status.OPTIMAL, r.message
    assert r.verification.kkt_residual <= KKT_TOL
    assert set(r.verification.kkt) == {"stationarity", "sign", "complementarity", "gap", "active"}


@pytest.mark.slow
def test_minimum_time_singleton_is_optimal_on_both_solvers() -> None:
    # at T = T* = 2√(1.4/10) the energy problem has one feasible control for joint 2 (bang-bang):
    # dependent active rows, multipliers by bounded least squares
    problem = preset("accel", T=2 * math.sqrt(1.4 / 10), constraints=Constraints(amax=(10.0, 10.0)))
    js = []
    for solver in ("clarabel", "osqp"):
        r = solve(problem, solver=solver)
        assert r.status is Status.OPTIMAL, r.message
        js.append(r.objective)
    assert js[0] == pytest.approx(js[1], rel=1e-12)


# ----------------------------------------------------------------- bad input: exit 2, one line
PROBES = [
    (["solve", "accel", "--T", "1e308"], 2, "T = 1e+308 is invalid"),
    (["solve", "accel", "--T", "-inf"], 2, "T = -inf is invalid"),
    (["solve", "accel", "--T", "-1e5"], 2, "must be a finite number > 0"),
    (["solve", "accel", "--T", "nan"], 2, "T = nan is invalid"),
    (["solve", "accel", "--N", "1000000"], 2, "N = 1000000 is invalid"),
    (["solve", "accel", "--N", "1e23"], 2, "invalid int value"),
    (["solve", "accel", "--l1", "1e308"], 2, "l1 = 1e+308 is invalid"),
    (["solve", "accel", "--l1", "1e-308"], 2, "l1 = 1e-308 is invalid"),
    (["solve", "accel", "--m1", "1e-308"], 2, "m1 = 1e-308 is invalid"),
    (["solve", "torque", "--g", "1e308", "--starts", "1"], 2, "g = 1e+308 is invalid"),
    (["solve", "torque", "--substeps", "100000000", "--starts", "1"], 2, "substeps = 100000000 is invalid"),
    (["solve", "accel", "--theta0", "1e308", "0"], 2, "theta0 = [1e+308, 0] is invalid"),
    (["solve", "accel", "--amax", "1e308"], 2, "amax = [1e+308, 1e+308] is invalid"),
    (["solve", "accel", "--amax", "1e-308"], 2, "amax = [1e-308, 1e-308] is invalid"),
    (["solve", "accel", "--theta0", "0", "0", "--pose0", "0.8", "0"], 2, "give one of the two"),
    (["solve", "accel", "--ground-margin", "0.1"], 2, "needs the ground constraints"),
    (["solve", "ee-pose", "--posef", "0.4", "-0.3"], 2, "below the ground constraint"),
    (["solve", "accel", "--json", ""], 2, "must be a file name"),
    (["solve", "accel", "--plot", "p.xyz"], 2, "must end in one of"),
    (["solve", "accel", "--json", "/no/such/dir/x.json"], 2, "does not exist"),
    (["solve", "accel", "--starts", "0"], 2, "--starts = 0 is invalid"),
    (["solve", "accel", "--json", "/proc/x.json"], 2, "cannot be written in its folder"),
    (["solve", "accel", "--json", "/dev/full"], 2, "is not a regular file"),
    (["solve", "accel", "--plot", "."], 2, "not a folder"),
    (["solve", "accel", "--plot", "p.png", "--json", "/no/such/r.json"], 2, "does not exist"),
    (["report", "--out", "keep.txt", "--N", "10"], 2, "is a file"),
    (["report", "--out", "", "--N", "10"], 2, "not a previous scp-arm report"),
    (["report", "--out", ".", "--N", "10"], 2, "not a previous scp-arm report"),
    (["sweep", "accel", "--vary", "T=1e308", "--out", "sw"], 2, "T = 1e+308 is invalid"),
    (["pareto", "torque", "--objective", "time", "--out", "pf"], 2, "a time-optimal problem needs a bound"),
]


def _run(argv: list[str]) -> int:
    from scp_arm.cli import main

    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own one-line errors
        return int(exc.code or 0)


@pytest.mark.parametrize(("argv", "code", "fragment"), PROBES, ids=[" ".join(p[0])[:60] for p in PROBES])
def test_probe(argv: list[str], code: int, fragment: str, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("user data")
    assert _run(argv) == code
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert (tmp_path / "keep.txt").read_text() == "user data"  # nothing deleted ...
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]  # ... and nothing left behind


def test_api_garbage_raises_the_package_error() -> None:
    from scp_arm import Arm, InvalidParameterError, SCPSettings

    bad = [lambda: preset("accel", arm="heavy"), lambda: Constraints(ground="no"), lambda: Constraints(ground=math.nan),
           lambda: SCPSettings(max_iterations=-3), lambda: preset("torque", substeps=math.nan),
           lambda: JointBC(0.5), lambda: Arm(m1=True), lambda: Arm(l2=-1.0), lambda: preset("accel", T=0.0),
           lambda: preset("accel", N=1), lambda: Constraints(amax=(1.0, math.inf)), lambda: Constraints(vmax=0.0)]
    for make in bad:
        with pytest.raises(InvalidParameterError):
            make()


# -------------------------------------------------------------------- the report under faults
def _report(out, *extra: str) -> list[str]:
    import sys

    return [sys.executable, "-m", "scp_arm.cli", "report", "--out", str(out), "--N", "10", "--no-gif", *extra]


def test_concurrent_report_exits_2_and_touches_nothing(tmp_path, capsys) -> None:
    import subprocess
    import sys
    import time

    out = (tmp_path / "r").resolve()
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom pathlib import Path\n"
                               "from scp_arm.outputs.report import _Lock\nwith _Lock(Path(sys.argv[1])):\n"
                               "    print('locked', flush=True)\n    time.sleep(30)\n", str(out)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        t0 = time.perf_counter()
        assert _run(["report", "--out", str(out), "--N", "10"]) == 2
        assert time.perf_counter() - t0 < 5  # at once, before any solve
    finally:
        holder.kill()
        holder.wait()
    assert "another scp-arm report run" in capsys.readouterr().err
    assert not out.exists()


def test_a_kill_mid_swap_is_repaired_by_the_next_run(tmp_path) -> None:
    from scp_arm.outputs.report import MARKER, PARTIAL, _recover_and_clean

    out = (tmp_path / "r").resolve()
    backup = tmp_path / ".r.scp-arm-old-4242"  # the two-rename fallback killed between its renames
    backup.mkdir()
    (backup / MARKER).write_text("x")
    (backup / "report.md").write_text("old report")
    stale = tmp_path / ".r.scp-arm-abc123"  # a build killed before its swap
    stale.mkdir()
    (stale / PARTIAL).touch()
    foreign = tmp_path / ".r-mine"  # not ours: never touched
    foreign.mkdir()
    users = tmp_path / ".r-backup-2024"  # issue 33 #3: a user's copy of a report, marker and all
    users.mkdir()
    (users / MARKER).write_text("x")
    (users / PARTIAL).touch()
    done = _recover_and_clean(out)
    assert (out / "report.md").read_text() == "old report" and not backup.exists() and not stale.exists()
    assert foreign.exists() and users.exists() and (users / MARKER).exists() and len(done) == 2


@pytest.mark.slow
def test_report_survives_kills_at_random_points(tmp_path) -> None:
    import signal
    import subprocess
    import time

    out = tmp_path / "r"
    assert subprocess.run(_report(out), capture_output=True, timeout=600).returncode == 0
    before = (out / "report.md").read_text()
    rng = np.random.default_rng(20261214)
    for delay in sorted(rng.uniform(0.3, 20.0, size=3)):
        proc = subprocess.Popen(_report(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        sig = signal.SIGKILL if delay > 5 else signal.SIGTERM
        proc.send_signal(sig)
        code = proc.wait(timeout=60)
        assert code in (-signal.SIGKILL, 143, 0)
        assert (out / "report.md").is_file()  # the real name always holds a whole report
        text = (out / "report.md").read_text()
        assert text == before or text.startswith(before.split("\n", 1)[0])
        if sig == signal.SIGTERM and code == 143:
            assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # SIGTERM cleans up at once
    done = subprocess.run(_report(out), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # the debris of the kills is gone


# ------------------------------------------------------- the input space, by hypothesis
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_NUM = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                 st.sampled_from([0.0, -0.0, 1e-308, 1e308, -1e308, 0.5, 2.0, 10.0, 1e-6, 1e6]),
                 st.floats(min_value=-4.0, max_value=4.0))


def _flag(name: str, n: int) -> st.SearchStrategy[list[str]]:
    return st.lists(_NUM, min_size=n, max_size=n).map(lambda vs: [name, *(repr(float(v)) for v in vs)])


_FLAGS = st.lists(st.one_of(
    _flag("--T", 1), _flag("--theta0", 2), _flag("--thetaf", 2), _flag("--amax", 1), _flag("--tau-max", 1),
    _flag("--vmax", 2), _flag("--m1", 1), _flag("--l2", 1), _flag("--g", 1), _flag("--ground-margin", 1),
    _flag("--posef", 2), st.just(["--ground"]), st.just(["--no-ground"]),
    st.integers(-3, 14).map(lambda n: ["--N", str(n)]), st.integers(-1, 3).map(lambda n: ["--substeps", str(n)]),
    st.sampled_from([["--control", "torque"], ["--control", "accel"], ["--objective", "time"],
                     ["--objective", "energy"], ["--solver", "osqp"]])), max_size=4)


@settings(max_examples=int(os.environ.get("SCP_ARM_FUZZ_EXAMPLES", "60")), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@pytest.mark.slow
@given(preset_name=st.sampled_from(["accel", "torque", "time", "ee-pose"]), flags=_FLAGS)
def test_any_input_gives_an_exit_code_and_optimal_passes_both_gates(preset_name, flags, tmp_path) -> None:
    import json

    argv = ["solve", preset_name, *[tok for f in flags for tok in f], "--starts", "1", "--no-continuous-check"]
    if not any(f[0] == "--N" for f in flags):
        argv += ["--N", "8"]
    out = tmp_path / "r.json"
    if out.exists():
        out.unlink()
    code = _run([*argv, "--json", str(out)])  # an exception here is a traceback for the user
    if os.environ.get("SCP_ARM_FUZZ_LOG"):  # the closing note's counts
        with open(os.environ["SCP_ARM_FUZZ_LOG"], "a", encoding="utf-8") as fh:
            fh.write(f"{code} {' '.join(argv)}\n")
    assert code in (0, 1, 2, 3), argv
    if code == 0:
        d = json.loads(out.read_text())
        assert d["status"] == "optimal"
        v = d["verification"]
        if v is not None:  # pose problems verify per branch
            assert v["max_dynamics_defect"] <= 1e-8 and v["max_constraint_violation"] <= 1e-8
            assert v["kkt_residual"] is None or v["kkt_residual"] <= KKT_TOL
    if code == 2:
        assert not out.exists()  # bad input: nothing written


def test_result_json_describes_itself_and_repr_is_short() -> None:
    import json

    from scp_arm.results.result import SCHEMA_VERSION

    r = solve(preset("torque", N=20, T=1.7), starts=1)
    d = json.loads(r.to_json())
    assert d["schema_version"] == SCHEMA_VERSION == 1
    pd = d["problem_definition"]
    rebuilt = preset("torque", N=pd["N"], T=pd["T"]).replace(substeps=tuple(pd["substeps"]), flow_tol=pd["flow_tol"])
    assert rebuilt == r.problem  # the definition is enough to rebuild the problem, its grid included
    assert d["verification"]["kkt_residual"] <= KKT_TOL and set(d["verification"]["kkt"]) >= {"stationarity"}
    assert len(repr(r)) < 200 and "optimal" in repr(r)
    assert r.summary().startswith("torque: optimal (local: one start)  J = ")


def test_c_output_is_silenced_around_factorisations_and_nothing_else_is_lost(capfd) -> None:
    # SuperLU's BLAS prints xerbla lines through C stdio on singular systems before scipy raises;
    # the polish, the KKT check and the second-order check run it inside c_output_silenced
    from scp_arm._io import c_output_silenced

    print("before", flush=False)  # still buffered in Python when the block starts: flushed, not lost
    with c_output_silenced():
        os.write(1, b"C stdout inside\n")
        os.write(2, b"C stderr inside\n")
    os.write(2, b"after\n")
    out, err = capfd.readouterr()
    assert out == "before\n" and err == "after\n"


@pytest.mark.parametrize("T", [760.0, 1000.0, 2000.0])
def test_a_free_time_guess_far_above_the_optimum_still_finds_it(T: float) -> None:
    """Issue 33 #1: the horizon was boxed to [1e-3, 1e2] × the guess, so a guess of 1000 s ended at
    T = 1 s (the box) and was called optimal. The box is now what is known: the bang-bang bound
    below (certified, may be active), the accepted range of T above."""
    from scp_arm.problem.nlp import horizon_bounds

    p = preset("time", T=T)
    lo, hi, certified = horizon_bounds(p)
    assert certified and lo == pytest.approx(0.748331477, rel=1e-9) and hi == 100 * T
    r = solve(p, relaxation_first=False)
    assert r.status is Status.OPTIMAL and r.T == pytest.approx(0.748331477, rel=1e-9)
    assert r.certificate is not None and r.certificate.globally_optimal
    torque = preset("time", control="torque", constraints=Constraints(tau_max=30.0))
    assert horizon_bounds(torque) == (pytest.approx(1e-3 * torque.T), pytest.approx(100 * torque.T), False)


def test_a_validation_error_in_a_worker_reaches_the_caller() -> None:
    """Issue 33 #7: InvalidParameterError did not unpickle (three-argument __init__), so a worker's
    validation error broke the process pool; jobs < 1 went through."""
    import pickle

    from scp_arm import InvalidParameterError, solve_many

    e = pickle.loads(pickle.dumps(InvalidParameterError("starts", 0, "must be an integer >= 1")))
    assert isinstance(e, InvalidParameterError) and e.parameter == "starts" and "starts = 0" in str(e)
    p = preset("accel", N=10)
    with pytest.raises(InvalidParameterError, match="starts"):
        solve_many([p, p], jobs=2, starts=0)
    for bad in (0, -5, 1.5, True):
        with pytest.raises(InvalidParameterError, match="jobs"):
            solve_many([p], jobs=bad)


def test_start_equal_to_goal_is_the_zero_cost_optimum() -> None:
    """Issue 33 #9: the KKT gap was relative to |J| alone, which is rounding at J = 0 (exit 3 "gap 2"
    on the exact answer); it is now relative to max(|J|, ‖∇J‖)."""
    p = preset("accel", goal=JointBC((0.1, 0.5), label="thetaf"))
    for solver in ("clarabel", "osqp"):
        r = solve(p, solver=solver)
        assert r.status is Status.OPTIMAL and r.objective <= 1e-30 and np.abs(r.u).max() <= 1e-12


@pytest.mark.parametrize("n", ["1", "-5", "100001"])
def test_a_report_refused_for_its_n_leaves_nothing(tmp_path, n: str) -> None:
    """Issue 33 #10: --N was checked after the temporary folder was made, and it stayed."""
    from scp_arm.cli import main

    assert main(["report", "--out", str(tmp_path / "r"), "--N", n, "--no-gif"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_front_of_too_many_points_is_refused_at_once() -> None:
    """Issue 33 #11: --points 100000000 had no bound and ran for minutes."""
    from scp_arm.cli import main

    assert main(["pareto", "accel", "--amax", "10", "--points", "100000000"]) == 2
    assert main(["pareto", "accel", "--amax", "10", "--points", "0"]) == 2


def test_two_outputs_on_one_path_are_refused(tmp_path) -> None:
    """Issue 33 #5: --json out.png --plot out.png exited 0 with the JSON overwritten."""
    from scp_arm.cli import main

    out = tmp_path / "out.png"
    assert main(["solve", "accel", "--N", "10", "--json", str(out), "--plot", str(out)]) == 2
    (tmp_path / "link.png").symlink_to(out)
    link = str(tmp_path / "link.png")
    assert main(["solve", "accel", "--N", "10", "--plot", str(out), "--convergence-plot", link]) == 2
    assert not out.exists()


def test_wrong_types_at_the_public_entries_are_invalid_parameters() -> None:
    """Issue 33 #13: wrong types gave AttributeError/TypeError/ValueError, not the documented
    InvalidParameterError naming the parameter."""
    from scp_arm import InvalidParameterError, Problem

    r = solve(preset("accel", N=10))
    cases = {
        "problem": lambda: solve("accel"),  # type: ignore[arg-type]
        "problem ": lambda: preset(["accel"]),  # type: ignore[arg-type]
        "constraints": lambda: preset("accel", constraints="x"),  # type: ignore[arg-type]
        "executor": lambda: solve(preset("torque", N=10), executor="abc"),
        "guess": lambda: solve(preset("torque", N=10), guess="abc"),  # type: ignore[arg-type]
        "t": lambda: r.sample("a"),
        "arm": lambda: Problem(arm="x"),  # type: ignore[arg-type]
    }
    for name, call in cases.items():
        with pytest.raises(InvalidParameterError) as e:
            call()
        assert e.value.parameter == name.strip(), name


def test_a_report_never_deletes_what_it_did_not_write(tmp_path, capsys) -> None:
    """Issue 33 #2 and #4: a folder holding a copied report.md (its title) and a user's thesis.tex was
    taken for a previous report and replaced; a user's note inside a real report was deleted
    without a word. A folder is ours only if its marker's manifest lists everything in it."""
    from scp_arm.cli import main
    from scp_arm.outputs.report import MARKER

    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "report.md").write_text("# Optimal control of a 2R arm by convex optimisation — regenerated report\n")
    (notes / "thesis.tex").write_text("x")
    assert main(["report", "--out", str(notes), "--N", "8", "--no-gif"]) == 2
    assert (notes / "thesis.tex").read_text() == "x" and "thesis.tex" in capsys.readouterr().err
    rep = tmp_path / "r"
    rep.mkdir()
    (rep / MARKER).write_text("written by scp-arm report; ...:\n- report.md\n- fig_accel.png\n")
    (rep / "report.md").write_text("an old report")
    (rep / "my-notes.txt").write_text("n")
    assert main(["report", "--out", str(rep), "--N", "8", "--no-gif"]) == 2
    assert (rep / "my-notes.txt").read_text() == "n" and "my-notes.txt" in capsys.readouterr().err
    (rep / "my-notes.txt").unlink()  # without it the folder is a previous report: replaced
    from scp_arm.outputs.report import _is_report

    assert _is_report(rep)


def test_io_failures_exit_4_with_one_line(tmp_path) -> None:
    """Issue 33 #6: a full disk, a closed stdout, a truncated sweep file, an absurd --guess gave a
    traceback and exit 1 (the code of a proved infeasibility). Now: exit 4 (could not read or
    write) or 2 (the input is no result), one line, the file never overwritten."""
    import subprocess
    import sys

    def run(args: list[str], stdout: object = subprocess.PIPE):
        return subprocess.run([sys.executable, "-m", "scp_arm.cli", *args], stdout=stdout, stderr=subprocess.PIPE,
                              text=True, cwd=tmp_path, check=False)

    with open("/dev/full", "w") as full:
        r = run(["solve", "accel", "--N", "10"], stdout=full)
    assert r.returncode == 4 and "No space left" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(f"{sys.executable} -m scp_arm.cli solve accel --N 10 --json - >&-", shell=True,
                       stderr=subprocess.PIPE, text=True, cwd=tmp_path, check=False)
    assert r.returncode == 4 and "stdout is closed" in r.stderr
    (tmp_path / "deep.json").write_text("[" * 200_000)
    for guess in ("/dev/zero", "deep.json", str(tmp_path)):
        r = run(["solve", "torque", "--N", "10", "--guess", guess])
        assert r.returncode == 2 and "--guess" in r.stderr and "Traceback" not in r.stderr
    pytest.importorskip("pyarrow")
    assert run(["sweep", "accel", "--vary", "T=1.5,2.0", "--jobs", "1", "--out", "sw"]).returncode == 0
    (tmp_path / "sw" / "results.parquet").write_bytes(b"PAR1 truncated")
    r = run(["sweep", "accel", "--vary", "T=1.5,2.0", "--jobs", "1", "--out", "sw"])
    assert r.returncode == 4 and "results.parquet" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "sw" / "results.parquet").read_bytes() == b"PAR1 truncated"
    assert "--restart" in r.stderr
    r = run(["sweep", "accel", "--vary", "T=1.5,2.0", "--jobs", "1", "--out", "sw", "--restart"])
    assert r.returncode == 0 and "2 solved now" in r.stdout, r.stderr


def _mass_scaled(problem, k: float):
    """``problem`` with both masses and its torque limits times ``k``: the same motions, torques × k."""
    from dataclasses import replace

    c = problem.constraints
    if c.tau_max is not None:
        c = replace(c, tau_max=(c.tau_max[0] * k, c.tau_max[1] * k))
    return problem.replace(arm=replace(problem.arm, m1=problem.arm.m1 * k, m2=problem.arm.m2 * k), constraints=c)


#: the ends and one inside the tuned range in plain pytest, the others in the slow set
SCALES = [1e-4, pytest.param(1e-3, marks=pytest.mark.slow), pytest.param(1e-2, marks=pytest.mark.slow), 1e-1,
          pytest.param(1e1, marks=pytest.mark.slow), pytest.param(1e2, marks=pytest.mark.slow),
          pytest.param(1e3, marks=pytest.mark.slow), pytest.param(1e4, marks=pytest.mark.slow), 1e5]


@pytest.mark.parametrize("k", SCALES)
def test_a_mass_scaled_arm_has_the_same_optimum_times_k_squared(k: float) -> None:
    """Issue 33 #12: ``--m1 3e-4 --m2 1e-4`` (the default arm × 1e-4) was exit 3 after 100 convex
    solves, × 1e-3 another optimum, × 1e4 a dual-infeasible QP: the engine's floors (1 N·m of
    control scale, 1 + |J| in its penalty and stopping test) are absolute. It now solves in a torque
    unit of 2^p N·m outside the range it is tuned for (scp_arm.problem.units)."""
    base = preset("torque", N=40)
    ref = solve(base, starts=1)
    r = solve(_mass_scaled(base, k), starts=1)
    assert r.status is Status.OPTIMAL, r.message
    assert r.objective / k**2 == pytest.approx(ref.objective, rel=1e-9)
    # the same motion: to rounding outside the tuned range (the same numbers in another unit), to the
    # stopping test's resolution inside it (J flat to 1e-10: the iterate to a few 1e-4, measured at 0.1)
    tol = 1e-3 if torque_unit(r.problem) == 1.0 else 1e-9
    assert np.max(np.abs(r.x - ref.x)) <= tol and np.max(np.abs(r.u / k - ref.u)) <= tol * np.max(np.abs(ref.u))
    assert r.verification.max_dynamics_defect <= 1e-8


@pytest.mark.parametrize("k", [1e-4, 1e5])
def test_a_mass_scaled_time_optimal_move_has_the_same_minimum_time(k: float) -> None:
    """The free-time problem under torque limits scaled with the masses: T* is unchanged."""
    base = preset("time", N=40, control="torque", constraints=Constraints(tau_max=(30.0, 10.0)))
    ref = solve(base, starts=1)
    r = solve(_mass_scaled(base, k), starts=1)
    assert ref.status is Status.OPTIMAL and r.status is Status.OPTIMAL, r.message
    assert r.T == pytest.approx(ref.T, rel=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("k", [1e-4, 1e4])
def test_the_search_on_a_mass_scaled_arm_finds_the_same_optima(k: float) -> None:
    """The search's thresholds (one optimum or two, the screen's penalties) in the problem's cost unit:
    the same optima, J × k² each."""
    base = preset("torque", N=40)
    ref, r = solve(base), solve(_mass_scaled(base, k))
    assert r.objective / k**2 == pytest.approx(ref.objective, rel=1e-9)
    resolved = [o.objective / k**2 for o in r.local_optima if o.resolved]
    assert resolved == pytest.approx([o.objective for o in ref.local_optima if o.resolved], rel=1e-6)
    # the explored ones too, to 4 digits: which of two optima 1e-5 apart the probes' capped runs
    # stop at is round-off (the scaled problem is the same in the torque unit only up to it)
    assert ({f"{o.objective / k**2:.4g}" for o in r.local_optima}
            == {f"{o.objective:.4g}" for o in ref.local_optima})


def test_the_probe_of_a_tiny_arm_exits_0(capsys) -> None:
    """The reproduction as given: ``scp-arm solve torque --starts 1 --N 40 --m1 3e-4 --m2 1e-4``."""
    assert _run(["solve", "torque", "--starts", "1", "--N", "40", "--m1", "3e-4", "--m2", "1e-4"]) == 0
