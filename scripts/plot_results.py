"""
Paper-style plots and tables from rl-zoo log folders (``<folder>/<algo>/<env>_<id>/evaluations.npz``):

- ``learning_curves.png``: mean evaluation return +- std across seeds, one panel per task, one line per algorithm;
- ``aggregate_iqm.png``: IQM of normalized final scores across tasks and seeds, with stratified-bootstrap 95% CIs
  (rliable);
- ``components_<algo>_<env>.png``: for each HMP run shown (best seed per algorithm and task), the component whose
  point action acts at each step of one deterministic episode, beside the action (the paper's Figure 2);
- ``tsne_<algo>_<env>.png``: a t-SNE of the states of that episode, coloured by the acting component;
- ``results.md``: final return mean +- std per algorithm and task, and the aggregate IQM with its CI.

Usage: python scripts/plot_results.py -f logs/fig3 [-f logs/other] [-o logs/fig3/plots] [--max-component-plots 4]
"""

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch as th

from sb3_hmp.zoo.component_rollout import ComponentRollout, roll_out_components
from sb3_hmp.zoo.normalization import normalize_scores, reference_score
from sb3_hmp.zoo.results import RunRecord, find_runs, markdown_table
from sb3_hmp.zoo.variants import variant_of

DPI = 120


def parse_arguments(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-f", "--log-folder", type=Path, action="append", required=True, help="rl-zoo log folder (repeatable)")
    parser.add_argument("-o", "--output", type=Path, default=None, help="output folder (default: <first folder>/plots)")
    parser.add_argument("--algos", nargs="+", default=None, help="only these algorithms (default: all found)")
    parser.add_argument("--max-component-plots", type=int, default=4, help="HMP runs to roll out for the component plots")
    parser.add_argument("--episode-steps", type=int, default=1000, help="steps of the rolled-out episode")
    parser.add_argument("--bootstrap-reps", type=int, default=2000, help="bootstrap resamples of the IQM CIs")
    args = parser.parse_args(argv)
    for folder in args.log_folder:
        if not folder.is_dir():
            parser.error(f"-f {folder}: no such folder. Pass the -f folder of the training runs, e.g. logs/fig3.")
    for name in ("max_component_plots", "episode_steps", "bootstrap_reps"):
        if getattr(args, name) < (0 if name == "max_component_plots" else 1):
            parser.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}.")
    if args.output is None:
        args.output = args.log_folder[0] / "plots"
    return args


def group_runs(records: list[RunRecord]) -> dict[str, dict[str, list[RunRecord]]]:
    """
    :return: Runs by task, then by algorithm; an algorithm that ran at more than one cadence gets one group per
        cadence, ``<algo> x<gradient steps per env step>`` (and ``N<action samples>`` where those differ), so that runs
        of different settings are not averaged. The
        suffix is given on every task once the algorithm ran at two cadences on any, so that each label names the same
        setting on every task and the aggregate over tasks can take it.
    """
    cadences: dict[str, set[float]] = defaultdict(set)
    sample_counts: dict[str, set[int | None]] = defaultdict(set)
    for record in records:
        cadences[record.algo].add(record.updates_per_env_step)
        sample_counts[record.algo].add(record.action_samples)
    grouped: dict[str, dict[str, list[RunRecord]]] = defaultdict(lambda: defaultdict(list))
    for record in records:
        label = record.algo
        if len(cadences[record.algo]) > 1:
            label += f" x{record.updates_per_env_step:g}"
        if len(sample_counts[record.algo]) > 1:  # HMP's action samples, the other setting of a step's cost
            label += f" N{record.action_samples}"
        grouped[record.env_id][label].append(record)
    return grouped


def aligned_curves(runs: list[RunRecord]) -> tuple[np.ndarray, np.ndarray]:
    """:return: The shared evaluation steps (the shortest run's) and the returns [n_runs, n_evaluations]."""
    length = min(len(run.timesteps) for run in runs)
    return runs[0].timesteps[:length], np.stack([run.mean_returns[:length] for run in runs])


def curve_colors(grouped: dict[str, dict[str, list[RunRecord]]]) -> dict[str, str]:
    """:return: One colour per label over all tasks, so that a learner has the same colour in every panel."""
    labels = sorted({algo for by_algo in grouped.values() for algo in by_algo})
    palette = plt.get_cmap("tab10" if len(labels) <= 10 else "tab20")
    return {label: matplotlib.colors.to_hex(palette(index % palette.N)) for index, label in enumerate(labels)}


def plot_learning_curves(grouped: dict[str, dict[str, list[RunRecord]]], path: Path) -> None:
    tasks = sorted(grouped)
    columns = min(3, len(tasks))
    rows = int(np.ceil(len(tasks) / columns))
    figure, axes = plt.subplots(rows, columns, figsize=(5 * columns, 3.6 * rows), squeeze=False)
    colors = curve_colors(grouped)
    for axis, task in zip(axes.flat, tasks, strict=False):
        for algo, runs in sorted(grouped[task].items()):
            steps, returns = aligned_curves(runs)
            mean, std = returns.mean(axis=0), returns.std(axis=0)
            marker = "o" if len(steps) < 3 else None
            axis.plot(steps, mean, marker=marker, color=colors[algo], label=f"{algo} ({len(runs)})")
            axis.fill_between(steps, mean - std, mean + std, color=colors[algo], alpha=0.25)
        axis.set_title(task.removeprefix("sb3_hmp/"))
        axis.set_xlabel("env steps")
        axis.set_ylabel("evaluation return")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    for axis in list(axes.flat)[len(tasks) :]:
        axis.axis("off")
    figure.suptitle("Evaluation return, mean +- std across seeds (seeds in brackets)", fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    plt.close(figure)


def normalized_final_scores(grouped: dict[str, dict[str, list[RunRecord]]]) -> tuple[dict[str, np.ndarray], list[str]]:
    """
    :return: Normalized final scores [n_seeds, n_tasks] per algorithm that ran every task, with as many seeds as the
        one with the fewest has; and the tasks. An algorithm (or cadence) run on only some tasks is left out rather than
        the tasks, so that a run added on one task does not shrink the aggregate of the others.
    """
    tasks = sorted(grouped)
    algos = sorted({algo for by_algo in grouped.values() for algo in by_algo if all(algo in grouped[task] for task in tasks)})
    if not algos:
        return {}, []
    n_seeds = min(len(grouped[task][algo]) for task in tasks for algo in algos)
    scores = {algo: np.zeros((n_seeds, len(tasks))) for algo in algos}
    for column, task in enumerate(tasks):
        every_return = np.array([run.mean_returns[-1] for runs in grouped[task].values() for run in runs])
        for algo in algos:
            finals = np.array([run.mean_returns[-1] for run in grouped[task][algo][:n_seeds]])
            scores[algo][:, column] = normalize_scores(task, finals, every_return)
    return scores, tasks


def interquartile_mean_estimates(
    scores: dict[str, np.ndarray], reps: int
) -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """:return: IQM point estimates and 95% stratified-bootstrap CIs per algorithm (rliable)."""
    from rliable import library as rly
    from rliable import metrics

    points, intervals = rly.get_interval_estimates(scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps)
    return (
        {algo: float(points[algo][0]) for algo in scores},
        {algo: (float(intervals[algo][0, 0]), float(intervals[algo][1, 0])) for algo in scores},
    )


def plot_aggregate(points: dict[str, float], intervals: dict[str, tuple[float, float]], tasks: list[str], path: Path) -> None:
    algos = sorted(points, key=points.get)  # type: ignore[arg-type]
    figure, axis = plt.subplots(figsize=(6, 0.5 * len(algos) + 1.8))
    centers = np.array([points[algo] for algo in algos])
    lows = centers - np.array([intervals[algo][0] for algo in algos])
    highs = np.array([intervals[algo][1] for algo in algos]) - centers
    axis.barh(range(len(algos)), centers, xerr=[lows, highs], color=plt.cm.tab10(np.arange(len(algos)) % 10), capsize=4)
    axis.set_yticks(range(len(algos)), algos)
    axis.set_xlabel("IQM of normalized final score (95% bootstrap CI)")
    axis.set_title(f"Aggregate over {len(tasks)} task(s)", fontsize=10)
    axis.grid(axis="x", alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    plt.close(figure)


def plot_component_activation(rollout: ComponentRollout, title: str, path: Path) -> None:
    steps = np.arange(len(rollout.selected))
    figure, (action_axis, component_axis) = plt.subplots(
        2, 1, figsize=(9, 5), sharex=True, gridspec_kw={"height_ratios": [2, 1]}
    )
    for dimension in range(rollout.actions.shape[1]):
        action_axis.plot(steps, rollout.actions[:, dimension], linewidth=0.8, label=f"a[{dimension}]")
    action_axis.set_ylabel("action")
    action_axis.legend(fontsize=7, ncol=min(6, rollout.actions.shape[1]), loc="upper right")
    action_axis.set_title(f"{title}: return {rollout.rewards.sum():.1f} over {len(steps)} steps")
    colours = plt.cm.tab10(np.arange(len(rollout.component_names)) % 10)
    component_axis.scatter(steps, rollout.selected, c=colours[rollout.selected], s=6)
    component_axis.set_yticks(range(len(rollout.component_names)), rollout.component_names, fontsize=7)
    component_axis.set_ylim(-0.5, len(rollout.component_names) - 0.5)
    component_axis.set_ylabel("acting")
    component_axis.set_xlabel("step")
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    plt.close(figure)


def plot_state_embedding(rollout: ComponentRollout, title: str, path: Path, seed: int = 0) -> None:
    from sklearn.manifold import TSNE

    states = rollout.observations
    # t-SNE needs more points than its perplexity; a very short episode gets a small one.
    perplexity = float(min(30.0, max(1.0, (len(states) - 1) / 3)))
    embedding = TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(states)
    figure, axis = plt.subplots(figsize=(6, 5))
    colours = plt.cm.tab10(np.arange(len(rollout.component_names)) % 10)
    for index, name in enumerate(rollout.component_names):
        chosen = rollout.selected == index
        if chosen.any():
            axis.scatter(
                embedding[chosen, 0], embedding[chosen, 1], s=8, color=colours[index], label=f"{name} ({chosen.sum()})"
            )
    axis.set_title(f"t-SNE of visited states, {title}", fontsize=10)
    axis.set_xticks([])
    axis.set_yticks([])
    axis.legend(fontsize=7, title="acting component")
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    plt.close(figure)


def is_hmp(algo: str) -> bool:
    return algo == "hmp" or variant_of(algo) is not None


def component_plot_runs(grouped: dict[str, dict[str, list[RunRecord]]], limit: int) -> list[RunRecord]:
    """:return: The best-seed run of each HMP algorithm and task (by final return), at most ``limit``."""
    best = [
        max(runs, key=lambda run: run.mean_returns[-1])
        for task in sorted(grouped)
        for _, runs in sorted(grouped[task].items())
        if is_hmp(runs[0].algo)  # the key may carry a cadence suffix
    ]
    return [run for run in best if run.model_path.is_file()][:limit]


def results_markdown(
    grouped: dict[str, dict[str, list[RunRecord]]],
    points: dict[str, float],
    intervals: dict[str, tuple[float, float]],
    tasks: list[str],
) -> str:
    import pandas as pd

    rows = []
    for task in sorted(grouped):
        for algo, runs in sorted(grouped[task].items()):
            finals = np.array([run.mean_returns[-1] for run in runs])
            rows.append(
                {
                    "task": task,
                    "algo": algo,
                    "seeds": len(runs),
                    "steps": int(min(run.timesteps[-1] for run in runs)),
                    "final return (mean +- std)": f"{finals.mean():.1f} +- {finals.std():.1f}",
                    "wall time per run (s)": float(np.nanmean([run.wall_time_s for run in runs])),
                }
            )
    text = "## Final evaluation return\n\n" + markdown_table(pd.DataFrame(rows), "{:.0f}")
    if points:
        references = {task: reference_score(task) for task in tasks}
        normalization = ", ".join(
            f"{task}: {bounds if bounds else 'min-max over the runs shown'}" for task, bounds in references.items()
        )
        aggregate = pd.DataFrame(
            [
                {"algo": algo, "IQM": points[algo], "95% CI low": intervals[algo][0], "95% CI high": intervals[algo][1]}
                for algo in sorted(points, key=points.get, reverse=True)  # type: ignore[arg-type]
            ]
        )
        text += f"\n## Aggregate IQM of normalized final scores\n\nNormalization (low, high): {normalization}.\n\n"
        left_out = sorted({algo for by_algo in grouped.values() for algo in by_algo} - set(points))
        if left_out:
            text += f"Left out, not run on every task: {', '.join(left_out)}.\n\n"
        text += markdown_table(aggregate, "{:.3f}")
    return text


def main(argv: list[str] | None = None) -> int:
    args = parse_arguments(argv)
    th.set_num_threads(1)
    records = find_runs(args.log_folder)
    if args.algos is not None:
        records = [record for record in records if record.algo in args.algos]
    if not records:
        sys.exit(f"plot_results: error: no runs with evaluations.npz under {[str(f) for f in args.log_folder]}.")
    args.output.mkdir(parents=True, exist_ok=True)
    grouped = group_runs(records)
    plot_learning_curves(grouped, args.output / "learning_curves.png")
    written = ["learning_curves.png"]
    scores, tasks = normalized_final_scores(grouped)
    points: dict[str, float] = {}
    intervals: dict[str, tuple[float, float]] = {}
    if scores:
        points, intervals = interquartile_mean_estimates(scores, args.bootstrap_reps)
        plot_aggregate(points, intervals, tasks, args.output / "aggregate_iqm.png")
        written.append("aggregate_iqm.png")
    for run in component_plot_runs(grouped, args.max_component_plots):
        vecnormalize = run.path / run.env_id.replace("/", "-") / "vecnormalize.pkl"
        rollout = roll_out_components(run.model_path, run.env_id, args.episode_steps, run.seed, vecnormalize_path=vecnormalize)
        stem = f"{run.algo}_{run.env_id.removeprefix('sb3_hmp/').replace('/', '-')}"
        title = f"{run.algo} on {run.env_id.removeprefix('sb3_hmp/')}, seed {run.seed}"
        plot_component_activation(rollout, title, args.output / f"components_{stem}.png")
        plot_state_embedding(rollout, title, args.output / f"tsne_{stem}.png")
        written += [f"components_{stem}.png", f"tsne_{stem}.png"]
    (args.output / "results.md").write_text(results_markdown(grouped, points, intervals, tasks))
    written.append("results.md")
    print(f"Wrote to {args.output}/: {', '.join(written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
