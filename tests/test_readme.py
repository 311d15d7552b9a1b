"""Every Python example of the README runs as written; the first prints what the README says."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


def test_the_readme_has_examples() -> None:
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("k", range(len(BLOCKS)))
def test_readme_example_runs(k: int, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(BLOCKS[k], f"README.md example {k + 1}", "exec"), {"__name__": "__readme__"})
    printed = out.getvalue().splitlines()
    assert printed, "an example prints what it shows"
    if k == 0:  # the README shows this one's output under "prints"
        shown = re.search(r"\nprints\n\n```\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
        assert shown is not None
        expected = shown.group(1).strip().splitlines()
        assert printed[0] == expected[0] and printed[2] == expected[2]
        assert printed[1].split()[0] == expected[1].split()[0] == "defect"
        assert float(printed[1].split()[1]) <= 1e-12  # roundoff may differ across machines; the size may not
