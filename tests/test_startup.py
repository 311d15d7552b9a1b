"""``import scp_arm`` stays light: CVXPY, matplotlib and scipy.stats load only when a QP is built
or a figure drawn, scipy.integrate never on the way of a solve and its verification (only
``Result.sample`` of a torque result uses it) — issue 11's start-up rule."""

import subprocess
import sys

HEAVY = ("cvxpy", "matplotlib", "scipy.stats", "scipy.integrate", "casadi", "dask", "pyarrow")


def _loaded(code: str) -> list[str]:
    probe = f"import sys\n{code}\nprint(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    return [m for m in out.strip().split(",") if m]


def test_import_loads_no_heavy_module():
    assert _loaded("import scp_arm, scp_arm.cli") == []


def test_one_local_solve_from_the_cli_loads_no_module_of_other_commands():
    # the search, the accel QP's module, pose branches, bench, sweeps and Pareto fronts: each loads
    # on first use (measured: `import scp_arm.cli` 99 → 61 ms, most of it their dataclasses)
    code = ("import io, sys, contextlib\nimport scp_arm.cli\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
            "    scp_arm.cli.main(['solve', 'torque', '--starts', '1', '--N', '20'])\n"
            "print(','.join(sorted(m for m in sys.modules if m.startswith('scp_arm.'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = set(out.strip().split(","))
    assert {"scp_arm.solve", "scp_arm.methods.local_solve", "scp_arm.results.verify", "scp_arm.scp.loop"} <= loaded
    others = {"scp_arm.outputs.bench", "scp_arm.search.global_search", "scp_arm.search.screen",
              "scp_arm.methods.accel_qp", "scp_arm.methods.poses", "scp_arm.outputs.sweep", "scp_arm.outputs.pareto",
              "scp_arm.outputs.plotting", "scp_arm.outputs.peers"}
    assert not others & loaded, others & loaded


def test_a_qp_loads_cvxpy_only_when_a_bound_binds_and_no_plotting():
    # no inequality binds: the closed form, no QP solver loaded; a binding bound: CVXPY
    free = _loaded("import scp_arm\nscp_arm.solve(scp_arm.preset('accel', N=10))")
    assert "cvxpy" not in free and not {"matplotlib", "casadi", "dask", "pyarrow"} & set(free)
    bound = _loaded("import scp_arm\nscp_arm.solve(scp_arm.preset('accel', N=10, "
                    "constraints=scp_arm.Constraints(amax=1.5)))")
    assert "cvxpy" in bound and not {"matplotlib", "casadi", "dask", "pyarrow"} & set(bound)


def test_a_verified_torque_solve_loads_no_ode_solver_cvxpy_or_plotting():
    loaded = _loaded("import scp_arm\nr = scp_arm.solve(scp_arm.preset('torque', N=20), starts=1)\n"
                     "assert r.verification is not None and r.verification.max_flow_defect > 0")
    assert loaded == []



def test_the_free_time_search_loads_no_cvxpy():
    # its starts' guesses are minimum-energy paths in closed form at 1.25 × the time bound (no
    # acceleration QP): importing CVXPY cost more than the three dilated-time solves together
    r = ("import scp_arm\nr = scp_arm.solve(scp_arm.preset('time', N=20), relaxation_first=False)\n"
         "assert r.status is scp_arm.Status.OPTIMAL and len(r.starts) == 3, r.message")
    assert _loaded(r) == []
