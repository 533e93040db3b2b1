"""
What a trained HMP mixture does along one deterministic episode: per component, the selector's mean probability,
how often the deterministic action is that component's mode, its spread (``train/spread`` in the logs), and for
Gaussian components the standard deviation that the E-step's weights ask for, relative to the current one.

The last is the EM fixed point of a Gaussian component's sigma pooled over the episode's states,
sqrt(sum w_j r_j z_j^2 / sum w_j r_j) with z_j = (a_j - mu) / sigma, w_j the E-step weights of N mixture samples
(eq. 4, plus the action penalty's) and r_j the component's responsibility for a_j. It says where the weighted
likelihood alone would move sigma, without the trust region: below 1, the trust region is what holds sigma up. With
flat weights it is 1 up to Monte Carlo error (E_pi[r_i z^2] = pi^H_i when the mixture's densities are those of its
samplers), printed beside it as a check.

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
from sb3_hmp.common.components import GaussianFamily
from sb3_hmp.hmp.policies import HMPPolicy

N_ACTION_SAMPLES = 1000


def em_target_moments(model: HMP, observation: th.Tensor, n_samples: int = N_ACTION_SAMPLES) -> dict[str, np.ndarray]:
    """
    :param observation: One state, batch of 1.
    :return: Per Gaussian component, [sum_j w_j r_j z_j^2, sum_j w_j r_j] with the E-step weights and the same two
        sums with flat weights, where z_j = (a_j - mu) / sigma is averaged over action dimensions. Summed over states,
        sqrt(first / second) is the sigma the M-step would fit relative to the current one.
    """
    with th.no_grad():
        mixture = model.actor(observation)
        actions, _ = model.actor.sample(mixture, n_samples)  # [N, 1, D]
        repeated = observation.expand(n_samples, *observation.shape[1:])
        q_values = HMPPolicy.mean_q(model.critic(repeated, actions[:, 0].clamp(-1.0, 1.0))).view(n_samples, 1)
        weights, _ = model.e_step(q_values, actions, mask=th.ones(1))
        joint = mixture.selector_log_probs.T.unsqueeze(1) + model.actor.component_log_probs(mixture, actions)  # [M, N, 1]
        responsibilities = joint.softmax(0)
        moments, names, offset = {}, model.actor.component_names(), 0
        for family, size, params in zip(model.actor.families, model.actor.group_sizes, mixture.group_params, strict=True):
            if isinstance(family, GaussianFamily):
                for member in range(size):
                    squared_z = (((actions - params["mean"][member]) / params["std"][member]) ** 2).mean(-1)  # [N, 1]
                    sums = []
                    for sample_weights in (weights, th.ones_like(weights)):
                        owned = sample_weights * responsibilities[offset + member]
                        sums += [float((owned * squared_z).sum()), float(owned.sum())]
                    moments[names[offset + member]] = np.array(sums)
            offset += size
    return moments


def final_mixture(model: HMP, env: gym.Env, n_steps: int, seed: int) -> tuple[str, float]:
    """:return: A markdown table of the components along one deterministic episode, and the episode's return."""
    observation, _ = env.reset(seed=seed)
    names = model.actor.component_names()
    selector, chosen, spreads, em_moments, episode_return = [], [], [], [], 0.0
    for _ in range(n_steps):
        observation_tensor, _ = model.policy.obs_to_tensor(observation)
        with th.no_grad():
            mixture = model.actor(observation_tensor)
            action, component = model.policy.deterministic_action(observation_tensor)
            selector.append(mixture.selector_log_probs.exp()[0].numpy())
            spreads.append(model.actor.spreads(mixture).numpy())
        em_moments.append(em_target_moments(model, observation_tensor))
        chosen.append(int(component[0]))
        observation, reward, terminated, truncated, _ = env.step(model.policy.unscale_action(action.numpy())[0])
        episode_return += float(reward)
        if terminated or truncated:
            break
    mean_spreads = dict(zip(model.actor.spread_names(), np.mean(spreads, axis=0), strict=True))
    shares = np.bincount(chosen, minlength=len(names)) / len(chosen)
    lines = [
        "| component | mean selector probability | deterministic choice | spread | E-step sigma / sigma (flat weights) |",
        "|---|---:|---:|---|---|",
    ]
    for index, name in enumerate(names):
        spread = ", ".join(f"{key.split('/')[1]} {value:.3g}" for key, value in mean_spreads.items() if key.startswith(name))
        asked = ""
        if name in em_moments[0]:
            sums = np.sum([moments[name] for moments in em_moments], axis=0)
            asked = f"{np.sqrt(sums[0] / sums[1]):.3f} ({np.sqrt(sums[2] / sums[3]):.3f})"
        lines.append(f"| {name} | {np.mean(selector, axis=0)[index]:.3f} | {shares[index]:.3f} | {spread} | {asked} |")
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
