"""
The side-by-side results table of docs/results.md: copies the small files of finished rl-zoo runs (evaluations,
arguments, configuration and the training time; not the models) into a results folder, so that the table and the
curves can be redrawn from the repository, then writes the table, with the published anchors beside each task, between
the ``<!-- results-table -->`` markers of the document, and draws the learning curves with scripts/plot_results.py.
Between the ``<!-- time-to-return-table -->`` markers, where the document has them, it writes when each run's
evaluation first reached 0.9 x SAC's final return on its task, in env steps and in minutes of training.
Without ``-f`` it redraws both tables from the results folder alone.

Usage: python scripts/results_table.py [-f logs/results-dmc] [--results docs/results] [--doc docs/results.md]
"""

import argparse
import csv
import json
import shutil
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from sb3_hmp.zoo.results import WALL_TIME_FILE, RunRecord, find_runs

# Mean returns at 100k env steps with state observations: SAC from pytorch_sac's DMC curves, MPO from the 10-seed
# baseline score files of the DreamerV3 repository (scores/); as quoted in issue 11.
PUBLISHED_AT_100K = {
    "sb3_hmp/dmc-cartpole-swingup-v0": {"SAC": 829, "MPO": 792},
    "sb3_hmp/dmc-walker-walk-v0": {"SAC": 847, "MPO": 300},
    "sb3_hmp/dmc-finger-spin-v0": {"SAC": 790, "MPO": 464},
    "sb3_hmp/dmc-cheetah-run-v0": {"SAC": 213, "MPO": 216},
    "sb3_hmp/dmc-reacher-hard-v0": {"MPO": 136},
}
BEGIN, END = "<!-- results-table -->", "<!-- /results-table -->"
TIME_BEGIN, TIME_END = "<!-- time-to-return-table -->", "<!-- /time-to-return-table -->"
THRESHOLD_FRACTION = 0.9  # of SAC's final return on the task
COPIED_FILES = (
    "evaluations.npz",
    "*/args.yml",
    "*/config.yml",
    "*/command.txt",
    "0.monitor.csv",
    "training_log.csv",
    "resumes.json",
)


def run_identity(run_folder: Path) -> str:
    """:return: What tells two runs apart though rl-zoo named their folders alike: the monitor's start-time header."""
    monitor = run_folder / "0.monitor.csv"
    if monitor.is_file():
        with monitor.open() as file:
            return file.readline()
    return (run_folder / "evaluations.npz").read_bytes().hex()


def target_folder(results: Path, record: RunRecord) -> Path:
    """
    :return: ``results/<algo>/<run folder>/`` if free or holding this same run (a later copy of a run updates it);
        otherwise the next free ``<env>_<n>``, since every log folder numbers its runs from 1.
    """
    target = results / record.algo / record.path.name
    prefix, _ = record.path.name.rsplit("_", 1)
    number = 1
    while target.exists() and run_identity(target) != run_identity(record.path):
        number += 1
        target = results / record.algo / f"{prefix}_{number}"
    return target


def collect(records: list[RunRecord], results: Path) -> list[Path]:
    """
    Copy each run's small files to ``results/<algo>/<run folder>/`` (renumbered when another run holds that name). A
    run without its final model (still training, or stopped) is copied as it stands, its evaluations so far, and
    tabled as unfinished.
    """
    copied = []
    for record in records:
        target = target_folder(results, record)
        for pattern in COPIED_FILES:
            for source in record.path.glob(pattern):
                destination = target / source.relative_to(record.path)
                destination.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source, destination)
        wall_time = record.wall_time_s if np.isfinite(record.wall_time_s) else None
        (target / WALL_TIME_FILE).write_text(json.dumps({"wall_time_s": wall_time}) + "\n")
        copied.append(target)
    return copied


def run_order(record: RunRecord) -> tuple:
    """:return: The tables' order: task, learner, cadence, action samples (more first), seed."""
    return (record.env_id, record.algo, record.updates_per_env_step, -(record.action_samples or 0), record.seed)


def samples_cell(record: RunRecord) -> str:
    return "-" if record.action_samples is None else str(record.action_samples)


def table(records: list[RunRecord]) -> str:
    """:return: One markdown row per run, grouped by task, with the anchors of its task."""
    lines = [
        "| task | learner | gradient steps per env step | action samples | seed | steps | final return | best return "
        "| wall-clock (min) | SAC anchor | MPO anchor |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for record in sorted(records, key=run_order):
        anchors = PUBLISHED_AT_100K.get(record.env_id, {})
        task = record.env_id.removeprefix("sb3_hmp/dmc-").removesuffix("-v0")
        minutes = f"{record.wall_time_s / 60:.0f}" if np.isfinite(record.wall_time_s) else "unfinished"
        lines.append(
            f"| {task} | {record.algo} | {record.updates_per_env_step:g} | {samples_cell(record)} | {record.seed} "
            f"| {int(record.timesteps[-1])} "
            f"| {record.mean_returns[-1]:.0f} | {record.mean_returns.max():.0f} | {minutes} "
            f"| {anchors.get('SAC', '')} | {anchors.get('MPO', '')} |"
        )
    return "\n".join(lines) + "\n"


def time_to_return(
    timesteps: np.ndarray, mean_returns: np.ndarray, threshold: float, clock_steps: np.ndarray, clock_s: np.ndarray
) -> tuple[int | None, float]:
    """
    When a run's evaluation mean first reaches ``threshold``.

    :param timesteps: Env steps of each evaluation.
    :param mean_returns: Mean evaluation return at each of them.
    :param threshold: The return to reach.
    :param clock_steps: Env steps at which the training time is known, increasing.
    :param clock_s: Training seconds at each of them; linear in env steps in between.
    :return: The env steps of the first evaluation at or above ``threshold`` and the training seconds there, or
        ``(None, nan)`` if no evaluation reaches it; the seconds are NaN where the clock does not reach that step.
    """
    reached = np.flatnonzero(np.asarray(mean_returns) >= threshold)
    if len(reached) == 0:
        return None, float("nan")
    steps = int(timesteps[reached[0]])
    if len(clock_steps) == 0 or not clock_steps[0] <= steps <= clock_steps[-1]:
        return steps, float("nan")
    return steps, float(np.interp(steps, clock_steps, clock_s))


def read_monitor(run_folder: Path) -> tuple[float, np.ndarray, np.ndarray] | None:
    """
    :return: The run's ``0.monitor.csv``: its ``t_start`` (Unix time), the env steps at the end of each episode
        and the seconds since ``t_start`` there (the monitor's ``t``); None without a monitor file or episodes.
    """
    monitor = run_folder / "0.monitor.csv"
    if not monitor.is_file():
        return None
    with monitor.open() as file:
        t_start = float(json.loads(file.readline().lstrip("#"))["t_start"])
        rows = list(csv.DictReader(file))
    if not rows:
        return None
    steps = np.cumsum([int(row["l"]) for row in rows])
    return t_start, steps, np.array([float(row["t"]) for row in rows])


def read_resumes(run_folder: Path) -> list[dict]:
    """:return: The run's ``resumes.json`` (checkpoint steps, checkpoint time, time resumed), empty if not resumed."""
    resumes = run_folder / "resumes.json"
    return list(json.loads(resumes.read_text())) if resumes.is_file() else []


def training_clock(record: RunRecord) -> tuple[np.ndarray, np.ndarray, bool]:
    """
    The run's training time against its env steps.

    From ``0.monitor.csv``: the seconds from the run's start to the end of each training episode (the evaluations
    before it included), less the pauses of a resumed run (each resume's ``resumed_at - checkpoint_time``, as
    ``wall_time.json`` counts them) from the episodes after its checkpoint. Without a monitor: ``wall_time.json``'s
    total, spread linearly over the env steps.

    :return: Env steps, training seconds at each (from 0 at step 0), and whether they are the linear spread.
    """
    monitor = read_monitor(record.path)
    if monitor is None:
        if not np.isfinite(record.wall_time_s):
            return np.array([]), np.array([]), True
        return np.array([0.0, float(record.timesteps[-1])]), np.array([0.0, record.wall_time_s]), True
    _, steps, seconds = monitor
    for resume in read_resumes(record.path):
        pause = float(resume["resumed_at"]) - float(resume["checkpoint_time"])
        seconds = np.where(steps > int(resume["checkpoint_steps"]), seconds - pause, seconds)
    return np.concatenate([[0.0], steps]), np.concatenate([[0.0], seconds]), False


def running_spans(record: RunRecord) -> list[tuple[float, float]]:
    """
    :return: The Unix times the run was training, from its monitor's ``t_start`` to its last episode, split at each
        resume (stopped at its checkpoint's time, going on at ``resumed_at``); empty without a monitor.
    """
    monitor = read_monitor(record.path)
    if monitor is None:
        return []
    t_start, _, seconds = monitor
    begin, spans = t_start, []
    for resume in sorted(read_resumes(record.path), key=lambda resume: float(resume["resumed_at"])):
        spans.append((begin, float(resume["checkpoint_time"])))
        begin = float(resume["resumed_at"])
    spans.append((begin, t_start + float(seconds[-1])))
    return spans


def sessions(spans: list[list[tuple[float, float]]]) -> list[int | None]:
    """
    Group runs that trained side by side: two runs are in one session if some of their spans overlap, and sessions
    chain (a run overlapping two others joins their sessions).

    :param spans: Each run's ``(start, end)`` times.
    :return: Each run's session, numbered 0, 1, ... by start time; None for a run without spans.
    """
    group = list(range(len(spans)))

    def root(run: int) -> int:
        while group[run] != run:
            run = group[run]
        return run

    for first in range(len(spans)):
        for second in range(first + 1, len(spans)):
            if any(a < d and c < b for a, b in spans[first] for c, d in spans[second]):
                group[root(second)] = root(first)
    starts: dict[int, float] = {}
    for run, run_spans in enumerate(spans):
        if run_spans:
            starts[root(run)] = min(starts.get(root(run), np.inf), min(start for start, _ in run_spans))
    number = {group_root: index for index, group_root in enumerate(sorted(starts, key=lambda r: starts[r]))}
    return [number[root(run)] if run_spans else None for run, run_spans in enumerate(spans)]


def utc(time_s: float, fmt: str) -> str:
    """:return: The Unix time ``time_s`` as UTC in ``fmt``."""
    return datetime.fromtimestamp(time_s, tz=timezone.utc).strftime(fmt)


def time_to_return_table(records: list[RunRecord]) -> str:
    """
    :return: Per run, the env steps and training minutes at which its evaluation mean first reached 0.9 x the final
        return of its task's SAC run (the mean of the finals if several), with the session it trained in, and a note.
    """
    all_spans = [running_spans(record) for record in records]
    session_of = sessions(all_spans)
    session_span: dict[int, tuple[float, float]] = {}
    for session, spans in zip(session_of, all_spans, strict=True):
        if session is not None:
            begin, end = session_span.get(session, (np.inf, -np.inf))
            session_span[session] = (min(begin, spans[0][0]), max(end, spans[-1][1]))

    def session_label(session: int | None) -> str:
        if session is None:
            return "unknown"
        begin, end = session_span[session]
        same_day = utc(begin, "%Y-%m-%d") == utc(end, "%Y-%m-%d")
        return f"{session + 1}: {utc(begin, '%Y-%m-%d %H:%M')} to {utc(end, '%H:%M' if same_day else '%m-%d %H:%M')}"

    lines = [
        "| task | threshold | learner | gradient steps per env step | action samples | seed | session (UTC) "
        "| env steps to threshold | minutes to threshold |",
        "|---|---|---|---:|---:|---:|---|---:|---:|",
    ]
    interpolated = 0
    order = sorted(range(len(records)), key=lambda i: run_order(records[i]))
    for index in order:
        record = records[index]
        task = record.env_id.removeprefix("sb3_hmp/dmc-").removesuffix("-v0")
        sac = [other for other in records if other.algo == "sac" and other.env_id == record.env_id]
        if not sac:
            threshold_cell, steps_cell, minutes_cell = "no SAC run", "", ""
        else:
            final = float(np.mean([other.mean_returns[-1] for other in sac]))
            threshold = THRESHOLD_FRACTION * final
            seeds = ", ".join(str(other.seed) for other in sac)
            finals = "final" if len(sac) == 1 else "mean of the finals"
            threshold_cell = (
                f"{threshold:.0f} = {THRESHOLD_FRACTION:g} x {final:.0f} (SAC seed{'s' * (len(sac) > 1)} {seeds}, {finals})"
            )
            clock_steps, clock_s, linear = training_clock(record)
            steps, seconds = time_to_return(record.timesteps, record.mean_returns, threshold, clock_steps, clock_s)
            if steps is None:
                steps_cell, minutes_cell = f"not reached (best {record.mean_returns.max():.0f})", ""
            else:
                steps_cell = str(steps)
                if not np.isfinite(seconds):
                    minutes_cell = "unknown"
                else:
                    interpolated += linear
                    minutes_cell = f"{'≈' * linear}{seconds / 60:.0f}"
        lines.append(
            f"| {task} | {threshold_cell} | {record.algo} | {record.updates_per_env_step:g} | {samples_cell(record)} "
            f"| {record.seed} "
            f"| {session_label(session_of[index])} | {steps_cell} | {minutes_cell} |"
        )
    resumed = sum(bool(read_resumes(record.path)) for record in records)
    note = (
        "\nThe env steps are those of the first evaluation whose mean reaches the threshold. The minutes are the run's "
        "training time at the end of its training episode that ends at that step (`0.monitor.csv`'s `t`, seconds from "
        "the run's start; the time of the earlier evaluations counts, that of the evaluation at that step does not)"
        + (
            f"; the {resumed} resumed run{'s' * (resumed != 1)} (`resumes.json`) count without the time they lay stopped "
            "(resumed at minus the checkpoint's time, as `wall_time.json` does)"
            if resumed
            else ""
        )
        + (
            f"; ≈ marks {interpolated} run{'s' * (interpolated != 1)} without a monitor file, whose `wall_time.json` total "
            "is spread linearly over its env steps"
            if interpolated
            else ""
        )
        + ". Runs of one session trained at overlapping times (from the monitor's start time to its last episode, split "
        "at resumes), side by side where they ran on one machine; wall-clock minutes compare only within a session, "
        "and even there the runs overlapped with different neighbours for parts of their time.\n"
    )
    return "\n".join(lines) + "\n" + note


def check_markers(document: Path, begin: str = BEGIN, end: str = END) -> str:
    """:return: The document's text, once it is known to hold the table markers."""
    content = document.read_text() if document.is_file() else ""
    if begin not in content or end not in content:
        raise SystemExit(f"results_table: {document} has no {begin} ... {end} markers; add them where the table goes.")
    return content


def replaced_between_markers(document: Path, text: str, begin: str = BEGIN, end: str = END) -> str:
    """:return: The document's text with what lies between the ``begin`` and ``end`` markers replaced by ``text``."""
    content = check_markers(document, begin, end)
    head, rest = content.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{text}{end}{tail}"


def write_between_markers(document: Path, text: str, begin: str = BEGIN, end: str = END) -> None:
    """Replace what lies between the ``begin`` and ``end`` markers of ``document`` with ``text``."""
    document.write_text(replaced_between_markers(document, text, begin, end))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-f", "--log-folder", type=Path, action="append", default=None, help="rl-zoo log folders")
    parser.add_argument("--results", type=Path, default=Path("docs/results"), help="where the small files go")
    parser.add_argument("--doc", type=Path, default=Path("docs/results.md"))
    parser.add_argument("--no-plot", action="store_true", help="skip the learning curves")
    args = parser.parse_args(argv)
    check_markers(args.doc)  # before anything is copied
    for folder in args.log_folder or []:
        if not folder.is_dir():
            parser.error(f"-f {folder}: no such folder. Pass the -f folder of the training runs, e.g. logs/results-dmc.")
        collect(find_runs([folder]), args.results)
    records = find_runs([args.results])
    if not records:
        parser.error(f"no runs with evaluations under {args.results}; run `make benchmark-results` first.")
    write_between_markers(args.doc, table(records))
    if TIME_BEGIN in args.doc.read_text() and TIME_END in args.doc.read_text():
        write_between_markers(args.doc, time_to_return_table(records), TIME_BEGIN, TIME_END)
    if not args.no_plot:
        plot = [sys.executable, str(Path(__file__).with_name("plot_results.py")), "-f", str(args.results)]
        subprocess.run([*plot, "-o", str(args.results), "--max-component-plots", "0"], check=True)
    print(table(records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
