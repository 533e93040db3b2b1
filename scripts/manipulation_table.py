"""
The Manipulation table of docs/results.md: Metaworld runs of HMP and SAC, success rate (an episode succeeds when
``info["success"]`` is set at any step, Metaworld's definition) at chosen env steps, the env steps to a success rate,
the final return and the training time, per task, learner and seed; with the success-rate learning curves.

It copies the runs' small files (scripts/results_table.py's ``collect``) from ``-f`` into ``--results``, then writes
the table between the ``<!-- <marker> -->`` markers of ``--doc`` from ``--results`` alone, so that the table is redrawn
from the repository. Without ``-f`` it redraws from ``--results``.

Usage: python scripts/manipulation_table.py [-f logs/benchmark-metaworld] [--results docs/results/manipulation]
    [--doc docs/results.md] [--marker manipulation-table] [--at 10000 50000 100000] [--rate 0.8] [--no-plot]
"""

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import results_table

from sb3_hmp.zoo.results import RunRecord, find_runs


def _at(record: RunRecord, steps: int) -> float | None:
    """:return: The success rate of the evaluation at ``steps``, None if the run has none there."""
    assert record.success_rates is not None
    matches = np.flatnonzero(record.timesteps == steps)
    return float(record.success_rates[matches[0]]) if matches.size else None


def _cell(values: list[float | None], digits: int = 1) -> str:
    """:return: The mean over the seeds that have a value, then every seed's value in seed order."""
    present = [value for value in values if value is not None]
    if not present:
        return "n/a"
    per_seed = ", ".join("n/a" if value is None else f"{value:.{digits}f}" for value in values)
    return f"{np.mean(present):.{digits}f} ({per_seed})" if len(values) > 1 else f"{present[0]:.{digits}f}"


def table(records: list[RunRecord], at_steps: list[int], rate: float) -> str:
    """:return: One markdown row per task and learner, over its seeds."""
    groups: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for record in records:
        if record.success_rates is not None:
            groups[(record.env_id, record.algo)].append(record)
    header = ["task", "learner", "seeds"] + [f"success at {steps // 1000}k" for steps in at_steps]
    header += [f"env steps to {rate}", "final return", "training time (min)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * 3 + "---:|" * (len(header) - 3)]
    for (env_id, algo), runs in sorted(groups.items()):
        runs = sorted(runs, key=lambda run: run.seed)
        steps_to_rate = [run.steps_to_success(rate) for run in runs]
        reached = ", ".join("not reached" if steps is None else f"{steps // 1000}k" for steps in steps_to_rate)
        row = [env_id.removeprefix("sb3_hmp/metaworld-"), algo, ", ".join(str(run.seed) for run in runs)]
        row += [_cell([_at(run, steps) for run in runs], 2) for steps in at_steps]
        row += [reached, _cell([float(run.mean_returns[-1]) for run in runs])]
        row += [_cell([run.wall_time_s / 60 if np.isfinite(run.wall_time_s) else None for run in runs], 0)]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def plot(records: list[RunRecord], path: Path) -> None:
    """Success rate against env steps, one panel per task, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = [record for record in records if record.success_rates is not None]
    tasks = sorted({record.env_id for record in records})
    algos = sorted({record.algo for record in records})
    figure, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.5), squeeze=False)
    for axis, task in zip(axes[0], tasks, strict=True):
        for record in (record for record in records if record.env_id == task):
            color = f"C{algos.index(record.algo)}"
            axis.plot(
                record.timesteps, record.success_rates, color=color, marker="o", label=f"{record.algo} seed {record.seed}"
            )
        axis.set_title(task.removeprefix("sb3_hmp/metaworld-"))
        axis.set_xlabel("env steps")
        axis.set_ylim(-0.05, 1.05)
        axis.legend(fontsize=7)
    axes[0][0].set_ylabel('success rate (info["success"] at any step)')
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-f", "--log-folder", type=Path, action="append", default=None, help="rl-zoo log folders")
    parser.add_argument("--results", type=Path, default=Path("docs/results/manipulation"), help="where the small files go")
    parser.add_argument("--doc", type=Path, default=Path("docs/results.md"))
    parser.add_argument("--marker", default="manipulation-table", help="the name in the document's table markers")
    parser.add_argument("--at", type=int, nargs="+", default=[10_000, 50_000, 100_000], help="env steps of the columns")
    parser.add_argument("--rate", type=float, default=0.8, help="the success rate whose first env step is tabled")
    parser.add_argument("--no-plot", action="store_true", help="skip the learning curves")
    args = parser.parse_args(argv)
    if not 0.0 < args.rate <= 1.0:
        parser.error(f"--rate must be in (0, 1], got {args.rate}.")
    begin, end = f"<!-- {args.marker} -->", f"<!-- /{args.marker} -->"
    results_table.check_markers(args.doc, begin, end)  # before anything is copied
    for folder in args.log_folder or []:
        if not folder.is_dir():
            parser.error(f"-f {folder}: no such folder. Pass the -f folder of the runs, e.g. logs/benchmark-metaworld.")
        results_table.collect(find_runs([folder]), args.results)
    records = [record for record in find_runs([args.results]) if record.success_rates is not None]
    if not records:
        parser.error(f"no runs with success rates under {args.results}; run `make benchmark-metaworld` first.")
    text = table(records, args.at, args.rate)
    results_table.write_between_markers(args.doc, text, begin, end)
    if not args.no_plot:
        plot(records, args.results / "success_rates.png")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
