"""Throughput of a sweep against the serial loop, on the same random moves.

Run:  python benchmarks/bench_sweep.py [--moves 100] [--jobs 2] [--N 40] [--starts 1] [--reps 3]

Solves the moves (seeded random rest-to-rest torque moves of the default arm) three ways:
the serial loop ``[solve(p) for p in problems]`` in this process, :func:`scp_arm.solve_many`
on ``--jobs`` worker processes, and :func:`scp_arm.outputs.sweep.run_sweep` (the same, plus one saved
row per move and the Parquet files) into a temporary folder. Prints the wall times, the
throughput ratio to the serial loop (median of the per-repetition ratios) and the per-move
overhead: (jobs × parallel wall − serial wall) / moves, the extra CPU time per move the
parallel path costs. The three are interleaved
``--reps`` times (a shared machine drifts by ±15 % between minutes) and the medians reported.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time

import numpy as np

from scp_arm import JointBC, preset, solve, solve_many
from scp_arm.outputs.sweep import SweepPoint, run_sweep


def moves(n: int, N: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a = (float(rng.uniform(-0.5, math.pi + 0.5)), float(rng.uniform(-2.8, 2.8)))
        b = (float(rng.uniform(-0.5, math.pi + 0.5)), float(rng.uniform(-2.8, 2.8)))
        out.append(preset("torque", N=N, start=JointBC(a, label="theta0"), goal=JointBC(b, label="thetaf")))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--moves", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--N", type=int, default=40)
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    problems = moves(args.moves, args.N)
    walls: dict[str, list[float]] = {"serial loop": [], "solve_many": [], "run_sweep (parquet)": []}
    same = True
    for _ in range(args.reps):
        t0 = time.perf_counter()
        serial = [solve(p, starts=args.starts, jobs=1) for p in problems]
        walls["serial loop"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        many = solve_many(problems, jobs=args.jobs, starts=args.starts)
        walls["solve_many"].append(time.perf_counter() - t0)
        with tempfile.TemporaryDirectory() as tmp:
            points = [SweepPoint({"move": i}, p) for i, p in enumerate(problems)]
            t0 = time.perf_counter()
            out = run_sweep(points, f"{tmp}/sweep", jobs=args.jobs, solve_options={"starts": args.starts})
            walls["run_sweep (parquet)"].append(time.perf_counter() - t0)
        same &= all(a.status == b.status and a.objective == b.objective for a, b in zip(serial, many))
        same &= all(r["objective"] == s.objective or (math.isnan(r["objective"]) and math.isnan(s.objective))
                    for r, s in zip(out.rows, serial))
    n = args.moves
    t_serial = float(np.median(walls["serial loop"]))
    print(f"{n} torque moves, N = {args.N}, starts = {args.starts}, {args.jobs} workers, median of {args.reps}; "
          f"results identical to the serial loop: {same}")
    for name, ts in walls.items():
        t = float(np.median(ts))
        ratios = [a / b for a, b in zip(walls["serial loop"], ts)]
        line = f"{name:20s} {t:7.2f} s  {n / t:6.2f} moves/s"
        if name != "serial loop":
            line += (f"  throughput ×{np.median(ratios):.2f} the serial loop (median of the per-rep ratios "
                     f"{', '.join(f'{r:.2f}' for r in ratios)})  overhead {1e3 * (args.jobs * t - t_serial) / n:+.1f} "
                     "ms/move")
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
