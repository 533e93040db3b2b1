"""
Train HMP on Pendulum-v1 (shipped with Gymnasium, so nothing is downloaded), print progress, and write the model and
a learning-curve PNG.

Usage: python scripts/train_demo.py [--preset NC2] [--steps 10000] [--seed 0] [--out runs/demo]
"""

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_hmp import HMP

# Settings of zoo_configs/hmp.yml for Pendulum-v1 (faster than the class defaults on this small task).
PENDULUM_SETTINGS = dict(learning_rate=1e-3, gradient_steps=1, target_update_interval=25, learning_starts=1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="NC2", help="component preset, e.g. NC2, NKCD, MPO, random:10")
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-freq", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))
    args = parser.parse_args()
    th.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)

    model = HMP(
        "MlpPolicy",
        "Pendulum-v1",
        policy_kwargs=dict(components=args.preset, critic_net_arch=[64, 64]),
        seed=args.seed,
        verbose=1,
        **PENDULUM_SETTINGS,
    )
    evaluation = EvalCallback(
        make_vec_env("Pendulum-v1", seed=args.seed + 1000),
        eval_freq=args.eval_freq,
        n_eval_episodes=5,
        log_path=str(args.out),
        deterministic=True,
    )
    start = time.time()
    model.learn(args.steps, callback=evaluation, progress_bar=True, log_interval=10)
    elapsed = time.time() - start
    model.save(args.out / "hmp_pendulum")

    data = np.load(args.out / "evaluations.npz")
    means, stds = data["results"].mean(1), data["results"].std(1)
    figure, axis = plt.subplots(figsize=(6, 4))
    axis.plot(data["timesteps"], means, label=f"HMP {args.preset}")
    axis.fill_between(data["timesteps"], means - stds, means + stds, alpha=0.3)
    axis.set(xlabel="environment steps", ylabel="mean evaluation return", title="Pendulum-v1")
    axis.legend()
    figure.tight_layout()
    figure.savefig(args.out / "learning_curve.png", dpi=120)
    print(f"final mean evaluation return {means[-1]:.1f} +- {stds[-1]:.1f} after {args.steps} steps in {elapsed:.0f} s")
    print(f"wrote {args.out / 'hmp_pendulum.zip'} and {args.out / 'learning_curve.png'}")


if __name__ == "__main__":
    main()
