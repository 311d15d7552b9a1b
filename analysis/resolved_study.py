"""The default solve on the resolved problem against an IPOPT multistart on a resolved grid.

Seeded random rest-to-rest torque moves like the ones users bring (T ∈ [1.9, 3] s, N ∈ 40..100):
the default arm without ground, the default arm with the ground constraints, and random arms
(m1 ∈ [0.5, 5] kg, m2 ∈ [0.2, 3] kg, l1 ∈ [0.3, 0.8] m, l2 ∈ [0.2, 0.6] m) without ground. The
problem is N held torques under the arm's exact flow: our default ``solve`` (``flow_tol`` 1e-6,
per-interval RK4 substeps from the error estimate) against IPOPT from 40 starts of its own
(``peer_guesses``) on RK4 with ``--peer-substeps`` (16) uniform substeps, every IPOPT answer's
exact-flow defect measured. "Best" is the lowest J among the answers whose flow defect is at most
1e-6 (ours, IPOPT's, ours warm-started from IPOPT's best when it is not resolved, and, run with
``--peer-from``, every answer of the earlier run); a result is "at the best" within 1e-5 relative.

Run:  python analysis/resolved_study.py --out report [--per-group 12] [--seed 11] [--peer-cache FILE]
      [--ours-cache FILE] (--peer-only / --ours-only fill one cache: the two can run side by side)
      [--peer-from report/resolved_study.json] (an earlier run's IPOPT figures: ours re-run alone)
Writes DIR/resolved_study.md and DIR/resolved_study.json.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import global_search_study  # (the same move generator; analysis/ is on sys.path when run as a script)
import numpy as np

from scp_arm import Problem, Status, solve
from scp_arm._io import run_stamp
from scp_arm.results.verify import verify

FLOW_TOL = 1e-6
AT_BEST = 1e-5


def moves(seed: int = 11, per_group: int = 12) -> list[tuple[str, Problem]]:
    """Seeded random torque moves of the three groups (module docstring), T ∈ [1.9, 3] s, on the
    default (resolved) transcription."""
    return global_search_study.moves(seed, per_group, T_range=(1.9, 3.0), flow_tol=FLOW_TOL)


def _key(i: int, p: Problem, peer_starts: int, substeps: int) -> str:
    return (f"{i}:{p.N}:{p.T!r}:{peer_starts}:{substeps}:{p.start.theta}:{p.goal.theta}:{p.arm}:"  # type: ignore[union-attr]
            f"{p.constraints.ground}")


def peer(p: Problem, i: int, peer_starts: int, substeps: int, cache: dict, cache_file: Path | None = None) -> dict:
    """IPOPT×K on the uniform grid of ``substeps`` RK4 steps (flow_tol None there): best J, its flow
    defect, IPOPT's own time, and its trajectory, from ``cache`` when it has the move."""
    from scp_arm.outputs.peers import ipopt_multistart

    key = _key(i, p, peer_starts, substeps)
    if key not in cache:
        grid = p.replace(substeps=substeps, **({"flow_tol": None} if hasattr(p, "flow_tol") else {}))
        m = ipopt_multistart(grid, peer_starts, seed=i)
        b = m.best
        row: dict = {"J": math.inf, "flow_defect": math.inf, "own_s": m.ipopt_time_s, "build_s": m.build_time_s,
                     "x": None, "u": None}
        if b is not None:
            v = verify(grid, b.x, b.u, continuous=True, kkt=False)
            row.update(J=b.objective, flow_defect=v.max_flow_defect, x=b.x.tolist(), u=b.u.tolist())
        cache[key] = row
        if cache_file is not None:  # after every move: a long run can be stopped and resumed
            cache_file.write_text(json.dumps(cache, default=float), encoding="utf-8")
    return cache[key]


def ours_default(p: Problem, i: int, cache: dict, cache_file: Path | None = None) -> dict:
    """Our default ``solve`` of the move: J (inf unless optimal), status, flow defect, wall [s], the
    grid and the optima, from ``cache`` when it has the move."""
    key = _key(i, p, 0, 0)
    if key not in cache:
        t0 = time.perf_counter()
        ours = solve(p)
        t_ours = time.perf_counter() - t0
        v = ours.verification
        cache[key] = dict(J=ours.objective if ours.status is Status.OPTIMAL else math.inf, status=ours.status.value,
                          flow=v.max_flow_defect if v is not None else math.nan, wall_s=t_ours,
                          drift=v.open_loop_drift if v is not None else math.nan,
                          substeps=list(ours.problem.substeps) if isinstance(ours.problem.substeps, tuple)
                          else ours.problem.substeps, optima=len(ours.local_optima), optimality=ours.optimality,
                          iterations=ours.iterations)
        if cache_file is not None:
            cache_file.write_text(json.dumps(cache, default=float), encoding="utf-8")
    if "cli_s" not in cache[key]:
        cache[key]["cli_s"], cache[key]["cli_J"] = cli_wall(p)
        if cache_file is not None:
            cache_file.write_text(json.dumps(cache, default=float), encoding="utf-8")
    return cache[key]


def cli_args(p: Problem) -> list[str]:
    """The `scp-arm solve torque …` flags of the move."""
    a = p.arm
    args = ["solve", "torque", "--N", str(p.N), "--T", repr(p.T),
            "--theta0", *map(repr, p.start.theta), "--thetaf", *map(repr, p.goal.theta),  # type: ignore[union-attr]
            *arm_flags(a)]
    if p.constraints.tau_max is not None:
        args += ["--tau-max", *map(repr, p.constraints.tau_max)]
    return args + (["--ground"] if p.constraints.ground else ["--no-ground"])


def arm_flags(arm: object) -> list[str]:
    """The CLI flags of every parameter of an Arm that is not at the seed's default."""
    from scp_arm import Arm

    assert isinstance(arm, Arm)
    default, out = Arm().to_dict(), []
    for k, v in arm.to_dict().items():
        if k in ("m1", "m2", "l1", "l2") or v != default[k]:
            out += [f"--{k}", v if isinstance(v, str) else repr(v)]
    return out


def cli_wall(p: Problem) -> tuple[float, float]:
    """(wall [s] of the command as a process, start-up included; its J)."""
    import subprocess
    import sys

    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "scp_arm.cli", *cli_args(p), "--json", "-"], capture_output=True,
                         text=True, check=False)
    wall = time.perf_counter() - t0
    try:
        j = json.loads(out.stdout)["objective"]
    except (ValueError, KeyError):
        j = None
    return wall, math.inf if j is None else float(j)


def run(per_group: int, seed: int, peer_starts: int, peer_substeps: int, cache: dict,
        with_ours: bool = True, cache_file: Path | None = None, ours_cache: dict | None = None,
        ours_file: Path | None = None, with_peer: bool = True, only: range | None = None,
        ground_peer_starts: int | None = None, earlier: dict[int, dict] | None = None) -> list[dict]:
    """The study's rows; ``earlier`` (move → a row of an earlier run's resolved_study.json) replaces the
    peer by that run's IPOPT figures (its J, flow defect, own time and starts, ours warm-started from
    IPOPT's best then) and keeps its best resolved J among the references."""
    rows = []
    for i, (group, p) in enumerate(moves(seed, per_group)):
        if only is not None and i not in only:
            continue
        if not with_peer:  # ours only (filling its cache)
            o = ours_default(p, i, {} if ours_cache is None else ours_cache, ours_file)
            print(f"{i:2d} {group:11s} N={p.N:3d} T={p.T:.2f}  ours {o['J']:.8g} ({o['wall_s']:.1f} s, "
                  f"flow {o['flow']:.1e}, {o['status']}; CLI {o['cli_s']:.1f} s, J {o['cli_J']:.8g})", flush=True)
            continue
        k_starts = ground_peer_starts if group == "ground" and ground_peer_starts else peer_starts
        old = earlier.get(i) if earlier is not None else None
        if old is not None:
            if (old["N"], old["T"], tuple(old["theta0"]), tuple(old["thetaf"])) != (
                    p.N, p.T, tuple(p.start.theta), tuple(p.goal.theta)):  # type: ignore[union-attr]
                raise SystemExit(f"--peer-from: move {i} is another move there")
            k_starts = old["ipopt_starts"]
            ip = dict(J=old["ipopt"], flow_defect=old["ipopt_flow"], own_s=old["ipopt_own_s"], x=None, u=None)
        else:
            ip = peer(p, i, k_starts, peer_substeps, cache, cache_file)
        row = dict(move=i, group=group, N=p.N, T=p.T, theta0=p.start.theta, thetaf=p.goal.theta,  # type: ignore[union-attr]
                   arm=[p.arm.m1, p.arm.m2, p.arm.l1, p.arm.l2], ipopt=ip["J"], ipopt_flow=ip["flow_defect"],
                   ipopt_own_s=ip["own_s"], ipopt_starts=k_starts)
        if with_ours:
            o = ours_default(p, i, {} if ours_cache is None else ours_cache, ours_file)
            t_ours, fd, j_ours = o["wall_s"], o["flow"], o["J"]
            j_warm = math.inf  # ours from IPOPT's best, resolved: a second resolved value of its basin
            if old is not None:
                j_warm = old["ours_warm_from_ipopt"]
            elif ip["x"] is not None:
                w = solve(p, guess=(np.asarray(ip["x"]), np.asarray(ip["u"])))
                j_warm = w.objective if w.status is Status.OPTIMAL else math.inf
            ipopt_resolved = ip["J"] if ip["flow_defect"] <= FLOW_TOL else math.inf
            best = min(j_ours, j_warm, ipopt_resolved, old["best"] if old is not None else math.inf)
            row.update(ours=j_ours, ours_status=o["status"], ours_flow=fd, ours_s=t_ours, ours_drift=o["drift"],
                       cli_s=o["cli_s"], cli_J=o["cli_J"],
                       ours_warm_from_ipopt=j_warm, ipopt_resolved=ipopt_resolved, best=best,
                       substeps=o["substeps"], optima=o["optima"], optimality=o["optimality"],
                       ours_iterations=o["iterations"])
            print(f"{i:2d} {group:11s} N={p.N:3d} T={p.T:.2f}  ours {j_ours:.8g} ({t_ours:.1f} s, flow {fd:.1e})  "
                  f"IPOPT×{k_starts} {ip['J']:.8g} (flow {ip['flow_defect']:.1e}, {ip['own_s']:.1f} s)  "
                  f"from IPOPT {j_warm:.8g}", flush=True)
        else:
            print(f"{i:2d} {group:11s} N={p.N:3d} T={p.T:.2f}  IPOPT×{k_starts} {ip['J']:.8g} "
                  f"(flow {ip['flow_defect']:.1e}, {ip['own_s']:.1f} s)", flush=True)
        rows.append(row)
    return rows


def _rel(a: float, best: float) -> float:
    return (a - best) / abs(best) if math.isfinite(a) else math.inf


def summary(rows: list[dict], peer_starts: int, peer_substeps: int) -> str:
    ex = np.array([_rel(r["ours"], r["best"]) for r in rows])
    opt = sum(r["ours_status"] == "optimal" and r["ours_flow"] <= FLOW_TOL for r in rows)
    walls = np.array([r["ours_s"] for r in rows])
    cli = np.array([r["cli_s"] for r in rows])
    lines = [
        f"* moves: {len(rows)}; ours optimal with flow defect <= {FLOW_TOL:g}: {opt} of {len(rows)}",
        f"* ours within {AT_BEST:g} relative of the best resolved J: {int(np.sum(ex <= AT_BEST))} of {len(rows)}; "
        f"more than 1 % above it: {int(np.sum(ex > 1e-2))}; max excess {np.max(ex):.3g}",
        f"* wall per move, ours (`solve(p)` in one process, 2 workers): median {np.median(walls):.2f} s, "
        f"max {np.max(walls):.2f} s (sum {np.sum(walls):.0f} s); the CLI (`scp-arm solve torque …` as a process, "
        f"start-up included): median {np.median(cli):.2f} s, max {np.max(cli):.2f} s; its J equal to the in-process "
        f"one on {sum(abs(r['cli_J'] - r['ours']) <= 1e-9 * abs(r['ours']) for r in rows)} of {len(rows)}",
    ]
    table = ["| group | moves | IPOPT starts | ours optimal, resolved | ours at best | ours > 1 % above | "
             "IPOPT resolved | IPOPT at best | ours [s] median | ours [s] sum | IPOPT own [s] median | "
             "IPOPT own [s] sum | IPOPT / ours (sums) |", "|---" * 13 + "|"]
    groups = sorted({r["group"] for r in rows}, key=[r["group"] for r in rows].index) + ["all"]
    for g in groups:
        sel = [r for r in rows if g in ("all", r["group"])]
        e = np.array([_rel(r["ours"], r["best"]) for r in sel])
        ei = np.array([_rel(r["ipopt_resolved"], r["best"]) for r in sel])
        w = np.array([r["ours_s"] for r in sel])
        o = np.array([r["ipopt_own_s"] for r in sel])
        ks = sorted({r.get("ipopt_starts", peer_starts) for r in sel})
        table.append(
            f"| {g} | {len(sel)} | {'/'.join(map(str, ks))} | "
            f"{sum(r['ours_status'] == 'optimal' and r['ours_flow'] <= FLOW_TOL for r in sel)} | "
            f"{int(np.sum(e <= AT_BEST))} | {int(np.sum(e > 1e-2))} | "
            f"{sum(r['ipopt_flow'] <= FLOW_TOL for r in sel)} | {int(np.sum(ei <= AT_BEST))} | "
            f"{np.median(w):.2f} | {np.sum(w):.0f} | {np.median(o):.2f} | {np.sum(o):.0f} | "
            f"{np.sum(o) / np.sum(w):.1f} |")
    detail = ["| move | group | N | T [s] | θ0 | θf | J ours | flow defect ours | substeps ours | J IPOPT | "
              "flow defect IPOPT | J ours from IPOPT's | best | ours [s] | IPOPT own [s] |", "|---" * 15 + "|"]
    for r in rows:
        sub = r["substeps"]
        grid = f"{min(sub)}–{max(sub)} ({sum(sub)})" if isinstance(sub, list) else str(sub)
        detail.append(f"| {r['move']} | {r['group']} | {r['N']} | {r['T']:.3f} | "
                      f"({r['theta0'][0]:.3f}, {r['theta0'][1]:.3f}) | ({r['thetaf'][0]:.3f}, {r['thetaf'][1]:.3f}) | "
                      f"{r['ours']:.8g} | {r['ours_flow']:.1e} | {grid} | {r['ipopt']:.8g} | {r['ipopt_flow']:.1e} | "
                      f"{r['ours_warm_from_ipopt']:.8g} | {r['best']:.8g} | {r['ours_s']:.2f} | "
                      f"{r['ipopt_own_s']:.2f} |")
    return "\n".join(lines) + "\n\n" + "\n".join(table) + "\n\n" + "\n".join(detail)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--out", help="folder for resolved_study.md and .json")
    ap.add_argument("--per-group", type=int, default=12, help="moves per group")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--peer-starts", type=int, default=40, help="IPOPT starts per move")
    ap.add_argument("--peer-substeps", type=int, default=16, help="IPOPT's uniform RK4 substeps per interval")
    ap.add_argument("--peer-cache", help="JSON file keeping the peer's results between runs (read and updated)")
    ap.add_argument("--peer-only", action="store_true", help="fill the peer cache only")
    ap.add_argument("--ours-cache", help="JSON file keeping our default solves between runs (read and updated)")
    ap.add_argument("--ours-only", action="store_true", help="fill our cache only")
    ap.add_argument("--moves", help="A:B, only the moves A..B-1 (to fill caches in parallel)")
    ap.add_argument("--ground-peer-starts", type=int, help="IPOPT starts for the ground group (default: --peer-starts)")
    ap.add_argument("--peer-from", help="an earlier run's resolved_study.json: its IPOPT figures instead of running "
                    "the peer again, its best resolved J kept among the references")
    args = ap.parse_args(argv)
    earlier = None
    if args.peer_from:
        earlier = {r["move"]: r for r in json.loads(Path(args.peer_from).read_text(encoding="utf-8"))}
    cache_path = Path(args.peer_cache) if args.peer_cache else None
    cache = json.loads(cache_path.read_text()) if cache_path is not None and cache_path.exists() else {}
    ours_path = Path(args.ours_cache) if args.ours_cache else None
    ours_cache = json.loads(ours_path.read_text()) if ours_path is not None and ours_path.exists() else {}
    try:
        rows = run(args.per_group, args.seed, args.peer_starts, args.peer_substeps, cache, not args.peer_only,
                   cache_path, ours_cache, ours_path, with_peer=not args.ours_only,
                   only=range(*map(int, args.moves.split(":"))) if args.moves else None,
                   ground_peer_starts=args.ground_peer_starts, earlier=earlier)
    finally:
        if cache_path is not None and not args.ours_only:
            cache_path.write_text(json.dumps(cache, default=float), encoding="utf-8")
    if args.peer_only or args.ours_only or not args.out:
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    slim = [{k: v for k, v in r.items()} for r in rows]
    (out / "resolved_study.json").write_text(json.dumps(slim, indent=1, default=float), encoding="utf-8")
    text = ("# The default solve on the resolved problem against IPOPT from "
            f"{args.peer_starts} starts on {args.peer_substeps} RK4 substeps\n\n"
            + (__doc__ or "").split("\n\nRun:")[0].split("\n", 2)[2] + "\n\n"
            + summary(rows, args.peer_starts, args.peer_substeps) + "\n")
    (out / "resolved_study.md").write_text(text.rstrip("\n") + "\n\n" + run_stamp() + "\n", encoding="utf-8")
    print(f"wrote {out / 'resolved_study.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
