"""Regenerate the convexity figures — the nonconvex feasible (θ1, θ2) region with its checked
certificate and the end-effector pose analysis that proves the ee-pose problem infeasible — by
the same functions the report uses (``scp_arm.outputs.report_figures``), and print the certificates.

Run:  python analysis/convexity_figures.py --out DIR [--N 100]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from scp_arm import preset, solve
from scp_arm.outputs.convexity_verdicts import analyse
from scp_arm.outputs.report_figures import write_convexity_figures


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for the figures (created)")
    ap.add_argument("--N", type=int, default=100, help="intervals of the time-optimal path drawn on the region")
    args = ap.parse_args(argv)
    time_problem, pose_problem = preset("time", N=args.N), preset("ee-pose", N=args.N)
    path = solve(time_problem, verify_continuous=False)
    for path_written in write_convexity_figures(args.out, time_problem, pose_problem, path.x):
        print(f"wrote {path_written}")
    for problem in (time_problem, pose_problem):
        verdict = analyse(problem)
        print(f"{problem.name}: {'convex' if verdict.convex else 'NOT convex'}")
        for part in verdict.parts:
            if part.certificate is not None:
                print(f"  {part.part}: {part.certificate['statement']}")
        for note in verdict.notes:
            print(f"  {note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
