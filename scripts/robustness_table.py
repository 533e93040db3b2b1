"""
Issue 24's robustness tables: does a mixture keep the strength of its best member when another member fails?

For each task of ``make benchmark-robustness``'s grid, one row per run: final and best evaluation return, the area
under the curve (the mean of the evaluations), for ANYmal the episode length and forward speed of the final
deterministic policy (falling is a failure even at a return near zero), and for the mixtures the selector's
activation per component at 10k, 50k and 100k env steps, read from the run's own training log (with each
component's share of the E-step's weight beside it, for runs that log ``train/estep_share``). Below each table,
every mixture beside its members: the ratio to the best member's final return, the members that fail (final return
below 0.5 x the best member's; on ANYmal also falling before the episode ends or walking slower than 0.3 m/s), and
whether the mixture ends above the midpoint between each failing member and the best one. While a member still runs,
the best member's final is at least the best finished member's, so the 0.9 target is reported as already missed where
that bound decides it; it is never reported met early. On ANYmal, every finished HMP run is also checked against
issue 24's bar for the preset to recommend there: every deterministic episode lasts 1000 steps at more than 0.5 m/s,
and the final return is at least SAC's of the same seed.

With ``-f``, the small files of every run under the log folder (evaluations, monitor, configuration, training time)
are copied to ``--results``, with ``selector_activation.json`` from the run's stdout logs and, for a finished ANYmal
run, ``final_policy.json`` (``--final-episodes`` deterministic episodes of the final model on evaluation seed 123).
Without it, the tables are redrawn from ``--results`` alone. They go between the ``<!-- robustness-table -->``
markers of ``--doc``.

``--earlier docs/results`` adds the runs made before the grid that are cells of it: one of the grid's learners (or
SAC) on a task the grid has run, evaluated with the grid's protocol up to its budget, at the cadence its zoo entry
gives today (gradient steps per env step and action samples). Their selector activations come from their
``training_log.csv``. Every row names the folder of its files.

``--plot`` draws the learning curves of every row, earlier cells included, with scripts/plot_results.py's panels: one
per task, one curve per learner over its finished seeds, and one per unfinished run, which ends where it stopped.

Usage: python scripts/robustness_table.py [-f logs/robustness] [--results docs/results/robustness]
    [--earlier docs/results] [--doc docs/results.md] [--final-episodes 5] [--plot learning_curves.png]
"""

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
import plot_results
import results_table
import training_log

from sb3_hmp.zoo.hyperparams_file import find_entry, load_hyperparams_file
from sb3_hmp.zoo.results import RunRecord, find_runs

BEGIN, END = "<!-- robustness-table -->", "<!-- /robustness-table -->"
# Each mixture of the grid and its members. Figure 7's sigma 0.3 and 1.0 learners are the same as hmp_n0.3 and
# hmp_mpo (zoo_configs/hmp_variants.yml), whose runs stand for them.
MIXTURES = {"hmp_nc2": ["hmp_n0.3", "hmp_c2"], "hmp_std_mix": ["hmp_n0.3", "hmp_mpo", "hmp_std3.0"]}
ALIASES = {"hmp_n0.3": "hmp_n0.3 (= hmp_std0.3)", "hmp_mpo": "hmp_mpo (= hmp_std1.0)"}
ACTIVATION_STEPS = (10_000, 50_000, 100_000)
SELECTOR_FILE = "selector_activation.json"
SELECTOR_LOG_PREFIX = "train/selector_activation/"  # HMP's logged key per component
ESTEP_SHARE_LOG_PREFIX = "train/estep_share/"  # each component's share of the E-step's weight (logged since 2026-12-21)
FINAL_POLICY_FILE = "final_policy.json"
FAILING_FRACTION = 0.5
MIN_FORWARD_SPEED = 0.3  # m/s: slower than this on ANYmal is a failing member
WALKING_SPEED = 0.5  # m/s: issue 24's bar for an HMP run that walks on ANYmal
FULL_EPISODE = 1000
EVALUATION_SEED = 123
TRAINING_LOG_FILE = "training_log.csv"  # an earlier run's training log, as scripts/results_table.py keeps it
CONFIG_FOLDER = Path(__file__).resolve().parents[1] / "zoo_configs"


def is_anymal(env_id: str) -> bool:
    return env_id.startswith("sb3_hmp/anymal")


def stdout_logs(log_folder: Path, record: RunRecord) -> list[Path]:
    """
    :return: The run's first output (the ``NNN_...log`` of ``run_benchmark.py`` whose rl-zoo "Log path" line names the
        run folder) and its resumes' (``resume_<algo>_<run folder>_<time>.log``), in order.
    """
    run = f"{record.algo}/{record.path.name}"
    label = f"{record.algo}_{record.env_id.replace('/', '-')}_{record.seed}"
    first = [
        path
        for path in sorted((log_folder / "stdout").glob(f"[0-9][0-9][0-9]_{label}*.log"))
        if any(
            line.startswith("Log path:") and line.rstrip().endswith(run)
            for line in path.read_text(errors="replace").splitlines()
        )
    ]
    resumes = sorted(
        (log_folder / "stdout").glob(f"resume_{record.algo}_{record.path.name}_*.log"),
        key=lambda path: int(path.stem.rsplit("_", 1)[1]),
    )
    return first[-1:] + resumes if first else []


def activations_by_step(logged: list[tuple[int, dict[str, float]]], last_step: int) -> dict[str, dict]:
    """
    :param logged: ``(env steps, {component: activation})`` of each logged training table, in order.
    :param last_step: The env steps of the run's last evaluation: steps beyond it are not reported.
    :return: ``{step: {"logged_at": steps, "activation": {component: value}}}`` for each of ``ACTIVATION_STEPS`` up to
        ``last_step``: the last activation logged at or before that step (SB3 logs every few episodes, so a few
        thousand steps before it).
    """
    picked: dict[str, dict] = {}
    for step in ACTIVATION_STEPS:
        before = [(logged_at, activation) for logged_at, activation in logged if logged_at <= step]
        if step <= last_step and before:
            logged_at, activation = before[-1]
            picked[str(step)] = {"logged_at": int(logged_at), "activation": activation}
    return picked


def selector_activations(logs: list[Path], last_step: int) -> dict[str, dict]:
    """
    :param logs: The run's outputs (``stdout_logs``).
    :param last_step: The env steps of the run's last evaluation.
    :return: ``activations_by_step`` of the ``train/selector_activation`` tables the outputs print. Where the same
        table also has ``train/estep_share``, its entry holds those shares as ``estep_share``.
    """
    if not logs:
        return {}
    tables = training_log.join_resumed([path.read_text(errors="replace") for path in logs])

    def logged(prefix: str) -> list[tuple[int, dict[str, float]]]:
        per_table = [{key[len(prefix) :]: value for key, value in table.items() if key.startswith(prefix)} for table in tables]
        return [(table["time/total_timesteps"], values) for table, values in zip(tables, per_table, strict=True) if values]

    picked = activations_by_step(logged(SELECTOR_LOG_PREFIX), last_step)
    for step, shares in activations_by_step(logged(ESTEP_SHARE_LOG_PREFIX), last_step).items():
        if step in picked and shares["logged_at"] == picked[step]["logged_at"]:
            picked[step]["estep_share"] = shares["activation"]
    return picked


def training_log_activations(path: Path, last_step: int) -> dict[str, dict]:
    """
    :param path: A run's ``training_log.csv`` (one row per SB3 log dump, a column per logged key).
    :param last_step: The env steps of the run's last evaluation.
    :return: ``activations_by_step`` of the file's ``train/selector_activation/...`` columns.
    """
    if not path.is_file():
        return {}
    log = pd.read_csv(path)
    prefix = SELECTOR_LOG_PREFIX
    columns = [column for column in log.columns if column.startswith(prefix)]
    if not columns:
        return {}
    logged = [
        (int(row["time/total_timesteps"]), {column[len(prefix) :]: float(row[column]) for column in columns})
        for _, row in log.dropna(subset=columns).iterrows()
    ]
    return activations_by_step(logged, last_step)


def grid_cadence(algo: str, env_id: str) -> tuple[float, int | None]:
    """:return: Gradient steps per env step and action samples that the zoo entry of ``algo`` gives ``env_id`` today."""
    zoo_file = "sac.yml" if algo == "sac" else "hmp.yml"
    try:
        entry = find_entry(load_hyperparams_file(CONFIG_FOLDER / zoo_file), env_id, f"zoo_configs/{zoo_file}")
    except ValueError:  # no entry (nor default): rl-zoo would not run it, so no earlier run can match
        return float("nan"), None
    reference = RunRecord(algo, env_id, 0, Path("."), np.array([]), np.array([]), float("nan"), dict(entry))
    return reference.updates_per_env_step, reference.action_samples


def is_grid_cell(record: RunRecord, tasks: set[str], target_steps: int, eval_freq: int, eval_episodes: int) -> bool:
    """
    :return: Whether an earlier run is one of the grid's cells: a grid learner (or SAC) on one of ``tasks``, evaluated
        every ``eval_freq`` steps with ``eval_episodes`` episodes up to ``target_steps`` and no further, at today's
        zoo cadence.
    """
    learners = set(MIXTURES) | {member for members in MIXTURES.values() for member in members} | {"sac"}
    if record.algo not in learners or record.env_id not in tasks:
        return False
    with np.load(record.path / "evaluations.npz") as data:
        timesteps, n_episodes = data["timesteps"], data["results"].shape[1]
    expected = eval_freq * np.arange(1, target_steps // eval_freq + 1)
    if n_episodes != eval_episodes or not np.array_equal(timesteps, expected):
        return False
    return (record.updates_per_env_step, record.action_samples) == grid_cadence(record.algo, record.env_id)


def evaluate_final_policy(record: RunRecord, n_episodes: int) -> dict | None:
    """
    :return: Episode returns, lengths and mean forward speeds (``info["forward_velocity"]``, m/s) of the final model's
        deterministic policy on ANYmal, or None without a final model.
    """
    if not record.model_path.is_file():
        return None
    import gymnasium as gym
    from stable_baselines3 import SAC

    import sb3_hmp.envs  # noqa: F401  (registers the ids)
    from sb3_hmp import HMP

    algorithm = SAC if record.algo == "sac" else HMP
    model = algorithm.load(record.model_path, device="cpu")
    env = gym.make(record.env_id)
    returns, lengths, speeds = [], [], []
    for episode in range(n_episodes):
        observation, _ = env.reset(seed=EVALUATION_SEED + episode)
        total, velocities, done = 0.0, [], False
        while not done:
            action, _ = model.predict(observation, deterministic=True)
            observation, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            velocities.append(float(info["forward_velocity"]))
            done = terminated or truncated
        returns.append(total)
        lengths.append(len(velocities))
        speeds.append(float(np.mean(velocities)))
    env.close()
    return {"episodes": n_episodes, "seed": EVALUATION_SEED, "returns": returns, "lengths": lengths, "forward_speeds": speeds}


def collect(log_folder: Path, results: Path, final_episodes: int) -> None:
    """Copy every run's small files to ``results`` with its selector activations and, on ANYmal, its final policy."""
    records = find_runs([log_folder])
    for record, target in zip(records, results_table.collect(records, results), strict=True):
        activations = selector_activations(stdout_logs(log_folder, record), int(record.timesteps[-1]))
        if activations:
            (target / SELECTOR_FILE).write_text(json.dumps(activations, indent=1) + "\n")
        if is_anymal(record.env_id) and not (target / FINAL_POLICY_FILE).is_file():
            final = evaluate_final_policy(record, final_episodes)
            if final is not None:
                (target / FINAL_POLICY_FILE).write_text(json.dumps(final, indent=1) + "\n")


def read_json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def run_rows(records: list[RunRecord], target_steps: int, files_root: Path) -> list[dict]:
    """:return: One dict per run with what the tables show (``files_root``: what the folders are named relative to)."""
    rows = []
    for record in records:
        final = read_json(record.path / FINAL_POLICY_FILE)
        activations = read_json(record.path / SELECTOR_FILE) or training_log_activations(
            record.path / TRAINING_LOG_FILE, int(record.timesteps[-1])
        )
        rows.append(
            {
                "record": record,
                # A finished run has its final model, whose training time a copied run keeps (NaN while running).
                "finished": int(record.timesteps[-1]) >= target_steps and bool(np.isfinite(record.wall_time_s)),
                "final": float(record.mean_returns[-1]),
                "best": float(record.mean_returns.max()),
                "auc": float(record.mean_returns.mean()),
                "evaluation_length": float(np.load(record.path / "evaluations.npz")["ep_lengths"][-1].mean()),
                "final_policy": final,
                "activations": activations,
                "files": os.path.relpath(record.path, files_root),
            }
        )
    return rows


def fails(row: dict, best_final: float) -> list[str]:
    """:return: Why a member fails (empty if it does not)."""
    reasons = []
    if row["final"] < FAILING_FRACTION * best_final:
        reasons.append(f"final {row['final']:.0f} < {FAILING_FRACTION} x best {best_final:.0f}")
    final = row["final_policy"]
    if is_anymal(row["record"].env_id) and final is not None:
        if min(final["lengths"]) < FULL_EPISODE:
            reasons.append(f"falls (shortest episode {min(final['lengths'])} steps)")
        if np.mean(final["forward_speeds"]) < MIN_FORWARD_SPEED:
            reasons.append(f"walks at {np.mean(final['forward_speeds']):.2f} m/s < {MIN_FORWARD_SPEED}")
    return reasons


def activation_cell(activations: dict[str, dict], step: int) -> str:
    """
    :return: E.g. ``gaussian 0.80 / categorical 0.20 (at 8000)``, where the log's step is not the column's, and
        ``gaussian 0.80 (E-step 0.75) / ...`` where the run logged the E-step's weight shares.
    """
    entry = activations.get(str(step))
    if not entry:
        return ""
    names = {name: name.split("_", 1)[-1] for name in entry["activation"]}
    if len(set(names.values())) < len(names):  # e.g. three Gaussians of different sigma: keep their indices
        names = {name: name for name in names}
    shares = entry.get("estep_share", {})
    cell = " / ".join(
        f"{names[name]} {value:.2f}" + (f" (E-step {shares[name]:.2f})" if name in shares else "")
        for name, value in entry["activation"].items()
    )
    return cell if entry["logged_at"] == step else f"{cell} (at {entry['logged_at']})"


def task_table(env_id: str, rows: list[dict]) -> str:
    anymal = is_anymal(env_id)
    header = "| learner | seed | steps | final | best | AUC |"
    rule = "|---|---:|---:|---:|---:|---:|"
    if anymal:
        header += " eval. episode length | final policy: episode lengths | forward speed (m/s) |"
        rule += "---:|---|---:|"
    header += " selector at 10k | 50k | 100k | files |"
    rule += "---|---|---|---|"
    lines = [header, rule]
    for row in rows:
        record = row["record"]
        steps = f"{int(record.timesteps[-1])}" + ("" if row["finished"] else " (unfinished)")
        cells = [ALIASES.get(record.algo, record.algo), str(record.seed), steps]
        cells += [f"{row['final']:.1f}", f"{row['best']:.1f}", f"{row['auc']:.1f}"]
        if anymal:
            final = row["final_policy"]
            cells.append(f"{row['evaluation_length']:.0f}")
            cells.append(" ".join(str(length) for length in final["lengths"]) if final else "")
            cells.append(f"{np.mean(final['forward_speeds']):.2f}" if final else "")
        cells += [activation_cell(row["activations"], step) for step in ACTIVATION_STEPS]
        cells.append(row["files"])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def decided_early(mixture_row: dict, members: dict[str, dict | None]) -> str:
    """
    The best member's final return is at least that of the best finished one, so the 0.9 target can already be missed
    while a member still runs; it cannot yet be met, nor the midpoint be placed.

    :param mixture_row: The finished mixture run.
    :param members: Each member's finished run of the same seed, or None.
    :return: ``"; target >= 0.9 already missed: ..."``, or an empty string where the target is still open.
    """
    finals = {name: member_row["final"] for name, member_row in members.items() if member_row is not None}
    if not finals:
        return ""
    best_name = max(finals, key=finals.__getitem__)
    bound, mixture = finals[best_name], mixture_row["final"]
    if bound <= 0 or mixture >= 0.9 * bound:
        return ""
    return (
        f"; target >= 0.9 already missed: finished member {best_name} ends at {bound:.1f}, so the mixture "
        f"({mixture:.1f}) needs at least {0.9 * bound:.1f}, a gap of {0.9 * bound - mixture:.1f} or more"
    )


def mixture_checks(rows: list[dict]) -> list[str]:
    """
    :param rows: The grid's own runs after the earlier ones: of two finished runs of one learner and seed, the later
        row (the grid's own) is the one checked.
    :return: One line per finished mixture run whose members have finished runs of the same seed.
    """
    finished = {(row["record"].algo, row["record"].seed): row for row in rows if row["finished"]}
    lines = []
    for (algo, seed), row in sorted(finished.items()):
        if algo not in MIXTURES:
            continue
        members = {member: finished.get((member, seed)) for member in MIXTURES[algo]}
        missing = [member for member, member_row in members.items() if member_row is None]
        if missing:
            waiting = f"- {algo}, seed {seed}: members not finished yet ({', '.join(missing)})"
            lines.append(waiting + decided_early(row, members) + ".")
            continue
        finals = {name: member_row["final"] for name, member_row in members.items() if member_row is not None}
        best_name, worst_name = max(finals, key=finals.__getitem__), min(finals, key=finals.__getitem__)
        best, worst, mixture = finals[best_name], finals[worst_name], row["final"]
        ratio = f"{mixture / best:.2f}" if best > 0 else "n/a, the best member's return is not positive"
        guard = "met" if best > 0 and mixture >= 0.9 * best else "missed"
        worst_ratio = f" (ratio {mixture / worst:.2f})" if worst > 0 else ""
        parts = [
            f"- {algo}, seed {seed}: final {mixture:.1f}; best member {best_name} {best:.1f} (ratio {ratio}; "
            f"target >= 0.9: {guard}); worst member {worst_name} {worst:.1f}{worst_ratio}"
        ]
        for name, member_row in members.items():
            reasons = fails(member_row, best) if member_row is not None else []
            if reasons and name != best_name and member_row is not None:
                midpoint = (member_row["final"] + best) / 2
                verdict = "above: met" if mixture > midpoint else "not above: missed"
                parts.append(f"{name} fails ({'; '.join(reasons)}): midpoint {midpoint:.1f}, mixture {verdict}")
        own = fails(row, best)
        if own:
            parts.append(f"the mixture itself: {'; '.join(own)}")
        lines.append("; ".join(parts) + ".")
    return lines


def walking_checks(rows: list[dict]) -> list[str]:
    """
    :param rows: One ANYmal task's runs.
    :return: One line per finished HMP run with a final policy: whether every deterministic episode lasts the full
        1000 steps, at a mean forward speed above ``WALKING_SPEED``, and whether its final return is at least SAC's of
        the same seed (the bar of issue 24 for the preset recommended on ANYmal).
    """
    finished = [row for row in rows if row["finished"]]
    sac = {row["record"].seed: row["final"] for row in finished if row["record"].algo == "sac"}
    lines = []
    for row in finished:
        final, record = row["final_policy"], row["record"]
        if record.algo == "sac" or final is None:
            continue
        shortest, speed = min(final["lengths"]), float(np.mean(final["forward_speeds"]))
        walks = "met" if shortest >= FULL_EPISODE and speed > WALKING_SPEED else "missed"
        parts = [
            f"- {record.algo}, seed {record.seed}: walks {walks} (shortest of {len(final['lengths'])} deterministic "
            f"episodes {shortest} steps, {speed:.2f} m/s; the bar is {FULL_EPISODE} steps and > {WALKING_SPEED} m/s)"
        ]
        if record.seed in sac:
            verdict = "met" if row["final"] >= sac[record.seed] else "missed"
            parts.append(f"final {row['final']:.1f} against SAC's {sac[record.seed]:.1f} of that seed (>=: {verdict})")
        else:
            parts.append("no finished SAC run of that seed to compare with")
        lines.append("; ".join(parts) + ".")
    return lines


def curve_groups(rows: list[dict]) -> dict[str, dict[str, list[RunRecord]]]:
    """
    :return: The runs of the tables by task, then by curve label: the finished runs of a learner share one curve (mean
        and spread over their seeds); an unfinished run gets its own, named after its seed and where it stopped, so that
        it neither cuts the finished seeds' curve short nor is mistaken for a finished run.
    """
    grouped: dict[str, dict[str, list[RunRecord]]] = {}
    for row in rows:
        record = row["record"]
        label = ALIASES.get(record.algo, record.algo)
        if not row["finished"]:
            label = f"{record.algo} seed {record.seed}, unfinished at {int(record.timesteps[-1]) // 1000}k"
        grouped.setdefault(record.env_id, {}).setdefault(label, []).append(record)
    return grouped


def document(rows: list[dict]) -> str:
    sections = []
    for env_id in sorted({row["record"].env_id for row in rows}, key=lambda env_id: (not is_anymal(env_id), env_id)):
        # Sorted by learner and seed; the sort is stable, so an earlier run stays before the grid's own of that seed.
        task_rows = sorted(
            (row for row in rows if row["record"].env_id == env_id), key=lambda row: (row["record"].algo, row["record"].seed)
        )
        checks = mixture_checks(task_rows) + (walking_checks(task_rows) if is_anymal(env_id) else [])
        sections.append(f"{env_id}:\n\n{task_table(env_id, task_rows)}" + ("\n\n" + "\n".join(checks) if checks else ""))
    return "\n\n".join(sections) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-f", "--log-folder", type=Path, help="the grid's rl-zoo log folder (logs/robustness)")
    parser.add_argument("--results", type=Path, default=Path("docs/results/robustness"), help="where the small files go")
    parser.add_argument("--doc", type=Path, default=Path("docs/results.md"))
    parser.add_argument("--final-episodes", type=int, default=5, help="deterministic episodes of a final ANYmal model")
    parser.add_argument("--steps", type=int, default=100_000, help="the grid's budget: a run short of it is unfinished")
    parser.add_argument(
        "--earlier", type=Path, action="append", default=[], help="results folder of earlier runs (repeatable; docs/results)"
    )
    parser.add_argument("--eval-freq", type=int, default=10_000, help="the grid's env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=10, help="the grid's episodes per evaluation")
    parser.add_argument("--plot", type=Path, default=None, help="where to draw the learning curves of every row (a .png)")
    args = parser.parse_args(argv)
    if args.plot is not None and args.plot.suffix != ".png":
        parser.error(f"--plot {args.plot}: give a .png path, e.g. docs/results/robustness/plots/learning_curves.png.")
    if args.final_episodes < 1:
        parser.error(f"--final-episodes must be positive, got {args.final_episodes}.")
    if args.log_folder is not None and not (args.log_folder / "stdout").is_dir():
        parser.error(f"{args.log_folder} is not a run_benchmark.py log folder (no stdout/ inside); use -f logs/robustness.")
    results_table.check_markers(args.doc, BEGIN, END)
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.log_folder is not None:
        collect(args.log_folder, args.results, args.final_episodes)
    records = find_runs([args.results])
    if not records:
        parser.error(f"no runs under {args.results}; pass -f with the grid's log folder.")
    tasks = {record.env_id for record in records}
    own = {record.path.resolve() for record in records}
    earlier = [
        record
        for record in find_runs(args.earlier)
        if record.path.resolve() not in own and is_grid_cell(record, tasks, args.steps, args.eval_freq, args.eval_episodes)
    ]
    rows = run_rows(earlier + records, args.steps, args.doc.parent)
    text = document(rows)
    results_table.write_between_markers(args.doc, text, BEGIN, END)
    if args.plot is not None:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        plot_results.plot_learning_curves(curve_groups(rows), args.plot)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
