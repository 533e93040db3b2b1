"""
HMP (NKCD) versus HOOF on Gymnasium MuJoCo, in the style of Figure 6 of Seyde et al. (CoRL 2021).

Runs HMP, HOOF_A2C, HOOF_TRPO and their baselines A2C and TRPO on the same tasks, seeds and budget, with the settings of
``zoo_configs/{a2c,hoof_a2c,trpo,hoof_trpo}.yml``. Writes ``results.json``, a Figure-6-style ``figure6.png`` (median and
quartiles of training-episode returns over seeds, as HOOF reports them) and ``table.md``, which puts HOOF's reported
numbers (gym -v2, read off the authors' poster) beside ours and times every run and every update.

Example: ``python scripts/hoof_compare.py --tasks HalfCheetah-v5 Hopper-v5 --seeds 0 --steps 200000 --out logs/hoof``
"""

import argparse
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from sb3_contrib import TRPO
from stable_baselines3 import A2C
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from torch import nn

from sb3_hmp.hoof import HOOF_A2C, HOOF_TRPO

TASKS = ["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5"]
ALGORITHMS = ["hmp", "hoof_a2c", "a2c", "hoof_trpo", "trpo"]
CONFIG_DIR = Path(__file__).resolve().parent.parent / "zoo_configs"
EVAL_EPISODES = 5

# Paul, Kurin and Whiteson (NeurIPS 2019), median of 10 seeds of smoothed training returns, read off the poster
# (HOOF_poster.pdf in github.com/supratikp/HOOF) to about +-50; gym -v2 environments, 5M steps. See
# /work/shared/reference/hoof.md, section 2.2. Keys: paper algorithm -> task -> {timesteps: return}.
REPORTED: dict[str, dict[str, dict[int, float]]] = {
    "hoof_a2c": {
        "HalfCheetah-v5": {1_000_000: 750, 2_000_000: 1050, 3_000_000: 1150, 5_000_000: 1550},
        "Hopper-v5": {1_000_000: 340, 2_000_000: 360, 3_000_000: 370, 5_000_000: 350},
        "Ant-v5": {1_000_000: 750, 2_000_000: 880, 3_000_000: 930, 5_000_000: 950},
        "Walker2d-v5": {1_000_000: 330, 2_000_000: 380, 3_000_000: 440, 5_000_000: 470},
    },
    "a2c": {
        "HalfCheetah-v5": {1_000_000: 280, 2_000_000: 800, 3_000_000: 1000, 5_000_000: 1150},
        "Hopper-v5": {1_000_000: 240, 2_000_000: 360, 3_000_000: 380, 5_000_000: 390},
        "Ant-v5": {1_000_000: 650, 2_000_000: 900, 3_000_000: 940, 5_000_000: 980},
        "Walker2d-v5": {1_000_000: 140, 2_000_000: 290, 3_000_000: 350, 5_000_000: 400},
    },
    "hoof_trpo": {
        "HalfCheetah-v5": {1_000_000: 1250, 2_000_000: 2200, 3_000_000: 2700, 4_000_000: 3100, 5_000_000: 3400},
        "Hopper-v5": {1_000_000: 1950, 2_000_000: 2200, 3_000_000: 2400, 4_000_000: 2400, 5_000_000: 2450},
        "Ant-v5": {1_000_000: 250, 2_000_000: 850, 3_000_000: 1300, 4_000_000: 1650, 5_000_000: 1880},
        "Walker2d-v5": {1_000_000: 600, 2_000_000: 1450, 3_000_000: 1850, 4_000_000: 2100, 5_000_000: 2150},
    },
    "trpo": {
        "HalfCheetah-v5": {1_000_000: 200, 2_000_000: 1100, 3_000_000: 1700, 4_000_000: 2050, 5_000_000: 2300},
        "Hopper-v5": {1_000_000: 1700, 2_000_000: 1850, 3_000_000: 1950, 4_000_000: 2050, 5_000_000: 2100},
        "Ant-v5": {1_000_000: -30, 2_000_000: 250, 3_000_000: 1000, 4_000_000: 1450, 5_000_000: 1780},
        "Walker2d-v5": {1_000_000: 450, 2_000_000: 1300, 3_000_000: 1950, 4_000_000: 2300, 5_000_000: 2500},
    },
}
REPORTED_UNCERTAINTY = 50.0
LABELS = {"hmp": "HMP (NKCD)", "hoof_a2c": "HOOF-A2C", "a2c": "A2C", "hoof_trpo": "HOOF-TNPG", "trpo": "TRPO"}
CAVEAT = (
    "HOOF's numbers are the median of 10 seeds of smoothed training-episode returns on gym -v2 (mujoco-py, MuJoCo 2.0), "
    f"read off the authors' poster to about +-{REPORTED_UNCERTAINTY:.0f}; ours run on Gymnasium -v5 (MuJoCo 3), whose "
    "observations, rewards and termination differ (Ant most), with fewer seeds and usually fewer steps. Compare trends, "
    "not values."
)


class EpisodeReturnRecorder(BaseCallback):
    """Keeps (timestep, return) of every finished training episode (Monitor's ``info['episode']``)."""

    def __init__(self) -> None:
        super().__init__()
        self.episodes: list[tuple[int, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                self.episodes.append((self.num_timesteps, float(info["episode"]["r"])))
        return True


def load_zoo_settings(algorithm: str, task: str) -> dict[str, Any]:
    """
    Read ``zoo_configs/<algorithm>.yml`` for ``task`` and turn rl-zoo's strings into Python objects.

    :param algorithm: one of ``hmp, hoof_a2c, a2c, hoof_trpo, trpo``
    :param task: Gymnasium id
    :return: constructor keyword arguments plus ``n_envs`` and ``normalize``
    """
    with open(CONFIG_DIR / f"{algorithm}.yml") as config_file:
        config = yaml.safe_load(config_file)
    if task not in config:
        raise ValueError(f"zoo_configs/{algorithm}.yml has no entry for {task}; add one (keys: {sorted(config)}).")
    settings = dict(config[task])
    settings.pop("n_timesteps")
    namespace = {"dict": dict, "nn": nn, "th": th, "RMSpropTFLike": RMSpropTFLike}
    if "policy_kwargs" in settings:
        settings["policy_kwargs"] = eval(settings["policy_kwargs"], namespace)
    settings["normalize"] = eval(settings["normalize"], namespace) if "normalize" in settings else None
    learning_rate = settings.get("learning_rate")
    if isinstance(learning_rate, str) and learning_rate.startswith("lin_"):
        initial = float(learning_rate[len("lin_") :])
        settings["learning_rate"] = _linear_schedule(initial)
    for key in ("gamma_range", "lambda_range", "target_kl_range"):
        if key in settings:
            settings[key] = tuple(settings[key])
    return settings


def _linear_schedule(initial: float) -> Callable[[float], float]:
    def schedule(progress_remaining: float) -> float:
        return initial * progress_remaining

    return schedule


def import_hmp() -> type[BaseAlgorithm] | None:
    """
    :return: the HMP class, or None (with a message) while ``sb3_hmp.HMP`` is not importable
    """
    try:
        from sb3_hmp import HMP  # type: ignore[attr-defined]
    except ImportError as error:
        print(f"[hoof_compare] skipping HMP: `from sb3_hmp import HMP` failed ({error}).", flush=True)
        return None
    return HMP


def build(algorithm: str, task: str, seed: int, hmp_class: type[BaseAlgorithm] | None) -> tuple[BaseAlgorithm, VecEnv]:
    """
    :return: the model and its (possibly normalised) training environment
    """
    settings = load_zoo_settings(algorithm, task)
    if algorithm == "hmp":
        assert hmp_class is not None
        env = make_vec_env(task, n_envs=settings.pop("n_envs", 1), seed=seed)
        settings.pop("normalize")
        return hmp_class(settings.pop("policy"), env, seed=seed, **settings), env
    env = make_vec_env(task, n_envs=settings.pop("n_envs", 1), seed=seed)
    normalize = settings.pop("normalize")
    if normalize is not None:
        env = VecNormalize(env, gamma=settings.get("gamma", 0.99), **normalize)
    policy = settings.pop("policy")
    algorithm_class = {"hoof_a2c": HOOF_A2C, "a2c": A2C, "hoof_trpo": HOOF_TRPO, "trpo": TRPO}[algorithm]
    return algorithm_class(policy, env, seed=seed, **settings), env


def run_one(algorithm: str, task: str, seed: int, steps: int, hmp_class: type[BaseAlgorithm] | None) -> dict[str, Any]:
    """
    Train one model, timing the whole run and every ``train()`` call, then evaluate it deterministically.

    :return: the run's record for ``results.json``
    """
    th.manual_seed(seed)
    model, env = build(algorithm, task, seed, hmp_class)
    update_seconds: list[float] = []
    untimed_train = model.train

    def timed_train(*args: Any, **kwargs: Any) -> None:
        start = time.perf_counter()
        untimed_train(*args, **kwargs)
        update_seconds.append(time.perf_counter() - start)

    model.train = timed_train  # type: ignore[method-assign]
    recorder = EpisodeReturnRecorder()
    start = time.perf_counter()
    model.learn(total_timesteps=steps, callback=recorder)
    wall_seconds = time.perf_counter() - start

    eval_env = make_vec_env(task, n_envs=1, seed=seed + 10_000)
    if isinstance(env, VecNormalize):
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False)
        eval_env.obs_rms = env.obs_rms
    eval_mean, eval_std = evaluate_policy(model, eval_env, n_eval_episodes=EVAL_EPISODES, deterministic=True)
    returns = [episode_return for _, episode_return in recorder.episodes]
    record = {
        "algorithm": algorithm,
        "task": task,
        "seed": seed,
        "steps": steps,
        "wall_seconds": wall_seconds,
        "n_updates": len(update_seconds),
        "mean_update_ms": 1000 * float(np.mean(update_seconds)) if update_seconds else float("nan"),
        "final_train_return": float(np.mean(returns[-10:])) if returns else float("nan"),
        "eval_return": float(eval_mean),
        "eval_return_std": float(eval_std),
        "episodes": recorder.episodes,
        "hyperparameters": getattr(model, "hyperparameter_history", []),
    }
    print(
        f"[hoof_compare] {algorithm:9s} {task:15s} seed {seed}: train {record['final_train_return']:8.1f}, "
        f"eval {eval_mean:8.1f}, {wall_seconds:7.1f} s, {record['mean_update_ms']:8.2f} ms/update",
        flush=True,
    )
    env.close()
    eval_env.close()
    return record


def _quartiles(values: list[float]) -> tuple[float, float, float]:
    low, median, high = np.percentile(values, [25, 50, 75])
    return float(median), float(low), float(high)


def _format_spread(values: list[float]) -> str:
    values = [value for value in values if np.isfinite(value)]
    if not values:
        return "n/a (no episode finished)"
    median, low, high = _quartiles(values)
    return f"{median:.0f}" if len(values) == 1 else f"{median:.0f} [{low:.0f}, {high:.0f}]"


def _reported(algorithm: str, task: str, timesteps: int) -> str:
    value = REPORTED.get(algorithm, {}).get(task, {}).get(timesteps)
    return "n/a" if value is None else f"{value:.0f} ± {REPORTED_UNCERTAINTY:.0f}"


def _curve(episodes: list[tuple[int, float]], grid: np.ndarray, window: float) -> np.ndarray:
    steps = np.array([step for step, _ in episodes], dtype=float)
    returns = np.array([episode_return for _, episode_return in episodes], dtype=float)
    curve = np.full(len(grid), np.nan)
    for index, point in enumerate(grid):
        inside = (steps <= point) & (steps > point - window)
        if inside.any():
            curve[index] = returns[inside].mean()
        elif index > 0:
            # Many environments finish their 1000-step episodes together: hold the last value between bursts.
            curve[index] = curve[index - 1]
    return curve


def write_table(records: list[dict[str, Any]], tasks: list[str], algorithms: list[str], path: Path) -> str:
    """
    Write the markdown table: our returns and times beside HOOF's reported numbers, then the per-update overheads.

    :return: the table text
    """
    lines = [
        "| Task | Algorithm | Steps | Seeds | Train return, last 10 episodes (median [IQR]) | "
        f"Eval return ({EVAL_EPISODES} ep., deterministic) | Wall-clock per run (s) | ms per update | "
        "HOOF paper @1M (v2) | HOOF paper @5M (v2) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in tasks:
        for algorithm in algorithms:
            runs = [record for record in records if record["task"] == task and record["algorithm"] == algorithm]
            if not runs:
                lines.append(
                    f"| {task} | {LABELS[algorithm]} | | | not run | | | | {_reported(algorithm, task, 1_000_000)} | "
                    f"{_reported(algorithm, task, 5_000_000)} |"
                )
                continue
            lines.append(
                f"| {task} | {LABELS[algorithm]} | {runs[0]['steps']} | {len(runs)} | "
                f"{_format_spread([run['final_train_return'] for run in runs])} | "
                f"{_format_spread([run['eval_return'] for run in runs])} | "
                f"{np.mean([run['wall_seconds'] for run in runs]):.0f} | "
                f"{np.mean([run['mean_update_ms'] for run in runs]):.1f} | "
                f"{_reported(algorithm, task, 1_000_000)} | {_reported(algorithm, task, 5_000_000)} |"
            )
    lines += ["", f"Caveat: {CAVEAT}", "", "Per-update cost of HOOF over its base algorithm, measured in the same run:", ""]
    lines += ["| Task | Seed | HOOF | ms per update | Base | ms per update | Ratio |", "|---|---|---|---|---|---|---|"]
    for hoof, base in (("hoof_a2c", "a2c"), ("hoof_trpo", "trpo")):
        for record in records:
            if record["algorithm"] != hoof:
                continue
            matches = [
                other
                for other in records
                if other["algorithm"] == base and other["task"] == record["task"] and other["seed"] == record["seed"]
            ]
            if matches:
                base_ms = matches[0]["mean_update_ms"]
                lines.append(
                    f"| {record['task']} | {record['seed']} | {LABELS[hoof]} | {record['mean_update_ms']:.2f} | "
                    f"{LABELS[base]} | {base_ms:.2f} | {record['mean_update_ms'] / base_ms:.1f}x |"
                )
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    return text


def write_figure(records: list[dict[str, Any]], tasks: list[str], algorithms: list[str], steps: int, path: Path) -> None:
    """
    Figure-6-style grid: one panel per task, median and quartiles over seeds of binned training returns, and HOOF's
    reported values (markers) where they fall inside the budget.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(len(tasks), 2)
    rows = int(np.ceil(len(tasks) / columns))
    figure, axes = plt.subplots(rows, columns, figsize=(6 * columns, 4 * rows), squeeze=False)
    grid = np.linspace(steps / 50, steps, 50)
    colors = dict(zip(ALGORITHMS, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    for axis, task in zip(axes.flat, tasks, strict=False):
        for algorithm in algorithms:
            runs = [record for record in records if record["task"] == task and record["algorithm"] == algorithm]
            curves = np.array([_curve(run["episodes"], grid, window=steps / 25) for run in runs if run["episodes"]])
            if len(curves):
                with np.errstate(all="ignore"):
                    low, median, high = np.nanpercentile(curves, [25, 50, 75], axis=0)
                axis.plot(grid, median, color=colors[algorithm], label=LABELS[algorithm])
                axis.fill_between(grid, low, high, color=colors[algorithm], alpha=0.2)
            reported = {t: value for t, value in REPORTED.get(algorithm, {}).get(task, {}).items() if t <= steps}
            if reported:
                axis.errorbar(
                    list(reported),
                    list(reported.values()),
                    yerr=REPORTED_UNCERTAINTY,
                    fmt="x",
                    color=colors[algorithm],
                    label=f"{LABELS[algorithm]} (HOOF paper, v2)",
                )
        axis.set_title(task)
        axis.set_xlabel("environment steps")
        axis.set_ylabel("training episode return")
        axis.legend(fontsize=7)
    for axis in list(axes.flat)[len(tasks) :]:
        axis.set_visible(False)
    figure.suptitle("HMP vs. HOOF (median and quartiles over seeds; markers: HOOF's reported v2 values)")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def parse_arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=TASKS, help="Gymnasium ids")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=1_000_000, help="environment steps per run")
    parser.add_argument("--hmp-steps", type=int, default=None, help="HMP's budget if it must differ from --steps")
    parser.add_argument("--algorithms", nargs="+", default=ALGORITHMS, choices=ALGORITHMS)
    parser.add_argument("--out", type=Path, default=Path("logs/hoof_compare"))
    parser.add_argument("--plot-only", action="store_true", help="redraw table.md and figure6.png from results.json")
    arguments = parser.parse_args()
    unknown = [task for task in arguments.tasks if task not in gym.registry]
    if unknown:
        parser.error(f"--tasks: unknown Gymnasium ids {unknown}; e.g. {' '.join(TASKS)}")
    if arguments.steps <= 0:
        parser.error(f"--steps must be positive, got {arguments.steps}")
    if arguments.hmp_steps is None:
        arguments.hmp_steps = arguments.steps
    if arguments.hmp_steps <= 0:
        parser.error(f"--hmp-steps must be positive, got {arguments.hmp_steps}")
    return arguments


def main() -> None:
    arguments = parse_arguments()
    th.set_num_threads(1)
    os.makedirs(arguments.out, exist_ok=True)
    hmp_class = import_hmp() if "hmp" in arguments.algorithms else None
    results_path = arguments.out / "results.json"
    failures: list[str] = []
    if arguments.plot_only and not results_path.exists():
        raise SystemExit(f"[hoof_compare] --plot-only: no {results_path}; run the comparison first (without --plot-only).")
    earlier: list[dict[str, Any]] = json.loads(results_path.read_text()) if results_path.exists() else []
    planned = {(a, t, s) for a in arguments.algorithms for t in arguments.tasks for s in arguments.seeds}
    # Keep earlier runs of the same budget (e.g. HMP added later with --algorithms hmp); --plot-only keeps them all.
    records = (
        earlier
        if arguments.plot_only
        else [
            record
            for record in earlier
            if record["steps"] in (arguments.steps, arguments.hmp_steps)
            and (record["algorithm"], record["task"], record["seed"]) not in planned
        ]
    )
    for task in [] if arguments.plot_only else arguments.tasks:
        for seed in arguments.seeds:
            for algorithm in arguments.algorithms:
                if algorithm == "hmp" and hmp_class is None:
                    continue
                try:
                    steps = arguments.hmp_steps if algorithm == "hmp" else arguments.steps
                    records.append(run_one(algorithm, task, seed, steps, hmp_class))
                except Exception as error:
                    if algorithm != "hmp":
                        raise
                    # HMP is developed alongside: report its failure and finish the HOOF runs, then exit non-zero.
                    failures.append(f"hmp on {task}, seed {seed}: {type(error).__name__}: {error}")
                    print(f"[hoof_compare] HMP FAILED on {task}, seed {seed}: {error!r}", flush=True)
                    continue
                results_path.write_text(json.dumps(records))
    if "hmp" in arguments.algorithms and hmp_class is None and import_hmp() is not None:
        print("[hoof_compare] sb3_hmp.HMP became importable during the run: rerun with --algorithms hmp to add it.")
    tasks = [task for task in TASKS if any(record["task"] == task for record in records)] or arguments.tasks
    algorithms = [algorithm for algorithm in ALGORITHMS if any(record["algorithm"] == algorithm for record in records)]
    table = write_table(records, tasks, algorithms or arguments.algorithms, arguments.out / "table.md")
    write_figure(records, tasks, algorithms, arguments.steps, arguments.out / "figure6.png")
    print(table)
    print(f"[hoof_compare] wrote {results_path}, {arguments.out / 'table.md'} and {arguments.out / 'figure6.png'}")
    if failures:
        raise SystemExit("[hoof_compare] failed runs:\n" + "\n".join(failures))


if __name__ == "__main__":
    main()
