"""Exceptions raised by scp_arm; every one derives from :class:`ScpArmError`.

Solver failures are *not* exceptions: they come back as a status in
:class:`scp_arm.results.result.Result`. Exceptions are for input the toolkit refuses.
"""

from __future__ import annotations

from typing import Any


class ScpArmError(Exception):
    """Base class of every error scp_arm raises on purpose."""


class InvalidParameterError(ScpArmError, ValueError):
    """A parameter is outside its allowed range.

    The message names the parameter, the value given and what is allowed, e.g.
    ``m1 = -1.0 is invalid: must be a finite number > 0``.
    """

    def __init__(self, parameter: str, value: Any, allowed: str) -> None:
        self.parameter = parameter
        self.value = value
        self.allowed = allowed
        super().__init__(f"{parameter} = {_fmt(value)} is invalid: {allowed}")

    def __reduce__(self) -> tuple[Any, tuple[str, Any, str]]:
        """Pickled by its three arguments: it crosses process boundaries (a worker's validation
        error reaches the caller instead of breaking the pool)."""
        return (type(self), (self.parameter, self.value, self.allowed))


class UnsupportedProblemError(ScpArmError):
    """The problem is well posed but no solver of this version handles it."""


class MissingDependencyError(ScpArmError, ImportError):
    """An optional dependency a command needs is not installed; the message says what to install,
    e.g. ``scp-arm bench needs CasADi: pip install 'scp_arm[bench]'``."""

    def __init__(self, what: str, package: str, extra: str) -> None:
        self.what, self.package, self.extra = what, package, extra
        super().__init__(f"{what} needs {package}: pip install 'scp_arm[{extra}]'")

    def __reduce__(self) -> tuple[Any, tuple[str, str, str]]:
        return (type(self), (self.what, self.package, self.extra))


class AccuracyWarning(UserWarning):
    """An optimal result that is not the arm's motion to the accuracy one would assume: a raw-grid
    torque optimum whose exact flow misses its nodes, or whose open-loop run drifts far (filter it
    with ``warnings.filterwarnings("ignore", category=AccuracyWarning)``)."""


def _fmt(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.10g}"
    return repr(value) if isinstance(value, str) else str(value)


def is_integer(value: Any) -> bool:
    """Is ``value`` an integer the way every count of the package takes one: Python's or numpy's, never a
    boolean or a string or a float?"""
    import numbers

    return isinstance(value, numbers.Integral) and not isinstance(value, bool) and type(value).__name__ != "bool_"


def count(name: str, value: Any, low: int = 1) -> int:
    """``value`` as a Python int >= ``low`` (numpy integers accepted), else
    :class:`InvalidParameterError` saying what was given."""
    if not is_integer(value) or value < low:
        given = f" (given a {type(value).__name__})" if not is_integer(value) else ""
        raise InvalidParameterError(name, value, f"must be an integer >= {low}{given}")
    return int(value)


class WorkLimitError(ScpArmError):
    """A solve or a simulation that would take (or took) more memory or time than its limit: the
    message gives the estimate and how to lift the limit. The CLI exits 2, one line."""
