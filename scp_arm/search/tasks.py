"""The search's tasks: one local solve of a guess, run in order on an executor (picklable for
worker processes)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..executors import run_tasks
from ..methods.guesses import Guess
from ..problem.definition import Problem
from ..results.result import Result
from .settings import SearchSettings

__all__ = ["SolveLocal", "Task", "explore", "run_task"]

#: one local solve of a joint-space problem from a guess (picklable for worker processes)
SolveLocal = Callable[[Problem, Guess], Result]


@dataclass(frozen=True)
class Task:
    solve_local: SolveLocal
    problem: Problem
    guess: Guess


def run_task(task: Task) -> Result:
    return task.solve_local(task.problem, task.guess)


def explore(problem: Problem, explore_local: SolveLocal, guesses: Sequence[Guess], executor: Any,
             st: SearchSettings) -> list[Result]:
    """``explore_local`` from each guess, in order, on the executor."""
    return run_tasks(run_task, [Task(explore_local, problem, g) for g in guesses], executor, st.jobs)
