"""Torque-controlled minimum-energy move: SCP against IPOPT on the same transcription.

Medians over repetitions after a warm-up, measured in one run, with our time split by phase.
Needs CasADi (the ``bench`` extra). Run:
    python benchmarks/bench_torque.py [reps] [N ...]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from scp_arm import preset, solve
from scp_arm.methods.guesses import initial_guess
from scp_arm.outputs.peers import solve_ipopt


def main(reps: int = 5, sizes: tuple[int, ...] = (50, 100, 200)) -> None:
    print("| N | J (SCP) | J (IPOPT, same guess) | convex solves | Newton steps | SCP solve [ms] | "
          "IPOPT wall [ms] | IPOPT own [ms] | IPOPT it | guess | Jacobians | Hessian | QP build | QP solve | polish |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        problem = preset("torque", N=n).replace(flow_tol=None)  # the peer's transcription
        solve(problem, starts=1, verify_continuous=False)  # warm-up (imports, caches)
        runs = []
        for _ in range(reps):
            t0 = time.perf_counter()
            r = solve(problem, starts=1, verify_continuous=False)
            runs.append((time.perf_counter() - t0, r))
        wall = np.median([t for t, _ in runs])
        r = runs[0][1]
        tm = r.timings
        total = r.solve_time_s
        g = initial_guess(problem)
        x0, u0 = g.x, g.u
        solve_ipopt(problem, x0, u0)  # warm-up
        peers = [solve_ipopt(problem, x0, u0) for _ in range(reps)]
        pw = np.median([p.solve_time_s for p in peers])
        po = np.median([p.ipopt_time_s for p in peers])
        keys = ("initial_guess", "jacobians", "hessian", "qp_build", "qp_solve", "polish")
        share = {k: 100.0 * tm.get(k, 0.0) / total for k in keys}
        print(f"| {n} | {r.objective:.10f} | {peers[0].objective:.10f} | {r.iterations} | "
              f"{int(tm.get('newton_steps', 0))} | {1e3 * wall:.0f} | {1e3 * pw:.0f} | {1e3 * po:.0f} | "
              f"{peers[0].iterations} | " + " | ".join(f"{share[k]:.0f} %" for k in keys) + " |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5, tuple(int(a) for a in sys.argv[2:]) or (50, 100, 200))
