"""CasADi/IPOPT on the same transcription: a cross-check and benchmark peer, never a solver of ours.

Requires the optional ``casadi`` package (extras ``test`` and ``bench``). Multiple shooting,
``substeps`` classic RK4 steps per interval, ZOH controls, the same objective, bounds and
boundary conditions as :func:`scp_arm.problem.nlp.build_nlp`; CasADi functions expanded to SX
(``expand=True``), IPOPT with MUMPS and its default options.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import UnsupportedProblemError
from ..model.arm import Arm, Array
from ..problem.definition import ControlMode, JointBC, Problem
from ..problem.nlp import build_nlp

__all__ = ["PEER_METHODS", "PEER_NAMES", "IpoptMultistart", "IpoptPeer", "IpoptResult", "ipopt_multistart",
           "peer_guesses", "solve_ipopt"]


@dataclass(frozen=True)
class IpoptResult:
    """IPOPT's answer: status string, objective J, x ``(N+1, 4)``, u ``(N, 2)``, times [s]."""

    status: str
    success: bool
    objective: float
    x: Array
    u: Array
    iterations: int
    build_time_s: float
    solve_time_s: float  # wall time of the solver call
    ipopt_time_s: float  # IPOPT's own time from its statistics (t_wall_total)
    multipliers: Array  # dynamics multipliers (N, 4)


def _mcg_sx(problem: Problem, x: Any) -> tuple[Any, ...]:
    """Symbolic M11, M12, M22 and the bias h1, h2 = c + g + damping of the arm at state x (CasADi SX),
    from the rigid arm's constants (:attr:`~scp_arm.model.arm.Arm.coefficients`)."""
    import casadi as ca

    arm = problem.arm
    if not isinstance(arm, Arm):
        raise UnsupportedProblemError("the CasADi peers write the rigid Arm's closed forms; "
                                      f"{type(arm).__qualname__} is a model of your own")
    co = arm.coefficients
    th1, th2, d1, d2 = x[0], x[1], x[2], x[3]
    c2, s2 = ca.cos(th2), ca.sin(th2)
    m11 = co.m11 + 2 * co.k * c2
    m12 = co.m12 + co.k * c2
    m22 = co.m22
    g2 = co.g2 * ca.cos(th1 + th2)
    h1 = -co.k * s2 * (2 * d1 * d2 + d2**2) + co.g1 * ca.cos(th1) + g2 + co.b1 * d1
    h2 = co.k * d1**2 * s2 + g2 + co.b2 * d2
    return m11, m12, m22, h1, h2


def _dynamics_sx(problem: Problem) -> Any:
    import casadi as ca

    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    if problem.control is ControlMode.ACCEL:
        acc = u
    else:
        m11, m12, m22, h1, h2 = _mcg_sx(problem, x)
        act = problem.arm.actuated
        r1, r2 = (u[0] if act[0] else 0) - h1, (u[1] if act[1] else 0) - h2
        det = m11 * m22 - m12 * m12
        acc = ca.vertcat((m22 * r1 - m12 * r2) / det, (-m12 * r1 + m11 * r2) / det)
    return ca.Function("f", [x, u], [ca.vertcat(x[2], x[3], acc)])


def _step_sx(problem: Problem) -> Any:
    """F(x, u, h): ``substeps`` classic RK4 steps of the model over h (CasADi SX)."""
    import casadi as ca

    if not isinstance(problem.substeps, int):
        raise ValueError("the peers take one substep count for every interval (a uniform grid), "
                         f"not {len(problem.substeps)} per-interval counts")
    f = _dynamics_sx(problem)
    xs, us, hs = ca.SX.sym("xs", 4), ca.SX.sym("us", 2), ca.SX.sym("hs")
    xk, dt = xs, hs / problem.substeps
    for _ in range(problem.substeps):
        k1 = f(xk, us)
        k2 = f(xk + dt / 2 * k1, us)
        k3 = f(xk + dt / 2 * k2, us)
        k4 = f(xk + dt * k3, us)
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [xs, us, hs], [xk])


def _constraints_sx(problem: Problem, X: Any, U: Any, H: Any) -> tuple[list[Any], list[Array], list[Array]]:
    """Dynamics, boundary conditions, ground and mixed limits: (g blocks, lower, upper bounds)."""
    import casadi as ca

    assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
    N, c, arm = problem.N, problem.constraints, problem.arm
    dyn = _step_sx(problem).map(N)(X[:, :N], U, ca.repmat(H, 1, N)) - X[:, 1:]
    g_list = [ca.vec(dyn), X[:, 0] - problem.start.state, X[:, N] - problem.goal.state]
    lbg, ubg = [np.zeros(4 * N + 8)], [np.zeros(4 * N + 8)]
    if c.ground:
        y_el = arm.l1 * ca.sin(X[0, :])
        y_ee = y_el + arm.l2 * ca.sin(X[0, :] + X[1, :])
        g_list += [ca.vec(y_el), ca.vec(y_ee)]
        lbg.append(np.full(2 * (N + 1), c.ground_margin))
        ubg.append(np.full(2 * (N + 1), np.inf))
    mixed = c.tau_max if problem.control is ControlMode.ACCEL else c.amax
    if mixed is not None:
        if problem.control is ControlMode.ACCEL:  # τ = M u + c + g, by symbolic inverse dynamics
            q_fun = _inverse_dynamics_sx(problem)
        else:
            xs, us = ca.SX.sym("xs", 4), ca.SX.sym("us", 2)
            q_fun = ca.Function("acc", [xs, us], [_dynamics_sx(problem)(xs, us)[2:]])
        g_list.append(ca.vec(q_fun.map(N)(X[:, :N], U)))
        lim = np.tile(np.asarray(mixed), N)
        lbg.append(-lim)
        ubg.append(lim)
    return g_list, lbg, ubg


#: the peers' NLP solvers: IPOPT (interior point, MUMPS), CasADi's sqpmethod with qrqp, and
#: FATROP (interior point with a Riccati-based linear solver, on the stage-wise form)
PEER_METHODS = ("ipopt", "sqpmethod", "fatrop")


def _stage_order(N: int) -> Array:
    """Indices of [x0, u0, x1, u1, …, xN] in our variable order [x0 … xN, u0 … u_{N−1}]."""
    nx = 4 * (N + 1)
    order = [np.r_[4 * k:4 * k + 4, nx + 2 * k:nx + 2 * k + 2] for k in range(N)] + [np.arange(4 * N, 4 * N + 4)]
    return np.concatenate(order)


def _fatrop_nlp(problem: Problem) -> tuple[dict[str, Any], np.ndarray]:
    """FATROP's form of a fixed-time problem without path constraints: stage-wise variables, the
    gap-closing constraints x_{k+1} − F(x_k, u_k) in stage order, the boundary conditions as bounds;
    (the NLP, the permutation from our variable order)."""
    import casadi as ca

    c = problem.constraints
    if problem.free_time or c.ground or c.amax is not None or c.tau_max is not None:
        raise ValueError("the FATROP peer takes fixed-time problems without ground or mixed limits")
    N, F = problem.N, _step_sx(problem)
    xs = [ca.SX.sym(f"x{k}", 4) for k in range(N + 1)]
    us = [ca.SX.sym(f"u{k}", 2) for k in range(N)]
    w = ca.vertcat(*[v for k in range(N) for v in (xs[k], us[k])], xs[N])
    gaps = ca.vertcat(*[xs[k + 1] - F(xs[k], us[k], problem.h) for k in range(N)])
    return {"x": w, "f": ca.sumsqr(ca.vertcat(*us)) / N, "g": gaps}, _stage_order(N)


def _sqp_options(tol: float, options: dict[str, Any] | None) -> dict[str, Any]:
    """CasADi's SQP with its active-set QP solver qrqp and the exact Hessian (the fastest SQP route), quiet."""
    return {"expand": True, "print_time": False, "print_header": False, "print_iteration": False,
            "print_status": False, "qpsol": "qrqp", "tol_pr": tol, "tol_du": tol, "max_iter": 200,
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                              "error_on_fail": False}, **(options or {})}


class IpoptPeer:
    """IPOPT (or, with ``method="sqpmethod"``, CasADi's SQP with the active-set QP solver qrqp and
    the exact Hessian) on one joint-space problem (energy or free final time), built once, solved
    from any guess.

    Bounds from :func:`scp_arm.problem.nlp.build_nlp` (θ2, velocities, direct control limits, h);
    ground (elbow and end effector y ≥ margin) and mixed limits (τ under acceleration control,
    θ̈ under torque control) as nonlinear inequalities at the nodes. ``options`` are added to
    IPOPT's (e.g. a warm start: small ``bound_push``, ``mu_init``).
    """

    def __init__(self, problem: Problem, *, print_level: int = 0, tol: float = 1e-10,
                 options: dict[str, Any] | None = None, method: str = "ipopt") -> None:
        import casadi as ca

        if method not in PEER_METHODS:
            raise ValueError(f"method must be one of {', '.join(PEER_METHODS)}")

        if not problem.joint_space:
            raise ValueError("the IPOPT peer handles joint-space problems (compile poses by IK first)")
        t0 = time.perf_counter()
        self.problem, self.method = problem, method
        self.order: np.ndarray | None = None  # FATROP's variable order, when it differs from ours
        if method == "fatrop":
            self._build_stagewise(problem, "fatrop", print_level, tol, options)
            self.build_time_s = time.perf_counter() - t0
            return
        c = problem.constraints
        if method == "sqpmethod" and not (problem.free_time or c.ground or c.amax is not None or c.tau_max is not None):
            # the stage-wise form, boundary conditions as bounds: qrqp's factorisations fill in far
            # less than on [vec(X), vec(U)] (N = 800: 477 against 1372 ms, the same 8 iterations)
            self._build_stagewise(problem, "sqpmethod", print_level, tol, options)
            self.build_time_s = time.perf_counter() - t0
            return
        N, free_time = problem.N, problem.free_time
        X, U = ca.SX.sym("X", 4, N + 1), ca.SX.sym("U", 2, N)
        H = ca.SX.sym("H") if free_time else problem.h
        g_list, lbg, ubg = _constraints_sx(problem, X, U, H)
        J = N * H if free_time else ca.sumsqr(U) / N
        w = ca.vertcat(ca.vec(X), ca.vec(U), H) if free_time else ca.vertcat(ca.vec(X), ca.vec(U))
        bounds = build_nlp(problem)
        self.lbx, self.ubx, self.lbg, self.ubg = bounds.z_lo, bounds.z_hi, np.concatenate(lbg), np.concatenate(ubg)
        nlp = {"x": w, "f": J, "g": ca.vertcat(*g_list)}
        if method == "ipopt":
            opts: dict[str, Any] = {"expand": True, "print_time": False,
                                    "ipopt": {"print_level": print_level, "sb": "yes", "tol": tol,
                                              "linear_solver": "mumps", **(options or {})}}
            self.solver = ca.nlpsol("ipopt", "ipopt", nlp, opts)
        else:
            self.solver = ca.nlpsol("sqp", "sqpmethod", nlp, _sqp_options(tol, options))
        self.build_time_s = time.perf_counter() - t0

    def _build_stagewise(self, problem: Problem, method: str, print_level: int, tol: float,
                         options: dict[str, Any] | None) -> None:
        """FATROP, or sqpmethod + qrqp, on the stage-wise form (:func:`_fatrop_nlp`)."""
        import casadi as ca

        assert isinstance(problem.start, JointBC) and isinstance(problem.goal, JointBC)
        nlp, self.order = _fatrop_nlp(problem)
        bounds = build_nlp(problem)
        lo, hi = bounds.z_lo.copy(), bounds.z_hi.copy()
        N = problem.N
        for at, state in ((0, problem.start.state), (4 * N, problem.goal.state)):  # the BCs as bounds
            lo[at:at + 4] = hi[at:at + 4] = state
        self.lbx, self.ubx = lo[self.order], hi[self.order]
        self.lbg = self.ubg = np.zeros(4 * N)
        if method == "fatrop":
            opts: dict[str, Any] = {"expand": True, "print_time": False, "structure_detection": "auto",
                    "equality": [True] * (4 * N),
                    "fatrop": {"print_level": print_level, "tol": tol, **(options or {})}}
            self.solver = ca.nlpsol("fatrop", "fatrop", nlp, opts)
        else:
            self.solver = ca.nlpsol("sqp", "sqpmethod", nlp, _sqp_options(tol, options))

    def solve(self, x_guess: Array, u_guess: Array, T_guess: float | None = None) -> IpoptResult:
        """The peer from x ``(N+1, 4)``, u ``(N, 2)`` (and T for free final time)."""
        problem = self.problem
        N = problem.N
        parts = [np.asarray(x_guess).ravel(), np.asarray(u_guess).ravel()]
        if problem.free_time:
            parts.append(np.array([(T_guess if T_guess is not None else problem.T) / N]))
        w0 = np.concatenate(parts)
        t1 = time.perf_counter()
        sol = self.solver(x0=w0 if self.order is None else w0[self.order], lbx=self.lbx, ubx=self.ubx,
                          lbg=self.lbg, ubg=self.ubg)
        wall = time.perf_counter() - t1
        stats = self.solver.stats()
        wopt, nx_all = np.asarray(sol["x"]).ravel(), 4 * (N + 1)
        if self.order is not None:
            ours = np.empty_like(wopt)
            ours[self.order] = wopt
            wopt = ours
        return IpoptResult(status=str(stats["return_status"]), success=bool(stats["success"]),
                           objective=float(sol["f"]), x=wopt[:nx_all].reshape(N + 1, 4),
                           u=wopt[nx_all:nx_all + 2 * N].reshape(N, 2), iterations=int(stats["iter_count"]),
                           build_time_s=self.build_time_s, solve_time_s=wall,
                           ipopt_time_s=float(stats.get("t_wall_total", stats.get("t_wall_solver", wall))),
                           multipliers=np.asarray(sol["lam_g"]).ravel()[: 4 * N].reshape(N, 4))


def solve_ipopt(problem: Problem, x_guess: Array, u_guess: Array, *, T_guess: float | None = None,
                print_level: int = 0, tol: float = 1e-10, options: dict[str, Any] | None = None) -> IpoptResult:
    """Build :class:`IpoptPeer` for ``problem`` and solve it once from the given guess."""
    return IpoptPeer(problem, print_level=print_level, tol=tol, options=options).solve(x_guess, u_guess, T_guess)


def _inverse_dynamics_sx(problem: Problem) -> Any:
    import casadi as ca

    x = ca.SX.sym("x", 4)
    a = ca.SX.sym("a", 2)
    m11, m12, m22, h1, h2 = _mcg_sx(problem, x)
    tau = ca.vertcat(m11 * a[0] + m12 * a[1] + h1, m12 * a[0] + m22 * a[1] + h2)
    return ca.Function("tau", [x, a], [tau])


@dataclass(frozen=True)
class IpoptMultistart:
    """The best of IPOPT runs from ``starts`` guesses: its result, every objective (NaN where
    IPOPT failed), and the summed times [s]."""

    best: IpoptResult | None
    objectives: tuple[float, ...]
    build_time_s: float
    ipopt_time_s: float  # IPOPT's own time, summed over the starts
    wall_time_s: float  # wall time of the solver calls, summed
    iterations: int  # IPOPT iterations, summed


def peer_guesses(problem: Problem, starts: int = 40, seed: int = 0) -> list[Any]:
    """The peer's own starts: the default guess, then seeded random minimum-acceleration paths
    through via points — θ1 ∈ [−2, 3] (wide), swings below hanging θ1 ∈ [−4.5, −1.6], the elbow
    on either side (θ2 of either sign within its bounds), and pairs of via points."""
    from ..methods.guesses import initial_guess, via_point_guess

    rng = np.random.default_rng(seed)
    lo, hi = problem.constraints.theta2_bounds or (-np.pi, np.pi)
    out = [initial_guess(problem)]
    for i in range(starts - 1):
        kind = i % 4
        th2 = rng.uniform(lo + 0.05, hi - 0.05)
        if kind == 0:
            vias = [(rng.uniform(0.3, 0.7), (rng.uniform(-2.0, 3.0), th2))]
        elif kind == 1:
            vias = [(rng.uniform(0.3, 0.7), (rng.uniform(-4.5, -1.6), th2))]
        elif kind == 2:
            vias = [(rng.uniform(0.3, 0.7), (rng.uniform(-2.0, 3.0), -th2))]
        else:
            vias = [(rng.uniform(0.2, 0.45), (rng.uniform(-4.5, 3.0), th2)),
                    (rng.uniform(0.55, 0.8), (rng.uniform(-4.5, 3.0), rng.uniform(lo + 0.05, hi - 0.05)))]
        out.append(via_point_guess(problem, vias, f"random {i}"))
    return out


def ipopt_multistart(problem: Problem, starts: int = 40, seed: int = 0, tol: float = 1e-10) -> IpoptMultistart:
    """IPOPT from each of :func:`peer_guesses`; the best successful run."""
    peer = IpoptPeer(problem, tol=tol)
    best, objs, own, wall, its = None, [], 0.0, 0.0, 0
    for g in peer_guesses(problem, starts, seed):
        r = peer.solve(g.x, g.u, g.T)
        its += r.iterations
        own += r.ipopt_time_s
        wall += r.solve_time_s
        objs.append(r.objective if r.success else float("nan"))
        if r.success and (best is None or r.objective < best.objective):
            best = r
    return IpoptMultistart(best, tuple(objs), peer.build_time_s, own, wall, its)


#: how the tables and figures name the peers
PEER_NAMES = {"ipopt": "IPOPT", "sqpmethod": "SQP + qrqp", "fatrop": "FATROP",
              "imports": "bare imports (numpy, scipy, clarabel)"}
