"""Progress on stderr for the long commands (report, bench, the global search, sweeps, the Pareto
front, ``solve_many``): a tqdm bar when stderr is a terminal (a plain ETA line if tqdm is missing),
nothing in CI or when piped."""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Any

__all__ = ["interactive", "progress_bar"]


def interactive() -> bool:
    """Is stderr a terminal, outside CI (``CI`` unset)?"""
    return sys.stderr.isatty() and not os.environ.get("CI")


class _Line:
    """A minimal progress line when tqdm is not installed."""

    def __init__(self, total: int, initial: int, desc: str, unit: str) -> None:
        self.total, self.n, self.start, self.desc, self.unit = total, initial, initial, desc, unit
        self.t0 = time.perf_counter()

    def update(self, k: int = 1) -> None:
        self.n += k
        rate = (self.n - self.start) / max(time.perf_counter() - self.t0, 1e-9)
        eta = (self.total - self.n) / rate if rate > 0 else math.inf
        sys.stderr.write(f"\r{self.desc}: {self.n}/{self.total} {self.unit}s, ETA {eta:.0f} s ")
        sys.stderr.flush()

    def set_postfix_str(self, text: str) -> None:
        pass

    def set_total(self, total: int) -> None:
        self.total = total

    def close(self) -> None:
        sys.stderr.write("\n")


class _Null:
    """No progress display."""

    def update(self, k: int = 1) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def set_total(self, total: int) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: int, desc: str, unit: str = "step", *, initial: int = 0, enabled: bool | None = None) -> Any:
    """An object with ``update(k)``, ``set_postfix_str(text)``, ``set_total(n)`` and ``close()``: a tqdm bar on stderr
    when ``enabled`` (None: :func:`interactive`), else one that shows nothing."""
    if not (interactive() if enabled is None else enabled):
        return _Null()
    try:
        from tqdm import tqdm
    except ImportError:
        return _Line(total, initial, desc, unit)
    return _Bar(tqdm(total=total, initial=initial, desc=desc, unit=unit, leave=False, file=sys.stderr))


class _Bar:
    """A tqdm bar whose total can change as a task learns how much work it has (``set_total``)."""

    def __init__(self, bar: Any) -> None:
        self.bar = bar

    def update(self, k: int = 1) -> None:
        self.bar.update(k)

    def set_postfix_str(self, text: str) -> None:
        self.bar.set_postfix_str(text)

    def set_total(self, total: int) -> None:
        self.bar.total = total
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()
