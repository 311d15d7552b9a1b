"""``solve(problem)``: the method follows from the problem's structure; nothing else happens here.

* pose boundary conditions → the family of joint problems their IK branches allow (:mod:`.methods.poses`);
* a convex problem (acceleration control, energy, convex bounds) → one QP (:mod:`.methods.accel_qp`);
* free final time whose convex relaxation's optimum is feasible → that optimum, certified
  global (:mod:`.methods.time_optimal`);
* anything else nonconvex → the SCP engine from one or more starts (:mod:`.search`, :mod:`.methods.local_solve`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import AccuracyWarning, InvalidParameterError, count
from .executors import workers
from .methods.guesses import Guess
from .methods.local_solve import solve_local
from .methods.time_optimal import certified_by_relaxation
from .model.arm import Arm, Array
from .problem.definition import Constraints, ControlMode, JointBC, PoseBC, Problem
from .problem.presets import PresetName, preset
from .problem.work import check_work
from .results.result import Result, Status, start_record
from .results.verify import accuracy_warning, flow_gate, verify
from .scp import SCPSettings

if TYPE_CHECKING:
    from .methods.accel_qp import QPSettings
    from .search.settings import SearchSettings

__all__ = ["FREE_TIME_STARTS", "POSE_SIDE_BY_SIDE_MIN_N", "check_solver", "convex_batch", "solve", "solve_accel",
           "solve_convex_many", "solve_ee_pose", "solve_time", "solve_torque"]

class _ProblemFlowTol:
    """The default of :func:`solve`'s ``flow_tol``: the problem's own."""

    def __repr__(self) -> str:
        return "the problem's flow_tol"


PROBLEM_FLOW_TOL = _ProblemFlowTol()

#: starts of the default search for free final time (each a long SCP run)
FREE_TIME_STARTS = 3


#: below this grid the IK combinations of a one-start pose problem run one after the other unless
#: ``jobs`` or ``executor`` is given: forking workers costs more than it saves there (the bench's
#: ``ee-pose-1`` and ``ee-pose-1-serial`` rows: side by side wins from N = 200 on 2 cores)
POSE_SIDE_BY_SIDE_MIN_N = 150


def solve(problem: Problem, *, starts: int | None = None, jobs: int | None = None, executor: Any = None,
          relaxation_first: bool = True, solver: str = "clarabel", verify_continuous: bool = True,
          qp_settings: QPSettings | None = None, scp_settings: SCPSettings | None = None,
          search_settings: SearchSettings | None = None, guess: tuple[Array, Array] | Result | None = None,
          flow_tol: float | _ProblemFlowTol | None = PROBLEM_FLOW_TOL,
          log: Callable[[str], None] | None = None) -> Result:
    """Solve any supported problem; returns a :class:`~scp_arm.results.result.Result` whose ``status`` is
    OPTIMAL (verified: defect and node violation ≤ 1e-8), INFEASIBLE (with a proof: the QP's
    infeasibility or the IK compilation), MAX_ITERATIONS or SOLVER_ERROR (reason in ``message``),
    and whose ``optimality`` says what an optimal answer is ("global (…)" or "local (best of K
    starts)").

    ``starts``: initial guesses per nonconvex joint problem (IK combinations of a pose problem
    each get their own; with one start they run side by side on the workers from N =
    :data:`POSE_SIDE_BY_SIDE_MIN_N`, below it one after the other unless ``jobs`` or ``executor``
    is given); None runs the default search (:mod:`scp_arm.search.global_search`: every path-class
    start, free final time: three), 1 is one local solve from the default guess. ``jobs``
    worker processes for the starts (None: all cores) or ``executor`` (a concurrent.futures
    Executor or a dask.distributed Client); the answer does not depend on either.
    ``relaxation_first``: for free final time, return the relaxation's optimum when it is
    feasible. ``guess`` (x ``(N+1, 4)``, u ``(N, 2)``, or a previous Result: its x, u and T)
    replaces the search by one local solve from
    it (joint-space problems). ``flow_tol`` replaces the problem's own (default 1e-6 [state units]):
    under torque control every returned motion is resolved — each interval integrated by the RK4
    substeps its error estimate asks for, the grid in ``result.problem.substeps`` — and ``optimal``
    only when the exact flow from each node lands within ``flow_tol`` of the next; None solves the
    raw grid of ``problem.substeps`` RK4 steps per interval (an optimal raw-grid answer that is not
    the arm's motion warns: :class:`~scp_arm.errors.AccuracyWarning`). ``log`` receives one line per SCP iteration when
    ``scp_settings.verbose`` is set (serial solves only). Raises
    :class:`~scp_arm.errors.InvalidParameterError` for bad arguments.
    """
    if not isinstance(problem, Problem):
        raise InvalidParameterError("problem", problem, "must be a Problem (e.g. preset('accel'))")
    starts = None if starts is None else count("starts", starts)
    jobs = None if jobs is None else count("jobs", jobs)
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise InvalidParameterError("executor", executor, "must be a concurrent.futures Executor or a "
                                    "dask.distributed Client (with .submit)")
    check_solver(problem, solver)
    if flow_tol is not PROBLEM_FLOW_TOL:
        if flow_tol is not None and problem.control is ControlMode.ACCEL:
            raise InvalidParameterError("flow_tol", flow_tol, "applies to torque control only (acceleration "
                                        "control's ZOH flow is exact); leave it out or give None")
        problem = problem.replace(flow_tol=flow_tol)
    if scp_settings is None or scp_settings.work_limits:
        check_work(problem, 1 if guess is not None else starts, 1 if jobs == 1 else 2)
    opts = _Options(starts, relaxation_first, solver, qp_settings, scp_settings or SCPSettings(),
                    search_settings, jobs, executor, log)
    if problem.joint_space:
        result = _solve_joint(problem, opts, guess, verify_continuous)
        why = accuracy_warning(result)
        if why is not None:
            warnings.warn(why, AccuracyWarning, stacklevel=2)
        return result
    if guess is not None:
        raise InvalidParameterError("guess", "given", "applies to joint-space problems only")
    from .methods.poses import solve_pose

    # every branch × start verified on the nodes; the continuous figures only for the answer
    one_each = opts.starts == 1 and log is None
    jobs = opts.search_settings.jobs
    if one_each and executor is None and jobs is None and problem.N < POSE_SIDE_BY_SIDE_MIN_N:
        jobs = 1  # one local solve per combination is too short to pay for workers
    with workers(executor, jobs) as ex:  # one pool for every IK combination
        if one_each:  # one local solve each: the combinations side by side
            one = replace(opts, executor=None, jobs=1)
            res = solve_pose(problem, partial(_solve_joint, options=one, guess=None, verify_continuous=False), ex, jobs)
        else:  # each combination's search runs its starts on the pool
            res = solve_pose(problem, partial(_solve_joint, options=replace(opts, executor=ex), guess=None,
                                              verify_continuous=False))
    return _verified(problem, res, verify_continuous)


def convex_batch(problem: Problem) -> tuple[Any, ...] | None:
    """The key under which convex problems are solved together by :func:`solve_convex_many`
    (acceleration control without a nonconvex part, joint space: grid, horizon, constraints),
    None for every other problem."""
    if not problem.joint_space or problem.nonconvex_parts():
        return None
    return (problem.N, problem.T, problem.constraints)


def solve_convex_many(problems: Sequence[Problem], *, solver: str = "clarabel", qp_settings: QPSettings | None = None,
                      verify_continuous: bool = True) -> list[Result]:
    """``[solve(p, solver=…, qp_settings=…, verify_continuous=…) for p in problems]`` for convex
    problems (:func:`convex_batch` not None), in order, equal to the single solves: the moves that
    share a grid, horizon and constraints are solved together
    (:meth:`~scp_arm.methods.accel_qp.AccelQP.solve_many`: one closed-form factorisation for all,
    the canonical QP where a bound binds). Raises
    :class:`~scp_arm.errors.InvalidParameterError` for a problem that is not convex."""
    from .methods.accel_qp import AccelQP

    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, p in enumerate(problems):
        if not isinstance(p, Problem):
            raise InvalidParameterError("problems", p, "must be Problems")
        key = convex_batch(p)
        if key is None:
            raise InvalidParameterError("problems", p.name, "must be convex (acceleration control, energy, convex "
                                        "bounds, joint-space ends) to be solved together")
        check_solver(p, solver)
        groups.setdefault(key, []).append(i)
    out: list[Result | None] = [None] * len(problems)
    for idx in groups.values():
        first = problems[idx[0]]
        moves = [(problems[i].start, problems[i].goal) for i in idx]
        results = AccelQP(first, qp_settings).solve_many(moves, solver=solver,  # type: ignore[arg-type]
                                                         verify_continuous=verify_continuous,
                                                         structured=solver == "clarabel")
        for i, r in zip(idx, results):
            out[i] = replace(r, problem=problems[i], starts=(start_record("qp", r),))
    return [r for r in out if r is not None]


def check_solver(problem: Problem, solver: str) -> None:
    """Refuse a QP solver name that is unknown, or other than Clarabel where no convex QP is solved:
    ``solver`` chooses the solver of the acceleration-control QP (for a pose problem, of its IK
    combinations' QPs); the SCP engine's subproblems are always Clarabel's. Raises
    :class:`~scp_arm.errors.InvalidParameterError`."""
    if solver == "clarabel":  # the default: no look at the convex module needed
        return
    from .methods.accel_qp import SOLVERS

    if solver not in SOLVERS:
        raise InvalidParameterError("solver", solver, f"must be one of {', '.join(SOLVERS)}")
    joint_parts = [p for p in problem.nonconvex_parts() if not p.startswith("end-effector pose")]
    if joint_parts:
        raise InvalidParameterError("solver", solver, "applies to the convex QP only (acceleration control, energy "
                                    "objective, no torque limit, no ground); this problem is solved by SCP, whose "
                                    "subproblems use Clarabel")


@dataclass(frozen=True)
class _Options:
    starts: int | None
    relaxation_first: bool
    solver: str
    qp_settings: QPSettings | None
    scp_settings: SCPSettings
    search_given: SearchSettings | None  # None: the defaults
    jobs: int | None  # replaces the search settings' own
    executor: Any
    log: Callable[[str], None] | None

    @property
    def search_settings(self) -> SearchSettings:
        """The search's settings (built on demand: one local solve needs no search module)."""
        from .search.settings import SearchSettings

        st = self.search_given or SearchSettings()
        return replace(st, jobs=self.jobs) if self.jobs else st


def _verified(problem: Problem, res: Result, verify_continuous: bool) -> Result:
    """The continuous verification of an optimal answer (on the grid it was solved on) and the
    accuracy gate of a resolved problem."""
    if verify_continuous and res.status is Status.OPTIMAL:
        return flow_gate(replace(res, verification=verify(res.problem, res.x, res.u, res.T, continuous=True,
                                                          known=res.verification)))
    return res


def _solve_joint(problem: Problem, options: _Options, guess: tuple[Array, Array] | Result | None,
                 verify_continuous: bool) -> Result:
    if not problem.nonconvex_parts():  # one QP: its optimum is global
        from .methods.accel_qp import AccelQP

        # the closed form first where no inequality binds (O(N)); a named OSQP solves the QP itself
        r = AccelQP(problem, options.qp_settings).solve(solver=options.solver, verify_continuous=verify_continuous,
                                                        structured=options.solver == "clarabel")
        return replace(r, starts=(start_record("qp", r),))
    if problem.free_time and options.relaxation_first:  # a certificate does not depend on a guess
        certified = certified_by_relaxation(problem, verify_continuous)
        if certified is not None:
            return certified
    starts = options.starts if options.starts is not None else (FREE_TIME_STARTS if problem.free_time else None)
    if guess is not None or starts == 1:
        g = _given(problem, guess) if guess is not None else None
        r = solve_local(problem, g, settings=options.scp_settings, verify_continuous=verify_continuous, log=options.log)
        return replace(r, starts=(start_record("given" if g is not None else "direct", r),))
    from .search.global_search import run_search

    found = run_search(problem, options.scp_settings, options.search_settings, starts, options.executor, options.log)
    return _verified(problem, found, verify_continuous)


def _given(problem: Problem, guess: tuple[Array, Array] | Result) -> Guess:
    if isinstance(guess, Result):  # a previous answer: its motion and its horizon
        return replace(_given(problem, (guess.x, guess.u)), T=guess.T if problem.free_time else problem.T,
                       how=f"warm from a result (J = {guess.objective})" if guess.objective is not None
                       else "warm from a result")
    try:
        x, u = (np.asarray(a, dtype=float) for a in guess)
    except (TypeError, ValueError):
        raise InvalidParameterError("guess", type(guess).__name__, "must be (x, u) arrays or a Result") from None
    if x.shape != (problem.N + 1, 4) or u.shape != (problem.N, 2):
        raise InvalidParameterError("guess", f"shapes {x.shape}, {u.shape}",
                                    f"must be ({problem.N + 1}, 4) and ({problem.N}, 2)")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise InvalidParameterError("guess", "non-finite values", "must be finite numbers (x and u, as the CLI's "
                                    "--guess must)")
    return Guess("given", x, u, problem.T, "given by the caller")


def _shortcut(name: PresetName, arm: Arm | None, fields: dict[str, Any], **options: Any) -> Result:
    """``solve(preset(name, arm, **fields), **options)`` (``preset`` keeps its own value of a field
    given as None)."""
    return solve(preset(name, arm, **fields), **options)


def solve_accel(arm: Arm | None = None, *, N: int | None = None, T: float | None = None,
                start: JointBC | None = None, goal: JointBC | None = None, constraints: Constraints | None = None,
                solver: str = "clarabel", guess: tuple[Array, Array] | Result | None = None) -> Result:
    """The acceleration-controlled minimum-energy move (preset ``accel``): one convex QP, its optimum
    global (with a torque limit in ``constraints`` the problem is nonconvex and goes to SCP, which
    starts from ``guess`` when given). The fields given replace the preset's (N intervals, T [s],
    joint boundary conditions, the constraint set); statuses and exceptions as :func:`solve`."""
    fields = {"N": N, "T": T, "start": start, "goal": goal, "constraints": constraints}
    return _shortcut("accel", arm, fields, solver=solver, guess=guess)


def solve_time(arm: Arm | None = None, *, N: int | None = None, T: float | None = None,
               start: JointBC | None = None, goal: JointBC | None = None, constraints: Constraints | None = None,
               control: ControlMode | str | None = None, starts: int | None = None, jobs: int | None = None,
               scp_settings: SCPSettings | None = None, guess: tuple[Array, Array] | Result | None = None) -> Result:
    """The time-optimal move (preset ``time``; ``T`` [s] is the initial guess of the free final
    time): the relaxation's certified optimum when feasible, else SCP (in dilated time when it
    applies, :func:`~scp_arm.problem.nlp.build_dilated_nlp`; else on (h, x, u)); the result
    carries ``certificate`` (lower bound and gap). Statuses and exceptions as :func:`solve`."""
    fields = {"N": N, "T": T, "start": start, "goal": goal, "constraints": constraints, "control": control}
    return _shortcut("time", arm, fields, starts=starts, jobs=jobs, scp_settings=scp_settings, guess=guess)


def solve_ee_pose(arm: Arm | None = None, *, N: int | None = None, T: float | None = None,
                  start: PoseBC | None = None, goal: PoseBC | None = None, constraints: Constraints | None = None,
                  starts: int | None = None, jobs: int | None = None,
                  scp_settings: SCPSettings | None = None) -> Result:
    """The end-effector pose problem (preset ``ee-pose``): IK compiles the poses into joint
    boundary conditions; INFEASIBLE with the proof (``infeasibility``) when a pose admits none,
    else the best IK combination, every combination in ``branches``. No ``guess``: each IK
    combination has its own joint problem. Statuses and exceptions as :func:`solve`."""
    fields = {"N": N, "T": T, "start": start, "goal": goal, "constraints": constraints}
    return _shortcut("ee-pose", arm, fields, starts=starts, jobs=jobs, scp_settings=scp_settings)


def solve_torque(arm: Arm | None = None, *, N: int | None = None, T: float | None = None,
                 start: JointBC | None = None, goal: JointBC | None = None, constraints: Constraints | None = None,
                 substeps: int | None = None, starts: int | None = None, jobs: int | None = None,
                 scp_settings: SCPSettings | None = None, guess: tuple[Array, Array] | Result | None = None,
                 flow_tol: float | _ProblemFlowTol | None = PROBLEM_FLOW_TOL) -> Result:
    """The torque-controlled minimum-energy move (preset ``torque``): the global search (``starts``
    None), ``starts`` local SCP solves on RK4 multiple shooting (``substeps`` RK4 steps per
    interval), or one from ``guess``; ``flow_tol`` as in :func:`solve`. Statuses and exceptions as
    :func:`solve`."""
    fields = {"N": N, "T": T, "start": start, "goal": goal, "constraints": constraints, "substeps": substeps}
    return _shortcut("torque", arm, fields, starts=starts, jobs=jobs, scp_settings=scp_settings, guess=guess,
                     flow_tol=flow_tol)
