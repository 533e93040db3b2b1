"""
What a trained HMP mixture does along one deterministic episode: per component, the selector's mean probability,
how often the deterministic action is that component's point action, its spread (``train/spread`` in the logs), and for
Gaussian components the standard deviation that the E-step's weights ask for, relative to the current one.

The last is the EM fixed point of a Gaussian component's sigma pooled over the episode's states,
sqrt(sum w_j r_j z_j^2 / sum w_j r_j) with z_j = (a_j - mu) / sigma, w_j the E-step weights of N mixture samples
(eq. 4, plus the action penalty's) and r_j the component's responsibility for a_j. It says where the weighted
likelihood alone would move sigma, without the trust region: below 1, the trust region is what holds sigma up. With
flat weights it is 1 up to Monte Carlo error (E_pi[r_i z^2] = pi^H_i when the mixture's densities are those of its
samplers), printed beside it as a check. Beside it, each component's share of the E-step's weight, sum_j w_j r_j /
sum_j w_j (``train/estep_share`` in the training logs): the weight that the M-step fits the component to at these
states, and where the selector's fit moves its probability.

``--info-keys`` adds, per component, the mean of those numeric ``info`` entries over the steps whose deterministic
action is that component's (on ANYmal ``torque_cost`` and ``forward_velocity``), and ``--episodes`` pools the table
over episodes from seeds ``seed``, ``seed + 1``, ...; where an episode terminates (on ANYmal, a fall), a column gives
each component's share of the last ``--before-termination`` steps before it. ``--only NAME`` acts with that
component's point action at every step whatever the selector says (the other columns are still measured), to tell whether a
member inside the mixture fails on its own or only through the selector's choices.

Usage: python scripts/final_mixture.py logs/results-dmc/hmp_nkcd/<run>/<env>.zip --env sb3_hmp/dmc-cartpole-swingup-v0
    [--steps 1000] [--seed 0] [--episodes 1] [--info-keys torque_cost forward_velocity] [--before-termination 25]
    [--only 0_gaussian]
"""

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

from sb3_hmp import HMP
from sb3_hmp.common.components import GaussianFamily
from sb3_hmp.common.mpo_losses import component_weight_shares, posterior_responsibilities
from sb3_hmp.hmp.critic import mean_over_critics

N_ACTION_SAMPLES = 1000


def em_target_moments(
    model: HMP, observation: th.Tensor, n_samples: int = N_ACTION_SAMPLES
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """
    :param observation: One state, batch of 1.
    :return: Per Gaussian component, [sum_j w_j r_j z_j^2, sum_j w_j r_j] with the E-step weights and the same two
        sums with flat weights, where z_j = (a_j - mu) / sigma is averaged over action dimensions. Summed over states,
        sqrt(first / second) is the sigma the M-step would fit relative to the current one. Second, every
        component's share of the E-step's weight at this state (``train/estep_share`` in the logs), shape [M].
    """
    with th.no_grad():
        mixture = model.actor(observation)
        actions, _ = model.actor.sample(mixture, n_samples)  # [N, 1, D]
        repeated = observation.expand(n_samples, *observation.shape[1:])
        every_q = th.cat(model.critic(repeated, actions[:, 0].clamp(-1.0, 1.0)), dim=-1).T
        q_values = mean_over_critics(every_q).view(n_samples, 1)
        weights, _ = model.e_step(q_values, actions, mask=th.ones(1))
        component_log_probs = model.actor.component_log_probs(mixture, actions)  # [M, N, 1]
        responsibilities = posterior_responsibilities(mixture.selector_log_probs, component_log_probs)
        shares = component_weight_shares(weights, responsibilities)[:, 0].numpy()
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
    return moments, shares


@dataclass
class EpisodeOutcome:
    """How one deterministic episode ended."""

    episode_return: float
    length: int
    terminated: bool


def _numeric_info(info: dict, info_keys: Sequence[str]) -> list[float]:
    missing = [key for key in info_keys if not isinstance(info.get(key), (int, float, np.number))]
    if missing:
        numeric = sorted(key for key, value in info.items() if isinstance(value, (int, float, np.number)))
        raise ValueError(f"--info-keys {' '.join(missing)}: not a number in this env's step info. It has: {numeric}")
    return [float(info[key]) for key in info_keys]


def final_mixture(
    model: HMP,
    env: gym.Env,
    n_steps: int,
    seed: int,
    info_keys: Sequence[str] = (),
    n_episodes: int = 1,
    before_termination: int = 25,
    only: str | None = None,
) -> tuple[str, list[EpisodeOutcome]]:
    """
    :param n_steps: Most steps per episode.
    :param seed: Reset seed of the first episode; episode k uses ``seed + k``.
    :param info_keys: Numeric ``info`` entries to average per component over the steps it chose.
    :param n_episodes: Episodes pooled into the table.
    :param before_termination: Steps before a termination over which each component's share is given.
    :param only: A component's name: it acts with its point action at every step instead of ``deterministic_action``'s choice.
    :return: A markdown table of the components over the deterministic episodes, and how each episode ended.
    """
    names = model.actor.component_names()
    if only is not None and only not in names:
        raise ValueError(f"--only {only}: no such component. This model has: {names}")
    forced = None if only is None else names.index(only)
    selector, chosen, spreads, em_moments, weight_shares, info_values, last_choices = [], [], [], [], [], [], []
    outcomes = []
    for episode in range(n_episodes):
        observation, _ = env.reset(seed=seed + episode)
        episode_choices, episode_return, terminated = [], 0.0, False
        for _ in range(n_steps):
            observation_tensor, _ = model.policy.obs_to_tensor(observation)
            with th.no_grad():
                mixture = model.actor(observation_tensor)
                if forced is None:
                    action, component = model.policy.deterministic_action(observation_tensor)
                else:
                    action, component = model.actor.component_point_actions(mixture)[forced], th.tensor([forced])
                selector.append(mixture.selector_log_probs.exp()[0].numpy())
                spreads.append(model.actor.spreads(mixture).numpy())
            moments, state_shares = em_target_moments(model, observation_tensor)
            em_moments.append(moments)
            weight_shares.append(state_shares)
            episode_choices.append(int(component[0]))
            observation, reward, terminated, truncated, info = env.step(model.policy.unscale_action(action.numpy())[0])
            info_values.append(_numeric_info(info, info_keys))
            episode_return += float(reward)
            if terminated or truncated:
                break
        chosen += episode_choices
        if terminated:
            last_choices += episode_choices[-before_termination:]
        outcomes.append(EpisodeOutcome(episode_return, len(episode_choices), bool(terminated)))
    mean_spreads = dict(zip(model.actor.spread_names(), np.mean(spreads, axis=0), strict=True))
    chosen_array, info_array = np.array(chosen), np.array(info_values).reshape(len(chosen), len(info_keys))
    choice_shares = np.bincount(chosen_array, minlength=len(names)) / len(chosen)
    header = "| component | mean selector probability | deterministic choice | spread | E-step sigma / sigma (flat weights) |"
    header += " mean E-step weight share |"
    header += "".join(f" mean {key} when chosen |" for key in info_keys)
    if last_choices:
        header += f" share of the last {before_termination} steps before a termination |"
    lines = [header, "|---|---:|---:|---|---|---:|" + "---:|" * (len(info_keys) + bool(last_choices))]
    for index, name in enumerate(names):
        spread = ", ".join(f"{key.split('/')[1]} {value:.3g}" for key, value in mean_spreads.items() if key.startswith(name))
        asked = ""
        if name in em_moments[0]:
            sums = np.sum([moments[name] for moments in em_moments], axis=0)
            asked = f"{np.sqrt(sums[0] / sums[1]):.3f} ({np.sqrt(sums[2] / sums[3]):.3f})"
        row = f"| {name} | {np.mean(selector, axis=0)[index]:.3f} | {choice_shares[index]:.3f} | {spread} | {asked} |"
        row += f" {np.mean(weight_shares, axis=0)[index]:.3f} |"
        own_steps = chosen_array == index
        if own_steps.any():
            row += "".join(f" {value:.3g} |" for value in info_array[own_steps].mean(0))
        else:
            row += " |" * len(info_keys)
        if last_choices:
            row += f" {np.mean(np.array(last_choices) == index):.3f} |"
        lines.append(row)
    return "\n".join(lines) + "\n", outcomes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=Path)
    parser.add_argument("--env", required=True, help="Gymnasium id (sb3_hmp.envs is imported)")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=1, help="episodes pooled, from seeds seed, seed + 1, ...")
    parser.add_argument("--info-keys", nargs="*", default=[], help="numeric step-info entries to average per component")
    parser.add_argument("--before-termination", type=int, default=25, help="steps before a termination to count choices over")
    parser.add_argument("--only", help="a component's name (e.g. 0_gaussian): act with its point action at every step")
    args = parser.parse_args(argv)
    if not args.model.is_file():
        parser.error(f"{args.model}: no such model file. Pass the .zip of a trained HMP run.")
    for name in ("steps", "episodes", "before_termination"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} {getattr(args, name)}: must be at least 1.")
    import sb3_hmp.envs  # noqa: F401

    th.set_num_threads(1)
    model, env = HMP.load(args.model, device="cpu"), gym.make(args.env)
    try:
        table, outcomes = final_mixture(
            model, env, args.steps, args.seed, args.info_keys, args.episodes, args.before_termination, args.only
        )
    except ValueError as error:
        parser.error(str(error))
    episodes = ", ".join(
        f"{outcome.episode_return:.1f} in {outcome.length} steps{' (terminated)' if outcome.terminated else ''}"
        for outcome in outcomes
    )
    acting = f", every action {args.only}'s point action" if args.only else ""
    print(f"{args.model} on {args.env}, {args.episodes} deterministic episode(s) from seed {args.seed}{acting}: {episodes}\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
