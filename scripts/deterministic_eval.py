"""
Deterministic against stochastic returns of finished zoo runs' final models, under the deterministic rule of the
``sb3_hmp`` that Python imports: run it once as it is and once with ``PYTHONPATH`` pointing at a checkout of another
rule, and the two CSV files compare the rules on the same models and the same episodes.

Usage: python scripts/deterministic_eval.py logs/detstoch [more log folders] --rule point-action [--episodes 10]
    [--seed 1000] [--out docs/results/deterministic_eval/point-action.csv]
       python scripts/deterministic_eval.py --compare former.csv point-action.csv

``--compare`` prints the markdown table of docs/results.md, "Deterministic evaluation": one row per model, each rule's
deterministic mean and the stochastic mean (the same under both rules: the rule changes only the deterministic action).

Episode ``i`` of every model, in both modes and under both rules, starts from ``reset(seed=--seed + i)``; the stochastic
mode samples from torch's RNG seeded with ``--seed``.
"""

import argparse
import csv
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

import sb3_hmp.envs  # registers the ids, and names the package in the output
from sb3_hmp import HMP
from sb3_hmp.zoo.results import find_runs
from sb3_hmp.zoo.variants import variant_of

COLUMNS = ["algo", "env_id", "seed", "steps", "rule", "mode", "mean", "std", "returns"]


def episode_returns(model: HMP, env_id: str, deterministic: bool, n_episodes: int, seed: int) -> np.ndarray:
    """:return: The returns of ``n_episodes`` episodes, episode ``i`` reset with seed ``seed + i``."""
    # A loop of our own: SB3's evaluate_policy resets once, so it cannot seed every episode.
    env = gym.make(env_id)
    th.manual_seed(seed)
    returns = []
    for episode in range(n_episodes):
        observation, _ = env.reset(seed=seed + episode)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(observation, deterministic=deterministic)
            observation, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return np.array(returns)


def is_hmp(algo: str) -> bool:
    """:return: Whether a zoo algorithm name is HMP's (``hmp`` or a variant ``hmp_<name>``)."""
    return algo == "hmp" or variant_of(algo) is not None


def comparison_table(files: list[Path]) -> str:
    """:return: One markdown row per model of the first file: every file's deterministic mean, then the stochastic one."""
    tables = [list(csv.DictReader(path.open())) for path in files]
    rules = [table[0]["rule"] for table in tables]
    header = ["task", "learner", "seed", "env steps"] + [f"deterministic, {rule}" for rule in rules] + ["stochastic"]
    lines = ["| " + " | ".join(header) + " |", "|---|---|---:|---:|" + "---:|" * (len(rules) + 1)]
    for row in (row for row in tables[0] if row["mode"] == "deterministic"):
        key = (row["algo"], row["env_id"], row["seed"], row["steps"])

        def cell(table: list[dict], mode: str, key: tuple = key) -> str:
            match = [r for r in table if (r["algo"], r["env_id"], r["seed"], r["steps"]) == key and r["mode"] == mode]
            return f"{match[0]['mean']} ± {match[0]['std']}" if match else "n/a"

        task = row["env_id"].removeprefix("sb3_hmp/").removeprefix("dmc-").removesuffix("-v0")
        cells = [cell(table, "deterministic") for table in tables] + [cell(tables[-1], "stochastic")]
        lines.append("| " + " | ".join([task, row["algo"], row["seed"], row["steps"], *cells]) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv and argv[0] == "--compare":
        print(comparison_table([Path(path) for path in argv[1:]]), end="")
        return 0
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log_folders", nargs="+", type=Path)
    parser.add_argument("--rule", required=True, help="a name for the deterministic rule being measured")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--out", type=Path, required=True, help="CSV file to write")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be a positive integer, got {args.episodes}.")
    runs = [run for run in find_runs(args.log_folders) if is_hmp(run.algo) and run.model_path.is_file()]
    if not runs:
        folders = [str(folder) for folder in args.log_folders]
        parser.error(f"no finished HMP run (final model beside evaluations.npz) under {folders}.")
    th.set_num_threads(1)
    print(f"sb3_hmp from {Path(sb3_hmp.__file__).parent}, rule {args.rule!r}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(COLUMNS)
        for run in runs:
            model = HMP.load(run.model_path, device="cpu")
            for mode, deterministic in (("deterministic", True), ("stochastic", False)):
                returns = episode_returns(model, run.env_id, deterministic, args.episodes, args.seed)
                row = [run.algo, run.env_id, run.seed, model.num_timesteps, args.rule, mode]
                writer.writerow([*row, f"{returns.mean():.1f}", f"{returns.std():.1f}", " ".join(f"{r:.1f}" for r in returns)])
                print(f"{run.algo} {run.env_id} seed {run.seed} at {model.num_timesteps}: {mode} {returns.mean():.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
