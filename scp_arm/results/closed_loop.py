"""A returned motion run on the arm: the exact flow under its held controls, open loop or with the
tracking controller's feedback, on the nominal arm or a perturbed one.

Each interval k holds one control, computed from the state at its start (the ZOH of the
transcription): u_k open loop, u_k − K_k (x(t_k) − x_k) closed loop, plus seeded Gaussian torque noise,
then clipped to the problem's own control limits (``tau_max`` or ``amax``: the actuator saturates).
Under torque control the arm's exact flow is integrated by DOP853 (rtol 1e-12, atol 1e-12) from
node to node; under acceleration control θ̈ = u is integrated in closed form (the arm is assumed to
realise the commanded accelerations, so ``arm`` does not apply there).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InvalidParameterError, WorkLimitError
from ..model.arm import Arm, Array
from ..model.base import Manipulator
from ..problem.constraints import path_violations
from ..problem.definition import ControlMode
from ..problem.state_space import TorqueModel
from .result import Result
from .tracking import TrackingController

__all__ = ["SAMPLES_PER_INTERVAL", "Simulation", "simulate"]

#: points per interval at which the limits are checked along the flow (the nodes included)
SAMPLES_PER_INTERVAL = 8


@dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated run: node times ``t`` ``(N+1,)`` [s], states ``x`` ``(N+1, 4)`` at the nodes,
    the applied controls ``u`` ``(N, 2)`` (after noise and saturation), ``final_error`` =
    max |x(T) − x_N| [rad, rad/s] against the nominal end (``final_angle_error`` the same over the
    two angles alone [rad]), ``max_deviation`` = the largest such error at any node,
    ``objective`` J = (1/N) Σ‖u_k‖² of the applied controls, ``violations`` the largest violation
    of each of the problem's path limits along the flow (θ2, ground; 0: held), ``saturated`` the
    fraction of interval-joint controls that hit a limit."""

    t: Array
    x: Array
    u: Array
    final_error: float
    max_deviation: float
    objective: float
    final_angle_error: float = float("nan")
    violations: dict[str, float] = field(default_factory=dict)
    saturated: float = 0.0
    closed_loop: bool = False

    def arrived(self, tol: float) -> bool:
        """Ended within ``tol`` of the nominal end state."""
        return bool(np.isfinite(self.final_error) and self.final_error <= tol)


#: [s] the wall time a simulation may take before it is given up (a flow too fast to integrate)
TIME_BUDGET = 60.0


class _Budget:
    """The wall-clock budget of one simulation, checked every 2000 evaluations of the dynamics."""

    def __init__(self, seconds: float, intervals: int) -> None:
        self.seconds, self.intervals, self.interval = seconds, intervals, 0
        self.deadline, self.calls = time.monotonic() + seconds, 0

    def __call__(self, f: Array) -> Array:
        """``f`` (ẋ) passed through; :class:`~scp_arm.errors.WorkLimitError` past the deadline."""
        self.calls += 1
        if self.calls % 2000 == 0 and time.monotonic() > self.deadline:
            raise WorkLimitError(f"the simulation ran past its time budget of {self.seconds:g} s at interval "
                                 f"{self.interval} of {self.intervals} (|ẋ| up to {float(np.max(np.abs(f))):.3g}: "
                                 "a flow too fast to integrate)")
        return f


def simulate(result: Result, controller: TrackingController | None = None, *, arm: Manipulator | None = None,
             x0: ArrayLike | None = None, torque_noise: float = 0.0, seed: int | None = None,
             time_budget_s: float = TIME_BUDGET) -> Simulation:
    """Run ``result``'s controls on the arm (module docstring): open loop (``controller`` None) or
    with a :class:`~scp_arm.results.tracking.TrackingController` from :meth:`Result.tracking`,
    on ``arm`` (None: the problem's own; torque control only), from ``x0`` ``(4,)`` (None: the
    result's start), with torque noise of standard deviation ``torque_noise`` × the largest nominal
    |u| of each joint, drawn per interval from ``seed``. Raises
    :class:`~scp_arm.errors.InvalidParameterError` for a result without a finite trajectory, a
    controller of another grid, x0 of the wrong shape, or a negative noise level;
    :class:`~scp_arm.errors.WorkLimitError` when the integration runs past ``time_budget_s`` [s] of wall
    time (a flow too fast to integrate: absurd torques)."""
    from scipy.integrate import solve_ivp  # (on demand: a solve loads no ODE solver)

    if not (np.all(np.isfinite(result.x)) and np.all(np.isfinite(result.u))):
        raise InvalidParameterError("result", result.status.value, "has no trajectory to simulate")
    problem = result.problem
    n = result.N
    if controller is not None and (controller.intervals != n or not np.array_equal(controller.x_ref, result.x)):
        raise InvalidParameterError("controller", f"N = {controller.intervals}", "must be made from this result "
                                    "(result.tracking())")
    accel = problem.control is ControlMode.ACCEL
    if arm is not None and accel:
        raise InvalidParameterError("arm", arm, "applies to torque-controlled results (under acceleration "
                                    "control the arm realises the commanded accelerations)")
    if arm is not None and not isinstance(arm, Arm):
        raise InvalidParameterError("arm", arm, "must be an Arm")
    if isinstance(torque_noise, bool) or not isinstance(torque_noise, (int, float)) or not (
            np.isfinite(torque_noise) and torque_noise >= 0):
        raise InvalidParameterError("torque_noise", torque_noise, "must be a number >= 0 (× the largest |u|)")
    start = result.x[0] if x0 is None else np.asarray(x0, dtype=float)
    if start.shape != (4,) or not np.all(np.isfinite(start)):
        raise InvalidParameterError("x0", x0, "must be 4 finite numbers [θ1, θ2, θ̇1, θ̇2] (rad, rad/s)")
    model = TorqueModel(arm if arm is not None else problem.arm)
    limit = problem.constraints.amax if accel else problem.constraints.tau_max
    h = result.T / n
    rng = np.random.default_rng(seed)
    noise = torque_noise * np.max(np.abs(result.u), axis=0) * rng.standard_normal((n, 2)) if torque_noise else None
    xs = np.empty((n + 1, 4))
    us = np.empty((n, 2))
    samples = np.empty((n, SAMPLES_PER_INTERVAL, 4))
    xs[0] = start
    clipped = 0
    taus = np.linspace(0.0, h, SAMPLES_PER_INTERVAL)
    budget = _Budget(time_budget_s, n)
    for k in range(n):
        budget.interval = k
        uk = controller.control(k, xs[k]) if controller is not None else result.u[k].copy()
        if noise is not None:
            uk = uk + noise[k]
        if limit is not None:
            lim = np.asarray(limit, dtype=float)
            clipped += int(np.sum(np.abs(uk) > lim))
            uk = np.clip(uk, -lim, lim)
        us[k] = uk
        if not np.all(np.isfinite(xs[k])):
            samples[k] = np.nan
            xs[k + 1] = np.nan
            continue
        if accel:
            th, v = xs[k, :2], xs[k, 2:]
            samples[k] = np.hstack([th + v * taus[:, None] + 0.5 * uk * taus[:, None] ** 2, v + uk * taus[:, None]])
        else:
            sol = solve_ivp(lambda _t, y, tau=uk: budget(model.f(y, tau)), (0.0, h), xs[k], method="DOP853",
                            rtol=1e-12, atol=1e-12, t_eval=taus)
            samples[k] = sol.y.T if sol.success and sol.y.shape[1] == taus.size else np.nan
        xs[k + 1] = samples[k, -1]
    err = np.max(np.abs(xs - result.x), axis=1)
    flat_u = np.repeat(us, SAMPLES_PER_INTERVAL, axis=0)
    pv = path_violations(problem, samples.reshape(-1, 4), flat_u)
    keep = ("theta2", "ground_elbow", "ground_ee", "vmax")
    violations = {k: float(np.nanmax(v, initial=0.0)) for k, v in pv.items() if k in keep}
    return Simulation(result.t.copy(), xs, us, final_error=float(err[-1]) if np.isfinite(err[-1]) else np.inf,
                      max_deviation=float(np.max(err)) if np.all(np.isfinite(err)) else np.inf,
                      objective=float(np.sum(us * us) / n), violations=violations,
                      saturated=clipped / (2 * n), closed_loop=controller is not None,
                      final_angle_error=float(np.max(np.abs(xs[-1, :2] - result.x[-1, :2])))
                      if np.all(np.isfinite(xs[-1])) else np.inf)
