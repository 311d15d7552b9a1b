"""Torque moves on other rigid arms (issue 42): the default search against IPOPT from many starts.

Seeded random rest-to-rest minimum-energy moves of random rigid two-link arms like the ones labs
bring — link inertias, centres of mass off the link ends, a tip payload, viscous damping, motor
armature; a third horizontal (g = 0), a third with torque limits — T ∈ [1.5, 3] s, N ∈ 40..80, the
θ2 margin 0.1, no ground. Our default ``solve`` (resolved to flow_tol 1e-6) against IPOPT from
``--peer-starts`` (20) starts of its own on 16 uniform RK4 substeps, every answer's exact-flow defect
measured (``resolved_study.peer`` and ``resolved_study.ours_default``). "Best" is the lowest J among
the answers resolved to 1e-6 (IPOPT's best warm-started by one local solve of ours on the resolved
problem when its own is not); a move is "at the best" within 1e-5 relative, "> 1 %" above it by more.

Run:  python analysis/rigid_arm_study.py --out report [--moves 12] [--seed 42] [--peer-starts 20]
      [--cache FILE]
Writes DIR/rigid_arm_study.md and DIR/rigid_arm_study.json.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import resolved_study  # (analysis/ is on sys.path when run as a script)

from scp_arm import Arm, Constraints, InvalidParameterError, JointBC, Problem, Status, preset, solve
from scp_arm._io import run_stamp

AT_BEST, OFF = 1e-5, 1e-2


def random_arm(rng: np.random.Generator, kind: str) -> Arm:
    """A random rigid arm: masses, lengths, centres of mass, inertias, payload, damping, armature."""
    m1, m2 = float(rng.uniform(0.5, 5.0)), float(rng.uniform(0.2, 3.0))
    l1, l2 = float(rng.uniform(0.3, 0.8)), float(rng.uniform(0.2, 0.6))
    return Arm(m1=m1, m2=m2, l1=l1, l2=l2, g=0.0 if kind == "horizontal" else 9.81,
               lc1=float(rng.uniform(0.3, 0.9)) * l1, lc2=float(rng.uniform(0.3, 0.9)) * l2,
               I1=float(rng.uniform(0.3, 1.0)) * m1 * l1 * l1 / 12, I2=float(rng.uniform(0.3, 1.0)) * m2 * l2 * l2 / 12,
               payload=float(rng.choice([0.0, rng.uniform(0.1, 1.0)])), b1=float(rng.uniform(0.0, 0.5)),
               b2=float(rng.uniform(0.0, 0.3)), J1=float(rng.uniform(0.0, 0.05)), J2=float(rng.uniform(0.0, 0.02)))


def moves(seed: int = 42, count: int = 12) -> list[tuple[str, Problem]]:
    """Seeded moves, the kinds in turn: under gravity, horizontal, under gravity with |τ_i| limited to
    1.2–2 × the largest static torque of the two ends."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, Problem]] = []
    kinds = ("gravity", "horizontal", "torque-limited")
    while len(out) < count:
        kind = kinds[len(out) % 3]
        arm = random_arm(rng, kind)
        a = (float(rng.uniform(-0.5, math.pi + 0.5)), float(rng.uniform(-2.8, 2.8)))
        b = (float(rng.uniform(-0.5, math.pi + 0.5)), float(rng.uniform(-2.8, 2.8)))
        limit = None
        if kind == "torque-limited":
            static = np.maximum(np.abs(arm.gravity(a)), np.abs(arm.gravity(b)))
            limit = tuple(float(v) for v in np.maximum(static, 0.5) * rng.uniform(1.2, 2.0))
        try:
            p = preset("torque", arm, N=int(rng.integers(40, 81)), T=float(rng.uniform(1.5, 3.0)),
                       start=JointBC(a, label="theta0"), goal=JointBC(b, label="thetaf"),
                       constraints=Constraints(tau_max=limit))
        except InvalidParameterError:
            continue
        out.append((kind, p))
    return out


def run(seed: int, count: int, peer_starts: int, cache: dict, cache_file: Path | None) -> list[dict]:
    rows = []
    for i, (kind, p) in enumerate(moves(seed, count)):
        t0 = time.perf_counter()
        ours = resolved_study.ours_default(p, i, cache, cache_file)
        ip = resolved_study.peer(p, i, peer_starts, 16, cache, cache_file)
        candidates = [ours["J"]] + ([ip["J"]] if ip["flow_defect"] <= 1e-6 else [])
        if ip["x"] is not None and ip["flow_defect"] > 1e-6:  # IPOPT's best, resolved by one local solve
            warm = solve(p, guess=(np.asarray(ip["x"]), np.asarray(ip["u"])))
            if warm.status is Status.OPTIMAL:
                candidates.append(warm.objective)
        best = min(candidates)
        excess = (ours["J"] - best) / best if math.isfinite(best) else math.nan
        rows.append(dict(move=i, kind=kind, N=p.N, T=p.T, arm=p.arm.to_dict(), theta0=p.start.theta,  # type: ignore[union-attr]
                         thetaf=p.goal.theta, tau_max=p.constraints.tau_max, ours=ours["J"],  # type: ignore[union-attr]
                         ours_status=ours["status"], ours_flow=ours["flow"], ours_s=ours["wall_s"],
                         ipopt=ip["J"], ipopt_flow=ip["flow_defect"], ipopt_own_s=ip["own_s"], best=best,
                         excess=excess, at_best=bool(excess <= AT_BEST), off=bool(excess > OFF)))
        print(f"move {i:2d} {kind:14s} ours {ours['J']:.8g} ({ours['status']}, {ours['wall_s']:.1f} s)  "
              f"IPOPT×{peer_starts} {ip['J']:.8g} (flow {ip['flow_defect']:.1e})  excess {excess:.2e}  "
              f"[{time.perf_counter() - t0:.0f} s]", flush=True)
    return rows


def write(rows: list[dict], out: Path, peer_starts: int, seed: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "rigid_arm_study.json").write_text(json.dumps(rows, indent=1, default=float) + "\n", encoding="utf-8")
    n, at, off = len(rows), sum(r["at_best"] for r in rows), sum(r["off"] for r in rows)
    opt = sum(r["ours_status"] == "optimal" and r["ours_flow"] <= 1e-6 for r in rows)
    lines = [run_stamp(), "# Torque moves on other rigid arms", "",
             f"{n} seeded moves (seed {seed}) of random rigid arms (inertias, centres of mass off the link ends, "
             "payload, damping, armature; a third horizontal, a third torque-limited): our default `solve` "
             f"against IPOPT from {peer_starts} starts on 16 uniform RK4 substeps (analysis/rigid_arm_study.py). "
             f"Ours optimal and resolved (flow defect ≤ 1e-6): {opt} of {n}; at the best resolved J known "
             f"(within 1e-5): {at} of {n}; more than 1 % above it: {off}.", "",
             "| move | kind | N | T [s] | ours J | ours [s] | IPOPT best J | its flow defect | IPOPT own [s] | "
             "best resolved J | ours − best (rel.) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['move']} | {r['kind']} | {r['N']} | {r['T']:.3f} | {r['ours']:.8g} | {r['ours_s']:.1f} | "
                     f"{r['ipopt']:.8g} | {r['ipopt_flow']:.1e} | {r['ipopt_own_s']:.0f} | {r['best']:.8g} | "
                     f"{r['excess']:.1e} |")
    (out / "rigid_arm_study.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("report"))
    ap.add_argument("--moves", type=int, default=12)
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--peer-starts", type=int, default=20)
    ap.add_argument("--cache", type=Path, default=None, help="a JSON cache of both sides (resumable)")
    args = ap.parse_args()
    cache = json.loads(args.cache.read_text()) if args.cache is not None and args.cache.exists() else {}
    rows = run(args.seed, args.moves, args.peer_starts, cache, args.cache)
    write(rows, args.out, args.peer_starts, args.seed)


if __name__ == "__main__":
    main()
