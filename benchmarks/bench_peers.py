"""One local torque solve: ours against IPOPT, CasADi's SQP (sqpmethod + qrqp, exact Hessian) and
FATROP (stage-wise form) on the same transcription and the same guess, repetitions interleaved,
medians (issue 11's peers; ``scp-arm bench`` has the same as its torque rows).

Ours: ``solve(problem, starts=1, verify_continuous=False)``, build included. The peers: their own
solver time (``t_wall_total``), build excluded (CasADi SX expanded); a peer that fails is shown as
failed with its status (the SQP has no globalisation beyond its line search: at N = 20 it diverges
to NaN from our guess). Needs CasADi (``bench`` extra). Run:
    python benchmarks/bench_peers.py [reps] [N ...]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from scp_arm import preset, solve
from scp_arm.methods.guesses import initial_guess
from scp_arm.outputs.peers import PEER_METHODS, IpoptPeer


def main(reps: int = 5, sizes: tuple[int, ...] = (50, 100, 200, 400)) -> None:
    print("| N | ours [ms] | ours QPs | J ours | " + " | ".join(f"{m} own [ms] | {m} it | J {m}" for m in PEER_METHODS)
          + " | " + " | ".join(f"{m}/ours" for m in PEER_METHODS) + " |")
    print("|---" * (4 + 3 * len(PEER_METHODS) + len(PEER_METHODS)) + "|")
    for n in sizes:
        problem = preset("torque", N=n).replace(flow_tol=None)  # the peers' transcription
        g = initial_guess(problem)
        peers = {m: IpoptPeer(problem, method=m) for m in PEER_METHODS}
        ours_t, peer_t = [], {m: [] for m in PEER_METHODS}
        solve(problem, starts=1, verify_continuous=False)  # warm-up
        last = {}
        for m, p in peers.items():
            last[m] = p.solve(g.x, g.u)
        for _ in range(reps):
            t0 = time.perf_counter()
            ours = solve(problem, starts=1, verify_continuous=False)
            ours_t.append(time.perf_counter() - t0)
            for m, p in peers.items():
                last[m] = p.solve(g.x, g.u)
                peer_t[m].append(last[m].ipopt_time_s)
        o = float(np.median(ours_t))
        cells = [f"{1e3 * float(np.median(peer_t[m])):.1f} | {last[m].iterations} | "
                 + (f"{last[m].objective:.10g}" if last[m].success else f"failed ({last[m].status})")
                 for m in PEER_METHODS]
        ratios = [f"{float(np.median(peer_t[m])) / o:.2f}" for m in PEER_METHODS]
        print(f"| {n} | {1e3 * o:.1f} | {ours.iterations} | {ours.objective:.10g} | " + " | ".join(cells) + " | "
              + " | ".join(ratios) + " |", flush=True)


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:]]
    main(args[0] if args else 5, tuple(args[1:]) or (50, 100, 200, 400))
