"""The README's console blocks are what the commands print: each `$ scp-arm …` line is run in a
scratch folder, its exit code checked (`; echo "exit $?"` lines) and every line shown matched
against its output — the numbers to the digits shown, wall times and round-off (below 1e-12)
masked, a `...` standing for what the README leaves out (within a line, or a line of its own for
lines left out). Commands that need a running Dask cluster are not run."""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
#: wall times differ from run to run: masked on both sides
_TIMES = [(re.compile(r"solve [0-9.]+ ms"), "solve <ms> ms"), (re.compile(r"\(ik, [0-9.]+ ms\)"), "(ik, <ms> ms)"),
          (re.compile(r"; [0-9.]+ s$"), "; <s> s"),
          # ... and so does round-off (below 1e-12: a defect of 2.50e-15 on one machine is 3.01e-15 on another)
          (re.compile(r"\b\d(\.\d+)?e-(1[2-9]|[2-9]\d)\b"), "<round-off>")]


@dataclass(frozen=True)
class Shown:
    command: str  # as typed after "$ "
    lines: tuple[str, ...]  # what the README shows it printing (exit line excluded)
    exit_code: int | None  # from a trailing `exit N` line


def shown_commands(text: str) -> list[Shown]:
    """Every `$ scp-arm …` command of the README's ```console blocks with the lines shown under it."""
    out: list[Shown] = []
    for block in re.findall(r"```console\n(.*?)```", text, flags=re.S):
        cmd: str | None = None
        lines: list[str] = []
        for line in block.splitlines() + ["$ <end>"]:
            if line.startswith("$ "):
                if cmd is not None and cmd.startswith("scp-arm ") and "--scheduler" not in cmd:
                    code = None
                    if lines and re.fullmatch(r"exit \d+", lines[-1]):
                        code = int(lines.pop()[5:])
                    out.append(Shown(cmd, tuple(lines), code))
                cmd, lines = line[2:], []
            else:
                lines.append(line)
    return out


def _mask(line: str) -> str:
    for pattern, repl in _TIMES:
        line = pattern.sub(repl, line)
    return line.rstrip()


def mismatches(shown: Shown, output: str) -> list[str]:
    """The lines of ``shown`` that ``output`` does not print (in order; `...` is a wildcard)."""
    actual = [_mask(a) for a in output.splitlines()]
    missing, at = [], 0
    for want in shown.lines:
        if want.strip() == "...":  # lines left out
            continue
        parts = [p for p in (_mask(p) for p in want.split("...")) if p.strip()]

        def fits(line: str, parts: list[str] = parts, whole: str = want) -> bool:
            if "..." not in whole:
                return line == _mask(whole)
            pos = 0
            for p in parts:
                k = line.find(p.strip(), pos)
                if k < 0:
                    return False
                pos = k + len(p.strip())
            return True

        k = next((i for i in range(at, len(actual)) if fits(actual[i])), None)
        if k is None:
            missing.append(want)
        else:
            at = k + 1
    return missing


def test_the_readme_console_blocks_are_found() -> None:
    shown = shown_commands(README.read_text(encoding="utf-8"))
    assert len(shown) >= 10 and all(s.command.startswith("scp-arm ") for s in shown)
    assert any(s.exit_code == 3 for s in shown) and any(s.exit_code == 1 for s in shown)
    fake = Shown("scp-arm x", ("a: optimal  J = 1.5  solve 3.0 ms  ...  gap 0", "  ..."), 0)
    assert mismatches(fake, "a: optimal  J = 1.5  solve 9.9 ms  x y  gap 0\nmore\n") == []
    assert mismatches(fake, "a: optimal  J = 1.6  solve 9.9 ms  x y  gap 0\n") == [fake.lines[0]]


@pytest.mark.slow
@pytest.mark.parametrize("shown", shown_commands(README.read_text(encoding="utf-8")), ids=lambda s: s.command)
def test_a_readme_console_command_prints_what_the_readme_shows(shown: Shown, tmp_path) -> None:
    exe = shutil.which("scp-arm")
    if exe is None:  # pragma: no cover - the package is installed for the tests
        pytest.skip("scp-arm is not on PATH")
    cmd = shown.command.split(";")[0]  # (the README's `; echo "exit $?"`)
    proc = subprocess.run(["bash", "-c", cmd], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          check=False, env={"PATH": str(Path(exe).parent) + ":/usr/bin:/bin", "CI": "1"})
    assert proc.returncode == (shown.exit_code if shown.exit_code is not None else 0), proc.stderr
    missing = mismatches(shown, proc.stdout + proc.stderr)
    assert not missing, f"{shown.command}: not printed:\n" + "\n".join(missing) + "\n--- printed:\n" + proc.stdout \
        + proc.stderr
