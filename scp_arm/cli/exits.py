"""Exit statuses of ``scp-arm`` and the SIGTERM signal made an exception.

0 optimal, 1 infeasible (reason on stderr), 2 bad input (one line, no traceback), 3 solver failure,
4 a file that could not be read or written, 130 interrupted (Ctrl-C), 141 stdout closed by its
reader, 143 terminated (SIGTERM).
"""

from __future__ import annotations

from ..status import Status

__all__ = ["EXIT_BAD_INPUT", "EXIT_BROKEN_PIPE", "EXIT_CODES", "EXIT_INFEASIBLE", "EXIT_INTERRUPTED", "EXIT_IO",
           "EXIT_OK", "EXIT_SOLVER", "EXIT_TERMINATED", "Terminated", "on_sigterm"]

EXIT_OK, EXIT_INFEASIBLE, EXIT_BAD_INPUT, EXIT_SOLVER = 0, 1, 2, 3
EXIT_IO = 4  # could not read or write a file (disk full, a closed or unwritable stream, a corrupt file)
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT)
EXIT_TERMINATED = 143  # SIGTERM (128 + 15)
EXIT_BROKEN_PIPE = 141  # stdout closed by its reader (128 + SIGPIPE)

#: the exit status of a result's status
EXIT_CODES = {Status.OPTIMAL: EXIT_OK, Status.INFEASIBLE: EXIT_INFEASIBLE,
              Status.MAX_ITERATIONS: EXIT_SOLVER, Status.SOLVER_ERROR: EXIT_SOLVER}


class Terminated(BaseException):
    """Raised in the main process on SIGTERM, so that cleanup runs as for Ctrl-C."""


def on_sigterm(_signum: int, _frame: object) -> None:
    """The SIGTERM handler: :class:`Terminated` in the main thread."""
    raise Terminated
