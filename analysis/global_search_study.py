"""The global search against an IPOPT multistart, on seeded random torque moves, on the raw grid.

The raw grid is one RK4 step per interval (``flow_tol=None``), the transcription the peer solves
too: the study compares the two searches on the same transcription, whose optima on fast swings
are partly the integrator's. The resolved problem (the default) is compared in
``analysis/resolved_study.py``.

Three groups of moves (rest to rest, T = 2 s, N drawn from 40..100): the default arm without
ground; the default arm with the ground constraints; random arm parameters (m1 ∈ [0.5, 5] kg,
m2 ∈ [0.2, 3] kg, l1 ∈ [0.3, 0.8] m, l2 ∈ [0.2, 0.6] m) without ground. For each move: our
default ``solve`` (the search), our single local solve from the straight-line guess
(``starts=1``), and the in-project IPOPT peer from 40 starts of its own (``peer_guesses``: the
straight line, random via points with θ1 ∈ [−2, 3], swings below hanging θ1 ∈ [−4.5, −1.6], the
elbow on either side, pairs of via points). "Best" is the best of all three; a result is "at
the best" within 1e-6 relative.

Run:  python analysis/global_search_study.py --out report [--per-group 10] [--seed 0] [--peer-starts 40]
Writes DIR/global_search_study.md and DIR/global_search_study.json.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from scp_arm import Arm, Constraints, InvalidParameterError, JointBC, Problem, Status, preset, solve
from scp_arm._io import run_stamp
from scp_arm.outputs.peers import ipopt_multistart


def moves(seed: int = 0, per_group: int = 10, T_range: tuple[float, float] | None = None,
          flow_tol: float | None = None) -> list[tuple[str, Problem]]:
    """Seeded random torque moves of the three groups (module docstring): T = 2 s, or drawn from
    ``T_range`` [s] (right after N); on the raw grid, or resolved to ``flow_tol``."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, Problem]] = []
    for group in ("default arm", "ground", "other arm"):
        count = 0
        while count < per_group:
            n = int(rng.integers(40, 101))
            T = float(rng.uniform(*T_range)) if T_range is not None else 2.0
            arm = Arm()
            if group == "other arm":
                arm = Arm(m1=float(rng.uniform(0.5, 5)), m2=float(rng.uniform(0.2, 3)),
                          l1=float(rng.uniform(0.3, 0.8)), l2=float(rng.uniform(0.2, 0.6)))
            hi = math.pi if group == "ground" else math.pi + 0.5
            lo = 0.0 if group == "ground" else -0.5
            a = (float(rng.uniform(lo, hi)), float(rng.uniform(-2.8, 2.8)))
            b = (float(rng.uniform(lo, hi)), float(rng.uniform(-2.8, 2.8)))
            try:
                p = preset("torque", arm, N=n, T=T, start=JointBC(a, label="theta0"), goal=JointBC(b, label="thetaf"),
                           constraints=Constraints(ground=group == "ground")).replace(flow_tol=flow_tol)
            except InvalidParameterError:  # an end below the ground: draw again
                continue
            out.append((group, p))
            count += 1
    return out


def _peer(p: Problem, peer_starts: int, i: int, cache: dict) -> tuple[float, float, float]:
    """(best J, IPOPT own time, build time) of the peer's multistart, from ``cache`` when it has
    the same move (the peer does not depend on our code)."""
    key = f"{i}:{p.N}:{peer_starts}:{p.start.theta}:{p.goal.theta}:{p.arm}:{p.constraints.ground}"  # type: ignore[union-attr]
    if key not in cache:
        m = ipopt_multistart(p, peer_starts, seed=i)
        cache[key] = (m.best.objective if m.best is not None else math.inf, m.ipopt_time_s, m.build_time_s)
    return tuple(cache[key])  # type: ignore[return-value]


def run(per_group: int, seed: int, peer_starts: int, starts: int | None = None,
        cache: dict | None = None) -> list[dict]:
    rows = []
    cache = {} if cache is None else cache
    for i, (group, p) in enumerate(moves(seed, per_group)):
        t0 = time.perf_counter()
        ours = solve(p, starts=starts)
        t_ours = time.perf_counter() - t0
        single = solve(p, starts=1, verify_continuous=False)
        j_peer, peer_own, peer_build = _peer(p, peer_starts, i, cache)
        j_ours = ours.objective if ours.status is Status.OPTIMAL else math.inf
        j_single = single.objective if single.status is Status.OPTIMAL else math.inf
        best = min(j_ours, j_peer, j_single)
        rows.append(dict(move=i, group=group, N=p.N, theta0=p.start.theta, thetaf=p.goal.theta,  # type: ignore[union-attr]
                         arm=[p.arm.m1, p.arm.m2, p.arm.l1, p.arm.l2], ours=j_ours, single=j_single, ipopt=j_peer,
                         best=best, ours_status=ours.status.value, ours_s=t_ours, ours_solve_s=ours.solve_time_s,
                         ipopt_own_s=peer_own, ipopt_build_s=peer_build,
                         starts=len({s.guess for s in ours.starts}), optima=len(ours.local_optima),
                         path=ours.local_optima[0].path_class if ours.local_optima else "",
                         verified=bool(ours.verification is not None and ours.verification.passed),
                         flow_defect=ours.verification.max_flow_defect if ours.verification is not None else math.nan))
        print(f"{i:2d} {group:11s} N={p.N:3d}  ours {j_ours:.8g} ({t_ours:.1f} s)  straight {j_single:.8g}  "
              f"IPOPT×{peer_starts} {j_peer:.8g} ({peer_own:.1f} s)", flush=True)
    return rows


def _rel(a: float, best: float) -> float:
    return (a - best) / abs(best) if math.isfinite(a) else math.inf


def summary(rows: list[dict], peer_starts: int) -> str:
    lines = ["| group | moves | ours at best | ours >1 % worse | IPOPT×K at best | straight line at best | "
             "median excess ours | max excess ours | median excess IPOPT | max excess IPOPT | "
             "median excess straight | ours wall [s] (median) | IPOPT own [s] (median) |", "|---" * 13 + "|"]
    for group in ("default arm", "ground", "other arm", "all"):
        sel = [r for r in rows if group in ("all", r["group"])]
        if not sel:
            continue
        ex = {k: np.array([_rel(r[k], r["best"]) for r in sel]) for k in ("ours", "ipopt", "single")}

        def at(k: str, e: dict = ex) -> int:
            return int(np.sum(e[k] <= 1e-6))

        worse = int(np.sum(ex["ours"] > 1e-2))
        lines.append(f"| {group} | {len(sel)} | {at('ours')} | {worse} | {at('ipopt')} | "
                     f"{at('single')} | {np.median(ex['ours']):.1e} | {np.max(ex['ours']):.3g} | "
                     f"{np.median(ex['ipopt']):.3g} | {np.max(ex['ipopt']):.3g} | {np.median(ex['single']):.3g} | "
                     f"{np.median([r['ours_s'] for r in sel]):.2f} | "
                     f"{np.median([r['ipopt_own_s'] for r in sel]):.2f} |")
    body = "\n".join(lines).replace("IPOPT×K", f"IPOPT×{peer_starts}")
    detail = ["| move | group | N | θ0 | θf | J ours | J straight line | J IPOPT | best path (ours) | "
              "flow defect (ours) | ours [s] | IPOPT own [s] |", "|---" * 12 + "|"]
    for r in rows:
        detail.append(f"| {r['move']} | {r['group']} | {r['N']} | ({r['theta0'][0]:.2f}, {r['theta0'][1]:.2f}) | "
                      f"({r['thetaf'][0]:.2f}, {r['thetaf'][1]:.2f}) | {r['ours']:.8g} | {r['single']:.6g} | "
                      f"{r['ipopt']:.8g} | {r['path']} | {r.get('flow_defect', math.nan):.2g} | {r['ours_s']:.2f} | "
                      f"{r['ipopt_own_s']:.2f} |")
    unresolved = [r for r in rows if r.get("flow_defect", 0.0) > 0.1]
    note = ("Moves whose returned optimum has a flow defect above 0.1 (the exact flow against the RK4 step over one "
            "interval: the transcription does not resolve the motion, and its optima — ours and IPOPT's — are partly "
            "artifacts of the integrator): " + (", ".join(
                f"{r['move']} ({r['flow_defect']:.2g}, ours {_rel(r['ours'], r['best']):.2g} from the best)"
                for r in unresolved) or "none") + ".")
    return body + "\n\n" + note + "\n\n" + "\n".join(detail)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for global_search_study.md and .json (with --seed S > 0: "
                                                 "global_search_study_seedS.md and .json)")
    ap.add_argument("--per-group", type=int, default=10, help="moves per group")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--peer-starts", type=int, default=40, help="IPOPT starts per move")
    ap.add_argument("--starts", type=int, default=None, help="our starts (default: the default search)")
    ap.add_argument("--peer-cache", help="JSON file keeping the peer's results between runs (read and updated)")
    args = ap.parse_args(argv)
    cache_path = Path(args.peer_cache) if args.peer_cache else None
    cache = json.loads(cache_path.read_text()) if cache_path is not None and cache_path.exists() else {}
    try:
        rows = run(args.per_group, args.seed, args.peer_starts, args.starts, cache)
    finally:
        if cache_path is not None:
            cache_path.write_text(json.dumps(cache, default=float), encoding="utf-8")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = "global_search_study" + (f"_seed{args.seed}" if args.seed else "")  # seed 0: the main study
    (out / f"{stem}.json").write_text(json.dumps(rows, indent=1, default=float), encoding="utf-8")
    text = (f"# The global search against IPOPT from {args.peer_starts} starts"
            + (f" (moves of seed {args.seed})" if args.seed else "") + "\n\n"
            + (__doc__ or "").split("\n\nRun:")[0].split("\n", 2)[2] + "\n\n" + summary(rows, args.peer_starts) + "\n")
    (out / f"{stem}.md").write_text(text.rstrip("\n") + "\n\n" + run_stamp() + "\n", encoding="utf-8")
    print(f"wrote {out / f'{stem}.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
