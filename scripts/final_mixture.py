"""
What a trained HMP mixture does along one deterministic episode: per component, the selector's mean probability,
how often the deterministic action is that component's mode, and its spread (``train/spread`` in the logs).

Usage: python scripts/final_mixture.py logs/results-dmc/hmp_nkcd/<run>/<env>.zip --env sb3_hmp/dmc-cartpole-swingup-v0
    [--steps 1000] [--seed 0]
"""

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

from sb3_hmp import HMP


def final_mixture(model: HMP, env: gym.Env, n_steps: int, seed: int) -> tuple[str, float]:
    """:return: A markdown table of the components along one deterministic episode, and the episode's return."""
    observation, _ = env.reset(seed=seed)
    names = model.actor.component_names()
    selector, chosen, spreads, episode_return = [], [], [], 0.0
    for _ in range(n_steps):
        observation_tensor, _ = model.policy.obs_to_tensor(observation)
        with th.no_grad():
            mixture = model.actor(observation_tensor)
            action, component = model.policy.deterministic_action(observation_tensor)
            selector.append(mixture.selector_log_probs.exp()[0].numpy())
            spreads.append(model.actor.spreads(mixture).numpy())
        chosen.append(int(component[0]))
        observation, reward, terminated, truncated, _ = env.step(model.policy.unscale_action(action.numpy())[0])
        episode_return += float(reward)
        if terminated or truncated:
            break
    mean_spreads = dict(zip(model.actor.spread_names(), np.mean(spreads, axis=0), strict=True))
    shares = np.bincount(chosen, minlength=len(names)) / len(chosen)
    lines = ["| component | mean selector probability | deterministic choice | spread |", "|---|---:|---:|---|"]
    for index, name in enumerate(names):
        spread = ", ".join(f"{key.split('/')[1]} {value:.3g}" for key, value in mean_spreads.items() if key.startswith(name))
        lines.append(f"| {name} | {np.mean(selector, axis=0)[index]:.3f} | {shares[index]:.3f} | {spread} |")
    return "\n".join(lines) + "\n", episode_return


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=Path)
    parser.add_argument("--env", required=True, help="Gymnasium id (sb3_hmp.envs is imported)")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not args.model.is_file():
        parser.error(f"{args.model}: no such model file. Pass the .zip of a trained HMP run.")
    import sb3_hmp.envs  # noqa: F401

    th.set_num_threads(1)
    table, episode_return = final_mixture(HMP.load(args.model, device="cpu"), gym.make(args.env), args.steps, args.seed)
    print(f"{args.model} on {args.env}, one deterministic episode (seed {args.seed}): return {episode_return:.1f}\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
