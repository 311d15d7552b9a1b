"""The report: regenerated from nothing, atomically; its claims computed from the results."""

from __future__ import annotations

import pytest


def test_failed_report_leaves_the_previous_one(tmp_path, monkeypatch):
    out = tmp_path / "rep"
    out.mkdir()
    (out / ".scp-arm-report").write_text("a previous report")
    (out / "report.md").write_text("previous")
    import scp_arm.outputs.report as rep

    def boom(*_a, **_k):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(rep, "solve", boom)
    with pytest.raises(RuntimeError):
        rep.build_report(out, N=10, gif=False)
    assert (out / "report.md").read_text() == "previous"
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]



def test_report_facts_are_computed_from_the_results():
    from scp_arm import Constraints, preset, solve
    from scp_arm.outputs.convexity_verdicts import analyse
    from scp_arm.outputs.report_text import ReportFacts

    results = {k: solve(preset(k if k != "time-scp" else "time", N=20)) for k in ("accel", "time", "ee-pose")}
    verdicts = {k: analyse(results[k].problem) for k in results}
    facts = ReportFacts.measure(results, verdicts, 0.0)
    # Δθ = [0.9, 1.4]: joint 2 binds at |θ̈| = 10, joint 1 runs at 10·0.9/1.4
    assert facts.bang_bang == [2]
    assert facts.accel_fraction[0] == pytest.approx(0.9 / 1.4, rel=1e-12)
    assert facts.j_closed == pytest.approx(12 * (0.81 + 1.96) / 16 * 400 / 399, rel=1e-14)
    assert "on the outer workspace boundary and on the ground: 1 configuration" in facts.start_pose
    assert min(facts.lowest_time) > 0.0  # the ground is inactive on the report's move
    # another move, other limits: the claims follow the numbers, not a template
    other = solve(preset("time", N=20, constraints=Constraints(amax=(10.0, 1.0), ground=True, theta2_margin=0.01)))
    facts2 = ReportFacts.measure({**results, "time": other}, verdicts, 0.0)
    assert facts2.bang_bang == [2] and facts2.accel_fraction[0] == pytest.approx(0.9 / 1.4 / 10.0, rel=1e-12)


def test_a_carried_files_day_is_its_run_stamp_not_its_file_time(tmp_path):
    # a clone or a copy gives every file today's time: the day a slow command ran is in its output
    import os
    import time

    from scp_arm._io import run_day, run_stamp

    stamped = tmp_path / "study.md"
    stamped.write_text("# A study\n\n<!-- run 2026-12-22 -->\n\nmore\n\n<!-- run 2026-12-23 -->\n", encoding="utf-8")
    os.utime(stamped, (0, 0))  # 1970: the file's time is not what is read
    assert run_day(stamped) == "2026-12-23"  # the last stamp
    bare = tmp_path / "bare.md"
    bare.write_text("# no stamp\n", encoding="utf-8")
    assert run_day(bare) == "on an unknown day"
    today = tmp_path / "today.md"
    today.write_text(run_stamp(), encoding="utf-8")
    assert run_day(today) == time.strftime("%Y-%m-%d", time.gmtime())
    # every carried study in the committed report is stamped
    from pathlib import Path

    from scp_arm.outputs.report import CARRIED

    report = Path(__file__).resolve().parents[2] / "report"
    for name in CARRIED:
        if name.endswith(".md") and (report / name).is_file():
            assert run_day(report / name) != "on an unknown day", name
