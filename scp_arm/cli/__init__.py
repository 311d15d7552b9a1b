"""The ``scp-arm`` command line: :func:`main` parses (:mod:`.parser`), checks the inputs
(:mod:`.inputs`) and runs one command (:mod:`.commands`); exit statuses in :mod:`.exits`.
The problems are stated in ``scp-arm docs problem``.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from ..errors import ScpArmError
from . import commands
from .exits import EXIT_BAD_INPUT, EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, EXIT_IO, EXIT_TERMINATED, Terminated, on_sigterm
from .parser import build_parser

__all__ = ["main", "run"]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    if sys.stdout is None:  # started with stdout closed (`>&-`): nowhere to print the answer
        if sys.stderr is not None:
            print("scp-arm: could not read or write: stdout is closed", file=sys.stderr)
        return EXIT_IO
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        command = {"solve": commands.solve_command, "report": commands.report_command,
                   "bench": commands.bench_command, "sweep": commands.sweep_command,
                   "pareto": commands.pareto_command, "track": commands.track_command,
                   "export": commands.export_command,
                   "docs": commands.docs_command}[args.command]
        return command(args)
    except ScpArmError as exc:
        print(f"scp-arm: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # stdout piped into a reader that left (`| head`): no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except OSError as exc:  # disk full, a closed stream, a file that cannot be read or written
        try:
            print(f"scp-arm: could not read or write: {exc}", file=sys.stderr)
        except OSError:  # stderr itself is gone
            pass
        return EXIT_IO
    except KeyboardInterrupt:
        print("scp-arm: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated:
        print("scp-arm: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def run() -> NoReturn:
    """The console script: :func:`main` in a process that ends with it. Every object alive after
    the imports, and again after the command, is moved to the collector's permanent generation
    (``gc.freeze``): no collection passes over the modules during the run, and the interpreter's
    last collections at exit skip them (the exit of ``solve torque --starts 1`` 61 → 15 ms). A
    one-shot process loses nothing by it: its memory goes back to the system at exit."""
    import gc

    gc.freeze()
    code = main()
    gc.freeze()
    sys.exit(code)
