"""One episode of a trained HMP agent, recording the component that acts at every step (Figure 2's data)."""

import importlib
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

from sb3_hmp.hmp import HMP


@dataclass
class ComponentRollout:
    """
    :param observations: States the policy saw, [T, obs_dim].
    :param actions: Actions sent to the env, [T, action_dim].
    :param selected: The component whose point action was sent to the env at each step, [T] (index into
        ``component_names``): ``predict(deterministic=True)``'s choice, not always the selector's favourite.
    :param selector_probabilities: pi^H(i|s) at each step, [T, M].
    :param rewards: Rewards, [T].
    :param component_names: Names in the selector's order, e.g. ``["0_gaussian", "1_categorical"]``.
    """

    observations: np.ndarray
    actions: np.ndarray
    selected: np.ndarray
    selector_probabilities: np.ndarray
    rewards: np.ndarray
    component_names: list[str]


def roll_out_components(
    model_path: Path,
    env_id: str,
    max_steps: int = 1000,
    seed: int = 0,
    gym_packages: tuple[str, ...] = ("sb3_hmp.envs",),
    vecnormalize_path: Path | None = None,
) -> ComponentRollout:
    """
    Run the deterministic policy (``HMPPolicy.deterministic_action``: the critic's best-rated point action among the components
    the selector picks often enough) for one episode.

    :param model_path: A saved HMP model.
    :param env_id: Its Gymnasium id.
    :param max_steps: Steps at most.
    :param seed: Seed of the episode.
    :param gym_packages: Modules that register ``env_id``.
    :param vecnormalize_path: The run's ``vecnormalize.pkl`` if it normalized observations.
    :return: The recorded episode.
    """
    for package in gym_packages:
        importlib.import_module(package)
    model = HMP.load(model_path, device="cpu")
    env: VecEnv = DummyVecEnv([lambda: gym.make(env_id)])
    if vecnormalize_path is not None and vecnormalize_path.is_file():
        normalized = VecNormalize.load(str(vecnormalize_path), env)
        normalized.training = False
        normalized.norm_reward = False
        env = normalized
    env.seed(seed)
    observation = env.reset()
    assert isinstance(observation, np.ndarray), "HMP's MlpPolicy takes Box observations"

    records: dict[str, list[np.ndarray]] = {
        "observations": [],
        "actions": [],
        "selected": [],
        "probabilities": [],
        "rewards": [],
    }
    for _ in range(max_steps):
        with th.no_grad():
            observation_tensor, _ = model.policy.obs_to_tensor(observation)
            probabilities = model.actor(observation_tensor).selector_log_probs.exp()[0].cpu().numpy()
            # predict(deterministic=True)'s own rule and mapping onto the env's bounds, called once for the action
            # and the index of the component whose point action it is.
            point_actions, acting_components = model.policy.deterministic_action(observation_tensor)
        action = model.policy.unscale_action(point_actions.cpu().numpy())
        acting_component = int(acting_components[0])
        records["observations"].append(np.asarray(observation[0], dtype=float))
        records["probabilities"].append(probabilities)
        records["selected"].append(np.asarray(acting_component))
        observation, reward, done, _ = env.step(action)
        assert isinstance(observation, np.ndarray)
        records["actions"].append(np.asarray(action[0], dtype=float))
        records["rewards"].append(np.asarray(reward[0], dtype=float))
        if done[0]:
            break
    env.close()
    probabilities_array = np.stack(records["probabilities"])
    return ComponentRollout(
        observations=np.stack(records["observations"]),
        actions=np.stack(records["actions"]),
        selected=np.stack(records["selected"]),
        selector_probabilities=probabilities_array,
        rewards=np.array(records["rewards"]),
        component_names=model.actor.component_names(),
    )
