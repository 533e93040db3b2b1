"""
The side-by-side results table of docs/results.md: copies the small files of finished rl-zoo runs (evaluations,
arguments, configuration and the training time; not the models) into a results folder, so that the table and the
curves can be redrawn from the repository, then writes the table, with the published anchors beside each task, between
the ``<!-- results-table -->`` markers of the document, and draws the learning curves with scripts/plot_results.py.

Usage: python scripts/results_table.py [-f logs/results-dmc] [--results docs/results] [--doc docs/results.md]
"""

import argparse
import json
import shutil
import subprocess
import sys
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


def table(records: list[RunRecord]) -> str:
    """:return: One markdown row per run, grouped by task, with the anchors of its task."""
    lines = [
        "| task | learner | gradient steps per env step | seed | steps | final return | best return | wall-clock (min) "
        "| SAC anchor | MPO anchor |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for record in sorted(records, key=lambda r: (r.env_id, r.algo, r.updates_per_env_step, r.seed)):
        anchors = PUBLISHED_AT_100K.get(record.env_id, {})
        task = record.env_id.removeprefix("sb3_hmp/dmc-").removesuffix("-v0")
        minutes = f"{record.wall_time_s / 60:.0f}" if np.isfinite(record.wall_time_s) else "unfinished"
        lines.append(
            f"| {task} | {record.algo} | {record.updates_per_env_step:g} | {record.seed} | {int(record.timesteps[-1])} "
            f"| {record.mean_returns[-1]:.0f} | {record.mean_returns.max():.0f} | {minutes} "
            f"| {anchors.get('SAC', '')} | {anchors.get('MPO', '')} |"
        )
    return "\n".join(lines) + "\n"


def check_markers(document: Path) -> str:
    """:return: The document's text, once it is known to hold the table markers."""
    content = document.read_text() if document.is_file() else ""
    if BEGIN not in content or END not in content:
        raise SystemExit(f"results_table: {document} has no {BEGIN} ... {END} markers; add them where the table goes.")
    return content


def write_between_markers(document: Path, text: str) -> None:
    """Replace what lies between the table markers of ``document`` with ``text``."""
    content = check_markers(document)
    head, rest = content.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    document.write_text(f"{head}{BEGIN}\n{text}{END}{tail}")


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
    if not args.no_plot:
        plot = [sys.executable, str(Path(__file__).with_name("plot_results.py")), "-f", str(args.results)]
        subprocess.run([*plot, "-o", str(args.results), "--max-component-plots", "0"], check=True)
    print(table(records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
