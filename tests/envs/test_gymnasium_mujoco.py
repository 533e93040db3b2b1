"""The HOOF comparison's Gymnasium MuJoCo v5 tasks need no wrapper but must work with the pinned versions."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

pytest.importorskip("mujoco")

SPECS = {  # id: (observation size, action size, dt in s)
    "HalfCheetah-v5": (17, 6, 0.05),
    "Hopper-v5": (11, 3, 0.008),
    "Walker2d-v5": (17, 6, 0.008),
    "Ant-v5": (105, 8, 0.05),
}


@pytest.mark.parametrize("env_id", sorted(SPECS))
def test_v5_task_has_its_documented_spaces_and_passes_the_checkers(env_id):
    env = gym.make(env_id)
    observation_size, action_size, dt = SPECS[env_id]
    assert env.observation_space.shape == (observation_size,) and env.action_space.shape == (action_size,)
    assert env.unwrapped.dt == pytest.approx(dt) and env.spec.max_episode_steps == 1000
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(infinity|precision|float32).*")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=False)


@pytest.mark.parametrize("env_id", sorted(SPECS))
def test_same_seed_and_actions_give_identical_rollouts(env_id):
    env = gym.make(env_id)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(30, *env.action_space.shape))

    def rollout():
        observations = [env.reset(seed=2)[0]]
        rewards = []
        for action in actions:
            observation, reward, *_ = env.step(action)
            observations.append(observation)
            rewards.append(reward)
        return np.array(observations), np.array(rewards)

    (observations, rewards), (again, rewards_again) = rollout(), rollout()
    np.testing.assert_array_equal(observations, again)
    np.testing.assert_array_equal(rewards, rewards_again)
