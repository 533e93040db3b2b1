"""
The summary at the top of docs/results.md and the README's "Results at a glance", from the committed run files alone:
per task, SAC and HMP's presets at their current zoo settings (two gradient steps per env step, 20 action samples),
finished 100k-step runs only, every seed; the mean final return, each seed's, and the env steps at which each seed's
evaluation first reached 0.9 x SAC's mean final return on the task.

Usage: python scripts/results_summary.py [--results docs/results docs/results/robustness] [--doc docs/results.md]
    [--readme README.md] [--check]

``--check`` changes nothing and exits 1 when either file differs from what the committed runs give.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import results_table

from sb3_hmp.zoo.results import RunRecord, find_runs

LEARNERS = {"sac": "SAC", "hmp_mpo": "MPO", "hmp_nc2": "NC2", "hmp_nkcd": "NKCD", "hmp_n0.3": "ANYmal preset (N0.3)"}
# The ANYmal preset is the zoo entry of anymal-walk only.
PRESET_TASKS = {"hmp_n0.3": ("sb3_hmp/anymal-walk-v0",)}
TASKS = ("sb3_hmp/dmc-cartpole-swingup-v0", "sb3_hmp/dmc-finger-spin-v0", "sb3_hmp/anymal-walk-v0")
STEPS = 100_000
FRACTION_OF_SAC = 0.9
SUMMARY_MARKER, GLANCE_MARKER = "summary-table", "results-at-a-glance"


def current_runs(folders: list[Path]) -> list[RunRecord]:
    """:return: Finished runs at the current settings, each once (a run copied into two folders counts once)."""
    runs, seen = [], set()
    for record in find_runs(folders):
        at_current_settings = record.algo == "sac" or (record.updates_per_env_step == 2.0 and record.action_samples == 20)
        identity = results_table.run_identity(record.path)
        if record.algo in LEARNERS and at_current_settings and int(record.timesteps[-1]) == STEPS and identity not in seen:
            seen.add(identity)
            runs.append(record)
    return sorted(runs, key=lambda record: (record.env_id, record.algo, record.seed))


def _rows(runs: list[RunRecord]) -> list[tuple[str, str, list[RunRecord], float | None]]:
    """:return: (task, learner, its runs, the task's threshold) for every task and learner of the summary."""
    rows = []
    for task in TASKS:
        sac = [run for run in runs if run.env_id == task and run.algo == "sac"]
        threshold = FRACTION_OF_SAC * float(np.mean([run.mean_returns[-1] for run in sac])) if sac else None
        for algo in LEARNERS:
            if task in PRESET_TASKS.get(algo, (task,)):
                rows.append((task, algo, [run for run in runs if run.env_id == task and run.algo == algo], threshold))
    return rows


def _steps_to(run: RunRecord, threshold: float) -> str:
    reached = np.flatnonzero(run.mean_returns >= threshold)
    return f"{int(run.timesteps[reached[0]]) // 1000}k" if reached.size else "not reached"


def summary_table(runs: list[RunRecord]) -> str:
    """:return: The markdown table: one row per task and learner."""
    lines = [
        f"| task | learner | seeds | final return at {STEPS // 1000}k (each seed) | env steps to 0.9 x SAC (each seed) |",
        "|---|---|---|---:|---:|",
    ]
    for task, algo, task_runs, threshold in _rows(runs):
        name = task.removeprefix("sb3_hmp/").removeprefix("dmc-").removesuffix("-v0")
        if not task_runs:
            lines.append(f"| {name} | {LEARNERS[algo]} | none yet | | |")
            continue
        finals = [float(run.mean_returns[-1]) for run in task_runs]
        each = ", ".join(f"{final:.1f}" for final in finals)
        steps = "" if threshold is None else ", ".join(_steps_to(run, threshold) for run in task_runs)
        seeds = ", ".join(str(run.seed) for run in task_runs)
        lines.append(f"| {name} | {LEARNERS[algo]} | {seeds} | {np.mean(finals):.1f} ({each}) | {steps} |")
    return "\n".join(lines) + "\n"


def glance(runs: list[RunRecord]) -> str:
    """:return: The README's lines: one per task, the mean final return of each learner and its number of seeds."""
    lines = []
    for task in TASKS:
        parts = []
        for row_task, algo, task_runs, _ in _rows(runs):
            if row_task == task and task_runs:
                mean = np.mean([run.mean_returns[-1] for run in task_runs])
                parts.append(f"{LEARNERS[algo]} {mean:.0f} ({len(task_runs)} seed{'s' * (len(task_runs) > 1)})")
        name = task.removeprefix("sb3_hmp/").removeprefix("dmc-").removesuffix("-v0")
        lines.append(f"- **{name}**, mean final return at {STEPS // 1000}k env steps: " + ", ".join(parts) + ".")
    lines.append(
        "- Every seed, the env steps to 0.9 x SAC, the manipulation study and the robustness grid: "
        "[docs/results.md](docs/results.md)."
    )
    return "\n".join(lines) + "\n"


def _replaced(path: Path, marker: str, text: str) -> str:
    return results_table.replaced_between_markers(path, text, f"<!-- {marker} -->", f"<!-- /{marker} -->")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, nargs="+", default=[Path("docs/results"), Path("docs/results/robustness")])
    parser.add_argument("--doc", type=Path, default=Path("docs/results.md"))
    parser.add_argument("--readme", type=Path, default=Path("README.md"))
    parser.add_argument("--check", action="store_true", help="exit 1 if either file is not what the runs give")
    args = parser.parse_args(argv)
    runs = current_runs(args.results)
    if not runs:
        parser.error(f"no finished runs at the current settings under {[str(folder) for folder in args.results]}.")
    expected = {args.doc: _replaced(args.doc, SUMMARY_MARKER, summary_table(runs))}
    expected[args.readme] = _replaced(args.readme, GLANCE_MARKER, glance(runs))
    stale = [str(path) for path, text in expected.items() if path.read_text() != text]
    if args.check:
        if stale:
            print(f"results_summary: {', '.join(stale)} differ from the committed runs; run `make results-table`.")
        return 1 if stale else 0
    for path, text in expected.items():
        path.write_text(text)
    print(summary_table(runs) + "\n" + glance(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
