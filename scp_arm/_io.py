"""Atomic file writes (a run that fails leaves no half-written file behind), C-level stderr
silenced around sparse factorisations that may print, and the run-day stamp of the slow commands'
Markdown outputs."""

from __future__ import annotations

import functools
import os
import re
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def atomic_write(path: str | os.PathLike[str], write: Callable[[str], None], *, suffix: str = "") -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, fsync it, then rename it into
    place (and fsync the folder)."""
    path = Path(path)
    if path.exists() and not path.is_file():  # a rename would replace a device or a folder's entry
        from .errors import InvalidParameterError

        raise InvalidParameterError("path", str(path), "exists and is not a regular file")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are ordinary files
        _fsync(tmp)  # on the disk before the rename: a power loss leaves the old file or the new one
        os.replace(tmp, path)
        _fsync(str(path.parent))  # and the rename itself
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _fsync(path: str) -> None:
    """fsync a file or a folder (where the system allows it: not every file system syncs folders)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - the file was just written
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - a folder on a file system without directory fsync
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write text atomically (UTF-8)."""
    def write(tmp: str) -> None:
        Path(tmp).write_text(text, encoding="utf-8")

    return atomic_write(path, write)


def linux_libc() -> Any | None:
    """The C library through ctypes on Linux (prctl, renameat2); None elsewhere or if it cannot load."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:  # glibc's soname first: ctypes.util.find_library runs ldconfig as a process (~3 ms)
        return ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:  # pragma: no cover - musl and others
        import ctypes.util

        try:
            name = ctypes.util.find_library("c")
            return ctypes.CDLL(name, use_errno=True) if name else None
        except OSError:
            return None


def _c_flush() -> None:
    """fflush(NULL): C stdio's buffers written out (Linux; nothing elsewhere)."""
    libc = _libc()
    if libc is not None:
        libc.fflush(None)


@functools.cache
def _libc() -> Any | None:
    return linux_libc()


@contextmanager
def c_output_silenced() -> Iterator[None]:
    """File descriptors 1 and 2 sent to /dev/null for the block: on a numerically singular matrix
    SuperLU's BLAS calls print "On entry to DTRSV parameter number 6 had an illegal value"
    (OpenBLAS's xerbla, through C stdio) before scipy raises ``RuntimeError``, which the callers
    catch and report as a status; the lines would otherwise reach the terminal (or, buffered,
    the end of a piped run). Python's and C's buffers are flushed on entry (nothing of theirs is
    lost) and C's again on exit (into /dev/null)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        _c_flush()
        saved = [os.dup(1), os.dup(2)]
    except (OSError, ValueError, AttributeError):  # pragma: no cover - no descriptors (embedded interpreters)
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _c_flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


#: the line a slow command's Markdown output ends with: the day it ran (a file's time is the day it was
#: copied or checked out, not the day it was made)
RUN_STAMP = "<!-- run {day} -->"
_STAMP = re.compile(r"<!-- run (\d{4}-\d{2}-\d{2}) -->")


def run_stamp() -> str:
    """:data:`RUN_STAMP` for today (UTC), for a slow command's Markdown output."""
    return RUN_STAMP.format(day=time.strftime("%Y-%m-%d", time.gmtime()))


def run_day(path: Path) -> str:
    """The day ``path`` (a slow command's Markdown output) was made: its last :data:`RUN_STAMP`, else
    "on an unknown day" (never the file's time)."""
    days = _STAMP.findall(path.read_text(encoding="utf-8", errors="replace"))
    return days[-1] if days else "on an unknown day"
