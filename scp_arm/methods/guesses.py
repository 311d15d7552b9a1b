"""Initial guesses for the local solvers: the default guess and deterministic via-point guesses.

The default guess of a joint-space problem is the acceleration-controlled minimum-energy QP on
the same grid (same boundary conditions, θ2 and velocity bounds), in closed form when none of
its inequalities binds, with torques by inverse dynamics under torque control.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidParameterError, UnsupportedProblemError
from ..model.arm import Array
from ..problem.definition import Constraints, ControlMode, JointBC, Objective, Problem
from ..problem.transcription import double_integrator_rollout, end_state_map
from ..results.result import Status
from .closed_form import min_energy_closed_form
from .time_optimal import time_lower_bound

__all__ = ["Guess", "guess_horizon", "initial_guess", "min_energy_closed_form", "path_class_guesses",
           "probe_guesses", "pumping_guesses", "resampled", "starting_guesses", "via_point_guess"]


@dataclass(frozen=True, eq=False)
class Guess:
    """An initial trajectory: x ``(N+1, 4)``, u ``(N, 2)``, and where it comes from."""

    name: str
    x: Array
    u: Array
    T: float  # the horizon the guess was built for [s] (free final time starts from it)
    how: str = ""


#: the initial guess of free final time is at least this × the lower bound: the minimum-energy
#: path in closed form then keeps the acceleration limits (its peak is 6|Δθ|/T², the bound's
#: bang-bang 4|Δθ|/T²: above √1.5 = 1.2247×), so no acceleration QP (CVXPY) is needed for it
GUESS_HORIZON_FACTOR = 1.25


def resampled(x: Array, u: Array, n: int, scale: float = 1.0) -> tuple[Array, Array]:
    """A trajectory of ``len(u)`` intervals on ``n`` uniform intervals of the same horizon: the
    states linearly interpolated at the new nodes (velocities times ``scale``: the old horizon over
    the new one, for the same path over another T), each new interval holding the control of the
    old interval it starts in. x ``(n+1, 4)``, u ``(n, 2)``."""
    n_old = u.shape[0]
    if n_old == n and scale == 1.0:
        return x, u
    s_old, s_new = np.linspace(0.0, 1.0, n_old + 1), np.linspace(0.0, 1.0, n + 1)
    xi = np.stack([np.interp(s_new, s_old, x[:, i]) for i in range(x.shape[1])], axis=1)
    xi[:, 2:] *= scale
    k = np.minimum((s_new[:-1] * n_old).astype(int), n_old - 1)
    return xi, u[k]


def guess_horizon(problem: Problem) -> float:
    """The horizon of the initial guess [s]: T, raised for free final time to
    :data:`GUESS_HORIZON_FACTOR` × the lower bound."""
    if problem.free_time:
        lb = time_lower_bound(problem)[0]
        if lb is not None:
            return max(problem.T, GUESS_HORIZON_FACTOR * lb)
    return problem.T


def via_point_guess(problem: Problem, vias: list[tuple[float, tuple[float, float]]], name: str) -> Guess:
    """The minimum-acceleration path through ``vias`` — (fraction of T, θ [rad]) pairs, passed
    without stopping — between the boundary conditions, in closed form (no bound is imposed);
    torques by inverse dynamics under torque control.

    Per joint the path minimises Σ‖u_k‖² subject to linear equations G u = r: the end velocity,
    the end position and the position at each via node m, θ_m = θ_0 + m h v_0 + h² Σ_{k<m}
    (m − k − ½) u_k; the solution is u = Gᵀ(GGᵀ)⁻¹r.
    """
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    n, h = problem.N, problem.h
    th0, v0 = np.asarray(problem.start.theta), np.asarray(problem.start.dtheta)
    k = np.arange(n)
    rows = list(end_state_map(n, h))
    rhs = [np.asarray(problem.goal.dtheta) - v0, np.asarray(problem.goal.theta) - th0 - n * h * v0]
    for frac, theta in vias:
        m = min(max(round(frac * n), 1), n - 1)
        rows.append(np.where(k < m, h * h * (m - k - 0.5), 0.0))
        rhs.append(np.asarray(theta, dtype=float) - th0 - m * h * v0)
    G, r = np.stack(rows), np.stack(rhs)
    u = G.T @ np.linalg.lstsq(G @ G.T, r, rcond=None)[0]  # (N, 2); lstsq: two vias on one node
    x = double_integrator_rollout(th0, v0, u, h)
    x[-1] = problem.goal.state
    if problem.control is ControlMode.TORQUE:
        u = problem.arm.inverse_dynamics(x[:-1, :2], x[:-1, 2:], u)
    where = ", ".join(f"θ = ({t[0]:.3g}, {t[1]:.3g}) at {f:.2g}T" for f, t in vias)
    return Guess(name, x, u, problem.T, f"minimum-acceleration path through {where}")


def _accel_qp(relaxed: Problem) -> tuple[Array, Array]:
    from .accel_qp import AccelQP

    res = AccelQP(relaxed).solve(verify_continuous=False)
    if res.status is not Status.OPTIMAL:  # without the acceleration and velocity limits
        rc = relaxed.constraints
        bare = Constraints(theta2_margin=rc.theta2_margin, theta1_limits=rc.theta1_limits,
                           theta2_limits=rc.theta2_limits)
        relaxed = relaxed.replace(constraints=bare)
        res = AccelQP(relaxed).solve(verify_continuous=False)
    if res.status is not Status.OPTIMAL:
        raise UnsupportedProblemError(f"no initial guess: the acceleration QP failed ({res.message})")
    return res.x, res.u


def initial_guess(problem: Problem) -> Guess:
    """The default guess ("direct") of a joint-space problem (see the module docstring)."""
    c = problem.constraints
    relaxed = problem.replace(
        control=ControlMode.ACCEL, objective=Objective.ENERGY, T=guess_horizon(problem),
        arm=problem.arm if problem.arm.fully_actuated else problem.arm.with_actuation("both"),
        constraints=Constraints(theta2_margin=c.theta2_margin, vmax=c.vmax, theta1_limits=c.theta1_limits,
                                theta2_limits=c.theta2_limits,
                                amax=c.amax if problem.control is ControlMode.ACCEL else None))
    closed = min_energy_closed_form(relaxed)
    x, u = closed if closed is not None else _accel_qp(relaxed)
    if problem.control is ControlMode.TORQUE:
        u = problem.arm.inverse_dynamics(x[:-1, :2], x[:-1, 2:], u)
        return Guess("direct", x, u, relaxed.T, "acceleration QP pushed through inverse dynamics")
    return Guess("direct", x, u, relaxed.T, "acceleration QP without the nonconvex constraints")


def _via(problem: Problem, name: str, via: tuple[float, float]) -> Guess | None:
    """Two default guesses of N/2 intervals joined at rest at ``via`` (None when a half is too
    short or the via point violates a bound)."""
    half = problem.N // 2
    if half < 2 or problem.N - half < 2:
        return None
    try:
        first = problem.replace(goal=JointBC(via, label="via"), N=half, T=problem.T * half / problem.N)
        second = problem.replace(start=JointBC(via, label="via"), N=problem.N - half,
                                 T=problem.T * (problem.N - half) / problem.N)
        g1, g2 = initial_guess(first), initial_guess(second)
    except (InvalidParameterError, UnsupportedProblemError):
        return None
    return Guess(name, np.vstack([g1.x, g2.x[1:]]), np.vstack([g1.u, g2.u]), problem.T,
                 f"two acceleration QPs joined at rest at θ = ({via[0]:.4g}, {via[1]:.4g}) at T/2")


#: the θ2 profiles of the path-class guesses: the via points' θ2 as functions of (mean θ2, fold)
_ELBOW_PROFILES: dict[str, Callable[[float, float], tuple[float, ...]]] = {
    "elbow as the ends": lambda mean, fold: (mean,),
    "forearm extended": lambda mean, fold: (0.0,),
    "forearm folded +": lambda mean, fold: (fold,),
    "forearm folded −": lambda mean, fold: (-fold,),
    "elbow flips + to −": lambda mean, fold: (fold, -fold),
    "elbow flips − to +": lambda mean, fold: (-fold, fold),
}
#: the upper-arm via angles of the path-class guesses: mean θ1 + j·π/4, j in this order
_SWING_STEPS = (0, -2, 2, -4, 4, -3, 3, -1, 1, -6, 6, -5, 5)


def _admissible(problem: Problem, theta: tuple[float, float]) -> bool:
    """Does the configuration satisfy the joint bounds and the ground (the static constraints)?"""
    c = problem.constraints
    for j, bounds in enumerate(c.angle_bounds):
        if bounds is not None and not bounds[0] <= theta[j] <= bounds[1]:
            return False
    if c.ground:
        arm = problem.arm
        low = min(float(arm.elbow_position(theta)[1]), float(arm.ee_position(theta)[1]))
        return low >= c.ground_margin
    return True


def path_class_guesses(problem: Problem) -> list[Guess]:
    """Guesses that cover the arm's path classes: the upper arm through θ1 = mean + j·π/4 at
    mid-move (j = −6..6: swinging down past hanging or up over the top, on either side, and
    around), crossed with the elbow's profile — as at the ends, extended, folded either way
    (0.3 rad short of the θ2 limit), or flipping from one fold to the other (two via points
    at T/3 and 2T/3). Via points that violate the θ2 bounds or the ground are left out."""
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    mean = 0.5 * (np.array(problem.start.theta) + np.array(problem.goal.theta))
    bounds = problem.constraints.theta2_bounds or (-math.pi, math.pi)
    fold = bounds[1] - 0.3
    out = []
    for j in _SWING_STEPS:
        th1 = float(mean[0]) + j * math.pi / 4
        for profile, elbow in _ELBOW_PROFILES.items():
            th2 = elbow(float(mean[1]), fold)
            fracs = (0.5,) if len(th2) == 1 else (1.0 / 3.0, 2.0 / 3.0)
            vias = [(f, (th1, t2)) for f, t2 in zip(fracs, th2)]
            if all(_admissible(problem, v) for _, v in vias):
                out.append(via_point_guess(problem, vias, f"θ1 via {th1:+.2f}, {profile}"))
    return out


def pumping_guesses(problem: Problem) -> list[Guess]:
    """Energy-pumping guesses for an underactuated arm (swing-ups): the upper arm swings about hanging
    (θ1 = −π/2) 1, 2 or 3 times with a growing amplitude, either way first, the elbow folding against
    the swing or with it (via points at j T/(k + 1)), before it reaches the goal. Inadmissible via points
    are left out; none for a fully driven arm (its straight and swing classes cover such moves)."""
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    if problem.arm.fully_actuated:
        return []
    bounds = problem.constraints.theta2_bounds or (-math.pi, math.pi)
    fold = min(bounds[1] - 0.3, 1.5)
    out = []
    for k in (1, 2, 3):
        for first in (1.0, -1.0):
            for phase in (1.0, -1.0):
                vias = []
                for j in range(1, k + 1):
                    side = first * (-1.0) ** (j - 1)
                    amp = math.pi * 0.9 * j / (k + 1)
                    vias.append((j / (k + 1), (-0.5 * math.pi + side * amp, phase * side * fold * j / (k + 1))))
                if all(_admissible(problem, v) for _, v in vias):
                    signs = ("+" if first > 0 else "−") + ("+" if phase > 0 else "−")
                    out.append(via_point_guess(problem, vias, f"pumping {k} swing{'s' * (k > 1)} {signs}"))
    return out


#: seed and count of the pseudo-random via-point guesses (deterministic: the same for every run)
_RANDOM_SEED, _RANDOM_STARTS = 20261214, 20
#: where the random via points fall: one at 0.3T..0.7T with θ1 within ±3π/2 of the mean, or two
#: (0.2T..0.4T and 0.6T..0.8T) with θ1 within ±π of it
_Kind = tuple[tuple[tuple[float, float], ...], float]  # (the via points' time ranges [fraction of T], θ1 reach)
_RANDOM_KINDS: dict[str, _Kind] = {"random single": (((0.3, 0.7),), 1.5 * math.pi),
                                   "random pair": (((0.2, 0.4), (0.6, 0.8)), math.pi)}


def random_via_guesses(problem: Problem, count: int = _RANDOM_STARTS, kinds: dict[str, _Kind] | None = None,
                       seed: int = _RANDOM_SEED) -> list[Guess]:
    """Seeded pseudo-random guesses through one via point or two (``kinds``: None for
    ``_RANDOM_KINDS``), ``count`` of each kind, θ2 anywhere within its bounds: the via times and
    angles between the structured classes, and the multi-swing and pumping motions they miss.
    Inadmissible via points are drawn again."""
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    mean1 = 0.5 * (problem.start.theta[0] + problem.goal.theta[0])
    lo, hi = problem.constraints.theta2_bounds or (-math.pi, math.pi)
    out: list[Guess] = []
    for k, (kind, (fracs, reach)) in enumerate((kinds or _RANDOM_KINDS).items()):
        rng = np.random.default_rng(seed + k)
        made = 0
        for _ in range(20 * count):
            if made >= count:
                break
            vias = [(float(rng.uniform(*frac)), (mean1 + float(rng.uniform(-reach, reach)),
                                                 float(rng.uniform(lo + 0.05, hi - 0.05)))) for frac in fracs]
            if all(_admissible(problem, v) for _, v in vias):
                out.append(via_point_guess(problem, vias, f"{kind} {made}"))
                made += 1
    return out


#: the further random guesses of the search's probes (scp_arm.search.global_search, the unscreened stage): one,
#: two or three via points, another seed
_PROBE_KINDS: dict[str, _Kind] = {"probe single": (((0.3, 0.7),), 1.5 * math.pi),
                                  "probe pair": (((0.2, 0.4), (0.6, 0.8)), math.pi),
                                  "probe triple": (((0.15, 0.35), (0.4, 0.6), (0.65, 0.85)), math.pi)}
_PROBE_SEED = 777


def probe_guesses(problem: Problem, count: int) -> list[Guess]:
    """``count`` seeded random via-point guesses of each of three kinds (through one, two or three
    via points), other than :func:`starting_guesses`' own: more draws of the lottery that an
    unresolved transcription's landscape is."""
    return random_via_guesses(problem, count, _PROBE_KINDS, _PROBE_SEED)


def starting_guesses(problem: Problem, limit: int | None = None, random: bool = True) -> list[Guess]:
    """Up to ``limit`` (None: all) deterministic initial guesses for one joint-space problem:

    1. "direct": :func:`initial_guess`;
    2. "folded": through a via point at T/2 with the forearm folded 0.3 rad short of the θ2
       limit on the side of the end states' mean θ2;
    3. "raised": through a via point at T/2 with the upper arm 0.6 rad above the mean θ1;
    4. … the path-class guesses (:func:`path_class_guesses`);
    5. … energy-pumping swings for an underactuated arm (:func:`pumping_guesses`);
    6. … the seeded random via-point guesses (:func:`random_via_guesses`), unless ``random`` is False.
    """
    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    cap = 10**6 if limit is None else limit
    mean = 0.5 * (np.array(problem.start.theta) + np.array(problem.goal.theta))
    margin = problem.constraints.theta2_margin if problem.constraints.theta2_margin is not None else 0.0
    fold = math.copysign(math.pi - margin - 0.3, mean[1] if mean[1] != 0 else 1.0)
    out = [initial_guess(problem)]
    for name, via in (("folded", (float(mean[0]), fold)), ("raised", (float(mean[0]) + 0.6, float(mean[1])))):
        if len(out) >= cap:
            return out
        g = _via(problem, name, via)
        if g is not None:
            out.append(g)
    if len(out) < cap:
        out += path_class_guesses(problem)[: cap - len(out)]
    if len(out) < cap:
        out += pumping_guesses(problem)[: cap - len(out)]
    if len(out) < cap and random:
        out += random_via_guesses(problem)[: cap - len(out)]
    return out
