"""Regenerate the README's console blocks: run every `$ scp-arm …` command shown (as
``tests/test_readme_console.py`` does) and replace each shown line that the command no longer
prints by the printed line it stands for (the one sharing the longest prefix). Lines with a `...`
are the README's own cuts: those that no longer fit are listed for a hand edit.

Run:  python analysis/readme_console.py [--check]   (--check: list what is stale, change nothing)
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_readme_console import README, mismatches, shown_commands


def _common(a: str, b: str) -> int:
    """The length of the common prefix of two lines."""
    n = 0
    for x, y in zip(a, b):
        if x != y:
            break
        n += 1
    return n


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="list the stale lines only")
    args = ap.parse_args(argv)
    text = README.read_text(encoding="utf-8")
    exe = shutil.which("scp-arm")
    if exe is None:
        print("scp-arm is not on PATH (pip install -e .)", file=sys.stderr)
        return 2
    stale = 0
    for shown in shown_commands(text):
        with tempfile.TemporaryDirectory() as tmp:
            proc = subprocess.run(["bash", "-c", shown.command.split(";")[0]], cwd=tmp, capture_output=True,
                                  text=True, check=False, env={**os.environ, "CI": "1"})
        printed = (proc.stdout + proc.stderr).splitlines()
        for want in mismatches(shown, proc.stdout + proc.stderr):
            stale += 1
            if "..." in want or args.check or not printed:
                print(f"{shown.command}: stale{' (a cut line: edit by hand)' if '...' in want else ''}:\n"
                      f"  shown:   {want}\n  printed: {max(printed, key=lambda p: _common(p, want), default='')}")
                continue
            new = max(printed, key=lambda p: _common(p, want))
            text = text.replace(want + "\n", new + "\n", 1)
            print(f"{shown.command}: updated\n  was: {want}\n  now: {new}")
    if not args.check:
        README.write_text(text, encoding="utf-8")
    print(f"{stale} stale line(s)")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
