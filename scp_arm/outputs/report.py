"""``scp-arm report``: regenerate the report folder from nothing — every figure, table and number.

Every number and every claim in the text is computed in the run (:class:`ReportFacts`); the
template holds only words about the seed report and the method. The folder is written to a
temporary sibling and moved into place at the end, so a failed run leaves the previous report
intact.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from glob import escape as glob_escape
from pathlib import Path

from ..errors import InvalidParameterError
from ..problem.definition import Constraints, ControlMode, PoseBC, Problem
from ..problem.presets import preset
from ..results.result import Result, Status, jsonable
from ..solve import solve
from .convexity_verdicts import ConvexityVerdict, analyse
from .following import ReportFollowing, following_numbers, measure_following, report_markdown
from .report_figures import FEASIBLE_REGION, POSE_ANALYSIS, feasible_region_figure, pose_analysis_figure
from .report_text import ReportFacts, markdown

__all__ = ["ReportSummary", "build_report"]

#: the rows of the report: name → (problem, keyword arguments of solve)
_Row = tuple[Problem, dict[str, object]]
#: the figure of "Following the motion"
FOLLOWING = "fig_following.png"
_TRAJECTORY_FIGURES = {"accel": "fig_accel.png", "torque": "fig_torque.png", "torque-1": "fig_torque_straight.png",
                       "time": "fig_time.png",
                       "time-torque": "fig_time_torque.png", "ee-pose-relaxed": "fig_ee_relaxed.png"}


@dataclass(frozen=True)
class ReportSummary:
    out: Path
    files: tuple[str, ...]
    seconds: float


def _problems(N: int) -> dict[str, _Row]:
    n_small = max(N // 2, 10)
    time_problem = preset("time", N=N)
    return {
        "accel": (preset("accel", N=N), {}),
        "torque": (preset("torque", N=N), {}),
        "torque-1": (preset("torque", N=N), {"starts": 1}),
        "time": (time_problem, {}),
        "time-scp": (time_problem, {"relaxation_first": False}),
        "time-torque": (preset("time", N=n_small, control=ControlMode.TORQUE,
                               constraints=Constraints(theta2_margin=0.01, ground=True, tau_max=(30.0, 30.0))), {}),
        "ee-pose": (preset("ee-pose", N=N), {}),
        "ee-pose-relaxed": (preset("ee-pose", N=N, goal=PoseBC(0.4, 0.4, None, label="posef")), {}),
    }


def _draw(tmp: Path, results: dict[str, Result], gif: bool, following: ReportFollowing | None = None) -> dict[str, str]:
    """Every figure into ``tmp``; returns {role: file name}."""
    from .plotting import plot_convergence, plot_tracking, plot_trajectory, save_figure
    from .workspace_plots import plot_snapshots, save_animation

    files: dict[str, str] = {}
    # each figure titled by its row of the report ("torque-1", "ee-pose-relaxed"), not its preset
    results = {k: replace(r, problem=r.problem.replace(name=k)) for k, r in results.items()}
    for k, name in _TRAJECTORY_FIGURES.items():
        save_figure(plot_trajectory(results[k], results[k].problem), tmp / name)
        files[f"traj:{k}"] = name
    save_figure(feasible_region_figure(results["time"].problem, results["time"].x), tmp / FEASIBLE_REGION)
    save_figure(pose_analysis_figure(results["ee-pose"].problem), tmp / POSE_ANALYSIS)
    files.update({"region": FEASIBLE_REGION, "pose": POSE_ANALYSIS})
    for k in ("torque", "torque-1", "time-scp", "time-torque", "ee-pose-relaxed"):
        if results[k].history:  # (the search's answer: the run that gave it)
            key = {"time-scp": "time", "torque-1": "torque_straight"}.get(k, k)
            save_figure(plot_convergence(results[k]), tmp / f"fig_convergence_{key}.png")
            files[f"conv:{key}"] = f"fig_convergence_{key}.png"
    for k in ("accel", "torque", "torque-1", "time", "ee-pose-relaxed"):
        r = results[k]
        if r.status is Status.OPTIMAL:
            save_figure(plot_snapshots(r, r.problem.arm), tmp / f"snapshots_{k}.png")
            files[f"snap:{k}"] = f"snapshots_{k}.png"
            if gif:
                save_animation(r, r.problem.arm, tmp / f"anim_{k}.gif")
                files[f"anim:{k}"] = f"anim_{k}.gif"
    if following is not None:
        case = following.figure_case
        save_figure(plot_tracking(following.best, case.open_loop, case.closed_loop,
                                  title=f"the best torque motion, {case.case.name}:\nfinal error open loop "
                                        f"{case.open_loop.final_error:.2g}, closed loop "
                                        f"{case.closed_loop.final_error:.2g} [rad, rad/s]"), tmp / FOLLOWING)
        files["following"] = FOLLOWING
    return files


#: the search study's outputs (the main one, then those of other seeds)
_STUDIES = ("global_search_study", "global_search_study_seed1", "global_search_study_seed2",
            "global_search_study_seed3", "global_search_study_seed5", "global_search_study_seed6",
            "global_search_study_seed7", "global_search_study_seed8")
#: outputs of the slow commands (``scp-arm bench``, ``analysis/global_search_study.py``) that a
#: report run carries over from the previous report instead of recomputing
CARRIED = ("bench.md", "bench_scaling.png", "bench.json", "resolved_study.md", "resolved_study.json",
           "rigid_arm_study.md", "rigid_arm_study.json") + tuple(
    f"{s}.{ext}" for s in _STUDIES for ext in ("md", "json"))


def _carry_bench(out: Path, tmp: Path) -> list[str]:
    """The benchmark and the search study are their own (slow) commands: their files come over
    from the previous report, and report.md links them."""
    names = [n for n in CARRIED if (out / n).is_file()]
    for n in names:
        shutil.copy2(out / n, tmp / n)

    from .._io import run_day

    def made(name: str, command: str) -> str:
        return f"carried over: made by `{command}`, last run {run_day(out / name)}"

    with (tmp / "report.md").open("a", encoding="utf-8") as fh:
        if "resolved_study.md" in names:
            fh.write("\n## The default solve against IPOPT from 40 starts, on the resolved problem\n\n"
                     "36 seeded random torque moves (T 1.9–3 s, N 40–100), the arm's exact flow between the nodes "
                     f"(flow_tol 1e-6) ({made('resolved_study.md', 'python analysis/resolved_study.py --out report')})"
                     ": [resolved_study.md](resolved_study.md).\n")
        if "rigid_arm_study.md" in names:
            fh.write("\n## Other rigid arms: the default search against IPOPT from 20 starts\n\n"
                     "Seeded torque moves of random rigid arms (link inertias, centres of mass off the link ends, "
                     "payload, damping, armature; horizontal and torque-limited ones), resolved "
                     f"({made('rigid_arm_study.md', 'python analysis/rigid_arm_study.py --out report')}): "
                     "[rigid_arm_study.md](rigid_arm_study.md).\n")
        if "global_search_study.md" in names:
            more = [f"{s}.md" for s in _STUDIES[1:] if f"{s}.md" in names]
            study = made("global_search_study.md", "python analysis/global_search_study.py --out report")
            fh.write("\n## The global search against IPOPT from 40 starts, on the raw grid\n\n30 seeded random moves "
                     "on the raw grid (one RK4 step per interval, `flow_tol=None`: the transcription's optima, on "
                     f"fast swings partly the integrator's) ({study}): "
                     "[global_search_study.md](global_search_study.md)"
                     + (" (and 30 more per seed: " + ", ".join(f"[{n}]({n})" for n in more) + ")" if more else "")
                     + ".\n")
        if "bench.md" in names:
            body = (out / "bench.md").read_text(encoding="utf-8").split("\n", 1)[1]
            fh.write(f"\n## Speed ({made('bench.md', 'scp-arm bench')}; on the raw grid, the peers' "
                     "transcription)\n" + body)
    return names


#: written into a report being built: only folders with it or with MARKER are ever cleaned up
PARTIAL = ".scp-arm-partial"


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unavailable."""
    from .._io import linux_libc

    libc = linux_libc()
    if libc is None or not hasattr(libc, "renameat2"):  # pragma: no cover - not Linux, or glibc < 2.28
        return False
    at_fdcwd, rename_exchange = -100, 2
    return libc.renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def _swap(tmp: Path, out: Path) -> None:
    """Put the finished report ``tmp`` at ``out``: one atomic exchange where the system has it
    (the real name always holds a whole report, old or new), else two renames with the old
    report kept as ``.NAME.scp-arm-old-PID`` until the new one is in place (restored by the next run
    if a kill falls between them). The old report is then deleted."""
    if not out.exists():
        os.replace(tmp, out)
        return
    if _exchange(tmp, out):
        (tmp / PARTIAL).touch()  # tmp now holds the old report: debris if we die before the next line
        shutil.rmtree(tmp, ignore_errors=True)
        return
    backup = out.parent / f"{_debris_prefix(out)}old-{os.getpid()}"  # pragma: no cover - Linux has renameat2
    os.replace(out, backup)  # pragma: no cover
    os.replace(tmp, out)  # pragma: no cover
    shutil.rmtree(backup, ignore_errors=True)  # pragma: no cover


def _recover_and_clean(out: Path) -> list[str]:
    """Before a run (holding the lock): restore a report a kill left as ``.NAME.scp-arm-old-PID``
    when the real name is gone, and delete the temporary folders of killed runs — only folders
    named by this command (``.NAME.scp-arm-…``, a name no user folder takes by accident) that it
    marked. Returns what was done, for the log."""
    done = []
    debris = sorted(p for p in out.parent.glob(f"{glob_escape(_debris_prefix(out))}*") if p.is_dir())
    if not out.exists():
        for p in debris:
            old = p.name.startswith(f"{_debris_prefix(out)}old-")
            if old and (p / MARKER).is_file() and not (p / PARTIAL).exists():
                os.replace(p, out)
                done.append(f"restored {out} from {p.name} (a run was killed while swapping)")
                break
    for p in debris:
        if p.exists() and ((p / PARTIAL).exists() or (p / MARKER).is_file()):
            shutil.rmtree(p, ignore_errors=True)
            done.append(f"removed {p.name} (left by a killed run)")
    return done


class _Lock:
    """An exclusive lock on ``.NAME.lock`` beside the report: a second run exits 2 at once."""

    def __init__(self, out: Path) -> None:
        self.path = out.parent / f".{out.name}.lock"
        self.fd: int | None = None

    def __enter__(self) -> _Lock:
        import fcntl

        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # POSIX: not inherited by forked workers
            except OSError:
                os.close(fd)
                raise InvalidParameterError("--out", str(self.path.parent / self.path.name[1:-5]),
                                            "is being written by another scp-arm report run right now "
                                            "(wait for it to finish)") from None
            try:  # the file we locked is still the one at the path (a finishing run may have unlinked it)
                if os.stat(self.path).st_ino == os.fstat(fd).st_ino:
                    self.fd = fd
                    return self
            except FileNotFoundError:
                pass
            os.close(fd)

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            try:
                os.unlink(self.path)
            finally:
                os.close(self.fd)


def _write(tmp: Path, results: dict[str, Result], verdicts: dict[str, ConvexityVerdict], elapsed: float,
           figures: dict[str, str], following: ReportFollowing | None = None) -> list[str]:
    facts = ReportFacts.measure(results, verdicts, elapsed)
    text = markdown(facts, figures)
    if following is not None:
        text += "\n" + report_markdown(following, figures["following"])
    (tmp / "report.md").write_text(text, encoding="utf-8")
    numbers = {k: {kk: vv for kk, vv in r.to_dict().items() if kk not in ("t", "x", "u", "history")}
               for k, r in results.items()}
    numbers["convexity"] = {k: v.to_dict() for k, v in verdicts.items()}
    if following is not None:
        numbers["following"] = following_numbers(following)
    (tmp / "results.json").write_text(json.dumps(jsonable(numbers), indent=1, allow_nan=False), encoding="utf-8")
    return ["report.md", "results.json"]


#: written into every report folder: only such a folder (or an empty one) is ever replaced
MARKER = ".scp-arm-report"


def _debris_prefix(out: Path) -> str:
    """The name prefix of this command's temporary and backup folders beside ``out``."""
    return f".{out.name}.scp-arm-"


#: the files of a report whose marker has no manifest (written before the manifest was)
_LEGACY_FILES = re.compile(r"(report\.md|results\.json|(fig|anim|snapshots|bench)_[\w.-]+\.(png|gif)|"
                           r"bench\.(md|json)|bench_scaling\.png|"
                           r"(global_search|resolved|rigid_arm)_study[\w-]*\.(md|json))")


def _foreign(folder: Path) -> list[str] | None:
    """The entries of ``folder`` this command did not write (None: it holds no report of ours at
    all). A report's marker lists its files; the outputs of our slow commands (:data:`CARRIED`, written
    into a report by ``scp-arm bench`` and the studies, and carried into the next one) are ours too;
    anything else in it is the user's."""
    marker = folder / MARKER
    if not marker.is_file():
        return None
    try:
        lines = marker.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    listed = {ln[2:] for ln in lines if ln.startswith("- ")}
    names = sorted(p.name for p in folder.iterdir() if p.name != MARKER)
    if listed:
        return [n for n in names if n not in listed and n not in CARRIED]
    return [n for n in names if not _LEGACY_FILES.fullmatch(n)]


def _is_report(folder: Path) -> bool:
    """Is ``folder`` a report this command wrote, and nothing else (its marker, whose manifest
    lists every file in it)?"""
    return _foreign(folder) == []


def check_target(out: Path) -> None:
    """Refuse, before any work, a target that is a file or a folder holding anything but a report."""
    if out.exists() and not out.is_dir():
        raise InvalidParameterError("--out", str(out), "is a file: give a folder (new, empty, or a previous report)")
    if out.is_dir() and any(out.iterdir()) and not _is_report(out):
        foreign = _foreign(out)
        if foreign is None:  # no report of ours: every entry is the user's
            foreign = sorted(p.name for p in out.iterdir())
        what = (f"holds files that are not a previous scp-arm report ({', '.join(foreign[:5])}"
                f"{', …' if len(foreign) > 5 else ''}): move them out" if foreign else
                "holds files that are not a previous scp-arm report")
        raise InvalidParameterError("--out", str(out), what + "; give a new or empty folder, or a previous report "
                                    "(it is replaced whole)")


def build_report(out: str | os.PathLike[str] = "report", *, N: int = 100, gif: bool = True,
                 log: Callable[[str], None] | None = None, progress: bool | None = False) -> ReportSummary:
    """Solve every problem, analyse convexity, draw every figure, write ``out/report.md``.

    ``out`` must be new, empty, or a previous report (raises InvalidParameterError otherwise):
    nothing else is ever replaced. ``log`` gets a line per step; ``progress``: a bar on stderr
    (None: when stderr is a terminal)."""
    t_start = time.perf_counter()
    out = Path(out).resolve()
    check_target(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with _Lock(out):
        return _build(out, N, gif, log or (lambda _m: None), t_start, progress)


def _build(out: Path, N: int, gif: bool, say: Callable[[str], None], t_start: float,
           progress: bool | None) -> ReportSummary:
    from ..progress import progress_bar

    for line in _recover_and_clean(out):
        say(line)
    check_target(out)
    problems = _problems(N)  # (validates N) before anything is written
    tmp = Path(tempfile.mkdtemp(prefix=_debris_prefix(out), dir=out.parent))
    os.chmod(tmp, 0o755)
    (tmp / PARTIAL).touch()
    bar = progress_bar(len(problems) + 3, "report", "step", enabled=progress)
    try:
        results: dict[str, Result] = {}
        for name, (problem, kwargs) in problems.items():
            say(f"solving {name} (N = {problem.N}) ...")
            bar.set_postfix_str(f"solving {name}")
            results[name] = solve(problem, **kwargs)  # type: ignore[arg-type]
            bar.update(1)
        verdicts = {k: analyse(results[k].problem) for k in ("accel", "torque", "time", "ee-pose", "ee-pose-relaxed")}
        following = None
        if all(results[k].status is Status.OPTIMAL for k in ("torque", "torque-1")):
            say("following the torque motions (time-varying LQR, random trials) ...")
            bar.set_postfix_str("following the motions")
            following = measure_following(results["torque"], results["torque-1"])
        bar.update(1)
        say("drawing figures ...")
        bar.set_postfix_str("drawing figures")
        figures = _draw(tmp, results, gif, following)
        bar.update(1)
        say("writing report.md ...")
        files = list(figures.values()) + _write(tmp, results, verdicts, time.perf_counter() - t_start, figures,
                                                following)
        files += _carry_bench(out, tmp)
        names = sorted({*files, *(p.name for p in tmp.iterdir() if p.name not in (MARKER, PARTIAL))})
        (tmp / MARKER).write_text("written by scp-arm report; the folder is replaced whole on the next run, and only "
                                  "while it holds nothing but these files:\n" + "".join(f"- {n}\n" for n in names),
                                  encoding="utf-8")
        (tmp / PARTIAL).unlink()
        _swap(tmp, out)
        bar.update(1)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        bar.close()
    return ReportSummary(out, tuple(sorted(files)), time.perf_counter() - t_start)
