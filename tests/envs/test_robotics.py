"""gymnasium-robotics tasks come through the ``robotics`` extra, unwrapped; one Dict-observation task is checked here."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

gymnasium_robotics = pytest.importorskip("gymnasium_robotics")
gym.register_envs(gymnasium_robotics)

ENV_ID = "FetchReachDense-v4"


def test_fetch_reach_passes_both_checkers_with_its_dict_observation():
    env = gym.make(ENV_ID)
    assert isinstance(env.observation_space, gym.spaces.Dict)
    assert set(env.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(infinity|precision).*")
        gym_check_env(env.unwrapped, skip_render_check=True)
    # Fetch defines compute_reward() like Metaworld, but here SB3's goal-env checks apply and must pass.
    sb3_check_env(env.unwrapped, warn=False)


def test_dense_reward_is_minus_the_goal_distance_and_episodes_truncate_at_50():
    env = gym.make(ENV_ID)
    observation, _ = env.reset(seed=0)
    for step in range(1, 51):
        observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
        distance = np.linalg.norm(observation["achieved_goal"] - observation["desired_goal"])
        assert reward == pytest.approx(-distance)
        assert not terminated and truncated == (step == 50)
    assert "is_success" in info


def test_same_seed_and_actions_give_identical_rollouts():
    env = gym.make(ENV_ID)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(20, 4)).astype(np.float32)

    def rollout(seed):
        first, _ = env.reset(seed=seed)
        steps = [env.step(action) for action in actions]
        return np.concatenate([first["observation"]] + [step[0]["observation"] for step in steps]), [s[1] for s in steps]

    (observations, rewards), (again, rewards_again) = rollout(4), rollout(4)
    np.testing.assert_array_equal(observations, again)
    assert rewards == rewards_again
