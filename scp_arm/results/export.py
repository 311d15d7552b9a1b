"""A planned motion as a robot controller reads it: time-stamped joint positions, velocities,
accelerations and efforts at the controller's rate, optionally with the feedback gains that keep it
on track — as CSV, JSON or a ROS ``trajectory_msgs/JointTrajectory`` (JSON with ROS's field names).

The rows are at t = i/rate (i = 0, 1, …) and at every node time, T included. q, q̇ are the exact
flow (:meth:`~scp_arm.results.result.Result.sample`); the control is the held one of the interval a
time starts (u_{N−1} at T). Under torque control τ is the held torque and q̈ = M⁻¹(Bτ − h) the
arm's forward dynamics; under acceleration control q̈ is the held acceleration and τ = M q̈ + h its
inverse dynamics (the feed-forward torques of the arm it was planned for). With gains, K(t) ``(2, 4)``
is the time-varying LQR of :meth:`~scp_arm.results.result.Result.tracking` on the interval holding
t, and the law is u = u_ff(t) − K(t)(x − x_nom(t)) with x_nom(t) = (q, q̇) of the row: τ itself under
torque control, q̈ through the inverse dynamics (computed torque) under acceleration control.
:func:`replay` runs a stream on the arm, the controls held at the export rate.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from ..model.arm import Array
from ..model.base import Manipulator
from ..problem.definition import ControlMode
from ..problem.state_space import TorqueModel
from ..status import Status

__all__ = ["FORMATS", "JOINT_NAMES", "TrajectoryExport", "export_trajectory", "replay"]

#: the joints' names in every format
JOINT_NAMES = ("shoulder", "elbow")
#: the formats :meth:`TrajectoryExport.text` writes
FORMATS = ("csv", "json", "joint-trajectory")
#: two sample times closer than this [s] are one row (a node time on the rate's grid)
MERGE_TOL = 1e-12
UNITS = {"t": "s", "q": "rad", "qd": "rad/s", "qdd": "rad/s²", "tau": "N·m",
         "K": "N·m/rad, N·m·s/rad (torque control) or 1/s², 1/s (acceleration control)"}


@dataclass(frozen=True, eq=False)
class TrajectoryExport:
    """The sampled motion: times ``t`` ``(M,)`` [s], ``q``, ``qd``, ``qdd``, ``tau`` ``(M, 2)``, and with
    gains ``K`` ``(M, 2, 4)``; ``control`` ("torque" or "accel": what the gains correct), ``rate_hz``,
    the result's problem name, N and T [s]."""

    t: Array
    q: Array
    qd: Array
    qdd: Array
    tau: Array
    K: Array | None
    control: str
    rate_hz: float
    problem: str
    N: int
    T: float

    @property
    def nominal(self) -> Array:
        """x_nom(t) = (q, q̇) of each row, ``(M, 4)``."""
        return np.hstack([self.q, self.qd])

    @property
    def feedforward(self) -> Array:
        """The control the gains correct: τ (torque control) or q̈ (acceleration control), ``(M, 2)``."""
        return self.tau if self.control == ControlMode.TORQUE.value else self.qdd

    def header(self) -> list[str]:
        """The comment lines of the CSV (without the leading '# ')."""
        gains = ("; with gains K (2 × 4, row-major K11..K24) of u = u_ff − K (x − x_nom), x = (q1, q2, qd1, qd2), "
                 f"u = {'tau' if self.control == 'torque' else 'qdd'}; the nominal state x_nom in qn1..qdn2"
                 if self.K is not None else "")
        return [f"scp_arm trajectory export: {self.problem}, {self.control} control, N = {self.N}, T = {self.T!r} s, "
                f"{len(self.t)} rows at {self.rate_hz:g} Hz and every node",
                f"joints: {', '.join(JOINT_NAMES)}; units: t [s], q [rad], qd [rad/s], qdd [rad/s²], tau [N·m]"
                + gains]

    def columns(self) -> list[str]:
        cols = ["t", "q1", "q2", "qd1", "qd2", "qdd1", "qdd2", "tau1", "tau2"]
        if self.K is not None:
            cols += [f"K{i}{j}" for i in (1, 2) for j in (1, 2, 3, 4)] + ["qn1", "qn2", "qdn1", "qdn2"]
        return cols

    def table(self) -> Array:
        """The rows of :meth:`columns`, ``(M, 9)`` or ``(M, 21)``."""
        parts = [self.t[:, None], self.q, self.qd, self.qdd, self.tau]
        if self.K is not None:
            parts += [self.K.reshape(-1, 8), self.nominal]
        return np.hstack(parts)

    def csv(self) -> str:
        lines = [f"# {h}" for h in self.header()] + [",".join(self.columns())]
        lines += [",".join(repr(float(v)) for v in row) for row in self.table()]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"format": "scp_arm trajectory export", "problem": self.problem, "control": self.control,
                             "N": self.N, "T": self.T, "rate_hz": self.rate_hz, "joint_names": list(JOINT_NAMES),
                             "units": UNITS, "t": self.t.tolist(), "q": self.q.tolist(), "qd": self.qd.tolist(),
                             "qdd": self.qdd.tolist(), "tau": self.tau.tolist()}
        if self.K is not None:
            d["K"] = self.K.tolist()
            d["nominal"] = self.nominal.tolist()
        return d

    def joint_trajectory(self) -> dict[str, Any]:
        """A ROS ``trajectory_msgs/JointTrajectory`` as a dict (ROS 2's ``builtin_interfaces/Duration``:
        ``sec``, ``nanosec``); the gains, when given, in a ``feedback`` block beside it."""
        points = []
        for i, t in enumerate(self.t):
            sec = math.floor(t)
            nanosec = round((t - sec) * 1e9)
            if nanosec >= 1_000_000_000:
                sec, nanosec = sec + 1, nanosec - 1_000_000_000
            points.append({"positions": self.q[i].tolist(), "velocities": self.qd[i].tolist(),
                           "accelerations": self.qdd[i].tolist(), "effort": self.tau[i].tolist(),
                           "time_from_start": {"sec": sec, "nanosec": nanosec}})
        d: dict[str, Any] = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
                             "joint_names": list(JOINT_NAMES), "points": points}
        if self.K is not None:
            d["feedback"] = {"law": "u = u_ff - K (x - x_nom), x = (positions, velocities)",
                             "u": "effort" if self.control == "torque" else "accelerations", "K": self.K.tolist()}
        return d

    def text(self, fmt: str) -> str:
        """The export in format ``fmt`` (:data:`FORMATS`)."""
        if fmt == "csv":
            return self.csv()
        if fmt == "json":
            return json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"
        if fmt == "joint-trajectory":
            return json.dumps(self.joint_trajectory(), indent=1, allow_nan=False) + "\n"
        raise InvalidParameterError("format", fmt, f"must be one of {', '.join(FORMATS)}")


def sample_times(T: float, n: int, rate_hz: float) -> Array:
    """i/rate for i = 0, 1, … up to T and every node time k T/N (T included), sorted; a rate time within
    MERGE_TOL of a node time is that node's (its row is then the node exactly)."""
    grid = np.arange(math.floor(T * rate_hz * (1 + 1e-12)) + 1) / rate_hz
    nodes = np.linspace(0.0, T, n + 1)
    k = np.clip(np.searchsorted(nodes, grid), 1, n)
    near = np.minimum(np.abs(grid - nodes[k - 1]), np.abs(grid - nodes[k]))
    return np.sort(np.concatenate([nodes, grid[(near > MERGE_TOL) & (grid < T)]]))


def export_trajectory(result: Any, rate_hz: float, *, gains: bool = False, Q: Any = None, R: Any = None,
                      Qf: Any = None) -> TrajectoryExport:
    """The motion of ``result`` (a :class:`~scp_arm.results.result.Result`) at ``rate_hz`` [Hz] and every
    node (module docstring); ``gains``: with the time-varying LQR's K (weights ``Q``, ``R``, ``Qf`` as
    :meth:`Result.tracking` takes them).

    Parameters
    ----------
    result : Result
        An optimal joint-space result (a pose problem's: export its best branch's result).
    rate_hz : float
        The controller's rate [Hz], finite and at least the grid's N/T.
    gains : bool, default False
        Add K(t) ``(M, 2, 4)`` of the time-varying LQR (:meth:`Result.tracking`).
    Q, R, Qf : array_like or None
        The LQR's weights, as :meth:`Result.tracking` takes them (None: Bryson's rule).

    Returns
    -------
    TrajectoryExport
        Rows at i/rate_hz and at every node: t ``(M,)`` [s], q, qd, qdd, tau ``(M, 2)`` [rad, rad/s,
        rad/s², N·m], K ``(M, 2, 4)`` or None.

    Raises
    ------
    InvalidParameterError
        A result that is not optimal (with its reason) or not joint-space, or a rate that is not a
        finite number ≥ N/T (a slower stream cannot hold each interval's control)."""
    # (a Result: this module is imported by Result.export, so it takes the result by its fields)
    if not all(hasattr(result, a) for a in ("status", "problem", "sample", "sample_controls", "tracking")):
        raise InvalidParameterError("result", type(result).__name__, "must be a Result")
    if result.status is not Status.OPTIMAL:
        raise InvalidParameterError("result", result.status.value, f"must be optimal to be exported (a motion that is "
                                    f"not a verified optimum is not run on an arm): {result.message}")
    if not result.problem.joint_space:
        raise InvalidParameterError("result", result.problem.name, "must be a joint-space problem's (a pose "
                                    "problem's answer: export the result of its best branch)")
    try:
        rate = float(rate_hz)
    except (TypeError, ValueError):
        raise InvalidParameterError("rate_hz", rate_hz, "must be a number > 0 [Hz]") from None
    node_rate = result.N / result.T
    if not (math.isfinite(rate) and rate > 0):
        raise InvalidParameterError("rate_hz", rate_hz, "must be a finite number > 0 [Hz]")
    if rate < node_rate * (1 - 1e-12):
        raise InvalidParameterError("rate_hz", rate_hz, f"must be at least the grid's rate N/T = {node_rate:.6g} Hz "
                                    "(a slower stream cannot hold each interval's control)")
    p = result.problem
    ts = sample_times(result.T, result.N, rate)
    x = result.sample(ts)
    u = result.sample_controls(ts)
    arm = p.arm
    if p.control is ControlMode.TORQUE:
        tau = u * np.asarray(arm.actuated, dtype=float)
        qdd = arm.joint_acceleration(x, tau)
    else:
        qdd = u
        tau = arm.inverse_dynamics(x[:, :2], x[:, 2:], qdd)
    K = None
    if gains:
        ctrl = result.tracking(Q, R, Qf)
        k = np.minimum(np.searchsorted(result.t, ts, side="right") - 1, result.N - 1)
        K = np.asarray(ctrl.K)[k]
    return TrajectoryExport(ts, x[:, :2].copy(), x[:, 2:].copy(), np.asarray(qdd, float), np.asarray(tau, float), K,
                            p.control.value, rate, result.name, result.N, result.T)


def replay(stream: TrajectoryExport, arm: Manipulator, x0: Any = None, *, feedback: bool = True,
           rtol: float = 1e-10) -> Array:
    """Run ``stream`` on ``arm`` as a controller at its rate would: at each row's time the state x is
    measured, the control u = u_ff − K (x − x_nom) computed (u_ff alone without gains or ``feedback``) —
    a torque, or under acceleration control the torque M q̈ + h of that q̈ — and held to the next row;
    the arm's exact flow (DOP853, ``rtol``) between the rows.

    Parameters
    ----------
    stream : TrajectoryExport
        What :func:`export_trajectory` made.
    arm : Manipulator
        The arm it is run on (the planned one, or a perturbed one).
    x0 : array_like ``(4,)`` or None
        The start state [rad, rad/s] (None: the stream's first row).
    feedback : bool, default True
        Apply the stream's gains (when it has them).
    rtol : float, default 1e-10
        The integrator's relative tolerance.

    Returns
    -------
    ndarray ``(M, 4)``
        The states at the rows' times [rad, rad/s]."""
    from scipy.integrate import solve_ivp

    model = TorqueModel(arm)
    ts, nominal, ff = stream.t, stream.nominal, stream.feedforward
    x = nominal[0].copy() if x0 is None else np.asarray(x0, dtype=float).copy()
    out = np.empty((len(ts), 4))
    out[0] = x
    use_k = feedback and stream.K is not None
    for i in range(len(ts) - 1):
        u = ff[i] - stream.K[i] @ (x - nominal[i]) if use_k else ff[i]  # type: ignore[index]
        tau = u if stream.control == ControlMode.TORQUE.value else arm.inverse_dynamics(x[:2], x[2:], u)
        sol = solve_ivp(lambda _t, y, tq=tau: model.f(y, tq), (ts[i], ts[i + 1]), x, method="DOP853", rtol=rtol,
                        atol=rtol * 1e-2)
        x = sol.y[:, -1]
        out[i + 1] = x
    return out
