"""
Soak test of HMP: a long run on Pendulum-v1 with tiny networks that logs the range of every dual variable, any
non-finite value and the memory of the process over time, then prints a summary.

    python scripts/soak.py                      # 300k env steps (make soak)
    python scripts/soak.py --steps 20000        # a short run

Writes ``<log-dir>/soak.csv`` (one row per sample) and ``<log-dir>/summary.json``. Memory counts as flat when the
resident set size grows by less than ``--max-growth-mb`` between the sample at which the replay buffer became full and
the end of the run; the exit status is 1 otherwise, or when a non-finite value was seen.
"""

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_hmp import HMP
from sb3_hmp.common.numerical_guards import NonFiniteValueError

# Tiny networks so that 300k steps fit in well under an hour on one CPU core.
COMPONENTS = [
    {"type": "gaussian", "net_arch": [32]},
    {"type": "kumaraswamy", "net_arch": [32]},
    {"type": "categorical", "n_bins": 5, "net_arch": [32]},
    {"type": "discrete_gaussian", "n_bins": 5, "net_arch": [32]},
]
LOGGED_LOSSES = ("train/critic_loss", "train/policy_loss", "train/q_mean")


class SoakMonitor(BaseCallback):
    """
    Tracks every dual after each training round and samples memory every ``sample_every`` env steps.

    :param csv_path: Where to write one row per sample.
    :param sample_every: Env steps between samples.
    :param verbose: 1 prints every sample.
    """

    def __init__(self, csv_path: Path, sample_every: int, verbose: int = 1) -> None:
        super().__init__(verbose)
        self.csv_path, self.sample_every = csv_path, sample_every
        self.process = psutil.Process()
        self.dual_min: dict[str, float] = {}
        self.dual_max: dict[str, float] = {}
        self.non_finite: dict[str, int] = {}
        self.samples: list[dict[str, Any]] = []
        self.buffer_full_at: int | None = None
        self.start = time.perf_counter()
        self._next_sample = 0

    def _dual_values(self) -> dict[str, float]:
        duals = self.model.duals
        with th.no_grad():
            values = {"temperature": float(duals.temperature()), "penalty_temperature": float(duals.penalty_temperature())}
            for name, value in zip(self.model.constraint_names, duals.multipliers().tolist(), strict=True):
                values[f"lambda[{name}]"] = value
        return values

    def _record(self, name: str, value: float) -> None:
        if not math.isfinite(value):
            self.non_finite[name] = self.non_finite.get(name, 0) + 1

    def _on_rollout_start(self) -> None:
        # Called after the previous rollout's gradient steps, so this sees every update.
        for name, value in self._dual_values().items():
            self._record(name, value)
            self.dual_min[name] = min(self.dual_min.get(name, math.inf), value)
            self.dual_max[name] = max(self.dual_max.get(name, -math.inf), value)
        for key in LOGGED_LOSSES:
            if key in self.model.logger.name_to_value:
                self._record(key, float(self.model.logger.name_to_value[key]))
        if self.buffer_full_at is None and self.model.replay_buffer.full:
            self.buffer_full_at = self.num_timesteps
        if self.num_timesteps >= self._next_sample:
            self._next_sample += self.sample_every
            self.sample()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.sample()

    def sample(self) -> None:
        """Append one row: time, memory, buffer fill and the current duals."""
        row: dict[str, Any] = {
            "timesteps": self.num_timesteps,
            "elapsed_s": round(time.perf_counter() - self.start, 1),
            "rss_mb": round(self.process.memory_info().rss / 2**20, 2),
            "buffer_rows": self.model.replay_buffer.n_stored(),
            "buffer_full": self.model.replay_buffer.full,
            "n_updates": self.model._n_updates,
            **{name: f"{value:.6g}" for name, value in self._dual_values().items()},
        }
        write_header = not self.samples
        self.samples.append(row)
        with self.csv_path.open("w" if write_header else "a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=list(row))
            if write_header:
                writer.writeheader()
            writer.writerow(row)
        if self.verbose:
            print(f"[soak] {row['timesteps']:>8} steps  {row['elapsed_s']:>8.1f} s  RSS {row['rss_mb']:8.1f} MB", flush=True)


def memory_summary(samples: list[dict[str, Any]], buffer_full_at: int | None, max_growth_mb: float) -> dict[str, Any]:
    """
    :param samples: The monitor's rows.
    :param buffer_full_at: Env step at which the replay buffer filled up (None: it never did).
    :param max_growth_mb: Largest growth after that point that still counts as flat.
    :return: RSS at the start, when the buffer was full, at the end, the growth after full and its linear trend.
    """
    rss = np.array([sample["rss_mb"] for sample in samples])
    steps = np.array([sample["timesteps"] for sample in samples])
    summary: dict[str, Any] = {"rss_start_mb": float(rss[0]), "rss_end_mb": float(rss[-1]), "rss_max_mb": float(rss.max())}
    if buffer_full_at is None:
        summary.update(buffer_full_at=None, flat=None, note="the replay buffer never filled up: pass more --steps")
        return summary
    after = steps >= buffer_full_at
    rss_after, steps_after = rss[after], steps[after]
    growth = float(rss_after[-1] - rss_after[0])
    trend = float(np.polyfit(steps_after, rss_after, 1)[0] * 1e5) if len(rss_after) > 2 else 0.0
    summary.update(
        buffer_full_at=int(buffer_full_at),
        rss_at_full_mb=float(rss_after[0]),
        rss_growth_after_full_mb=round(growth, 2),
        rss_trend_after_full_mb_per_100k_steps=round(trend, 2),
        flat=bool(growth < max_growth_mb),
    )
    return summary


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300_000, help="env steps (default 300000)")
    parser.add_argument("--log-dir", type=Path, default=Path("logs/soak"), help="output folder (default logs/soak)")
    parser.add_argument("--buffer-size", type=int, default=20_000, help="replay rows; full after 2x as many env steps")
    parser.add_argument("--sample-every", type=int, default=5_000, help="env steps between memory samples")
    parser.add_argument("--max-growth-mb", type=float, default=20.0, help="RSS growth after the buffer is full that is flat")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for name in ("steps", "buffer_size", "sample_every"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    th.set_num_threads(1)
    args.log_dir.mkdir(parents=True, exist_ok=True)
    model = HMP(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=1000,
        batch_size=16,
        sequence_length=5,
        n_action_samples=8,
        buffer_size=args.buffer_size,
        train_freq=4,
        gradient_steps=1,
        policy_kwargs=dict(components=COMPONENTS, selector_net_arch=[16], critic_net_arch=[64, 64]),
        seed=args.seed,
    )
    monitor = SoakMonitor(args.log_dir / "soak.csv", args.sample_every)
    error = None
    try:
        model.learn(args.steps, callback=monitor)
    except NonFiniteValueError as exception:
        error = str(exception)
        monitor.sample()
    summary = {
        "steps": model.num_timesteps,
        "gradient_steps": model._n_updates,
        "wall_time_s": round(time.perf_counter() - monitor.start, 1),
        "error": error,
        "non_finite": monitor.non_finite,
        "duals": {name: {"min": monitor.dual_min[name], "max": monitor.dual_max[name]} for name in monitor.dual_min},
        "memory": memory_summary(monitor.samples, monitor.buffer_full_at, args.max_growth_mb),
        "episode_return_last_100": float(np.mean([info["r"] for info in model.ep_info_buffer]))
        if model.ep_info_buffer
        else None,
    }
    (args.log_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    healthy = error is None and not monitor.non_finite and summary["memory"]["flat"] is not False
    return 0 if healthy else 1


if __name__ == "__main__":
    sys.exit(main())
