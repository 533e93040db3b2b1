import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import sb3_hmp.envs  # noqa: F401  (registers the ids)
from sb3_hmp.envs.metaworld import GOAL_MODES, METAWORLD_TASKS, make_metaworld_env, metaworld_env_id

env_dict = pytest.importorskip("metaworld.env_dict")
policies = pytest.importorskip("metaworld.policies")
torch.set_num_threads(1)


def goal_of(observation):
    return observation[-3:]


def test_task_list_matches_installed_metaworld():
    assert METAWORLD_TASKS == tuple(env_dict.ALL_V3_ENVIRONMENTS)


def test_every_task_is_registered_in_both_goal_variants():
    for task in METAWORLD_TASKS:
        for goal in GOAL_MODES:
            spec = gym.spec(metaworld_env_id(task, goal))
            assert spec.kwargs == {"task": task, "goal": goal} and spec.max_episode_steps == 500
    assert metaworld_env_id("reach-v3") == "sb3_hmp/metaworld-reach-v3"
    assert metaworld_env_id("reach-v3", "fixed") == "sb3_hmp/metaworld-reach-fixed-v3"


@pytest.mark.parametrize("task", ["reach-v3", "door-open-v3"])
def test_gymnasium_checker_passes(task):
    with warnings.catch_warnings():
        # Object poses are unbounded, which the checker flags; our wrapper is needed for seeding, hence not unwrapped.
        warnings.filterwarnings("ignore", message=".*(infinity|unwrapped).*")
        gym_check_env(gym.make(metaworld_env_id(task)).env, skip_render_check=True)


def test_sb3_checker_misreads_compute_reward_as_a_goal_env():
    """The caveat docs/envs.md documents: Metaworld defines compute_reward(), so SB3 expects a Dict observation."""
    with pytest.raises(AssertionError, match="Goal conditioned envs"):
        sb3_check_env(make_metaworld_env("reach-v3"), warn=False)


def test_spaces_and_step_api_that_sb3_check_env_would_have_checked():
    env = gym.make("sb3_hmp/metaworld-push-v3")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert env.observation_space.shape == (39,) and env.observation_space.dtype == np.float32
    observation, info = env.reset(seed=0)
    assert env.observation_space.contains(observation) and isinstance(info, dict)
    for _ in range(20):
        observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(observation), "the goal must lie inside the declared bounds"
        assert isinstance(reward, float) and 0.0 <= reward <= 10.0
        assert terminated is False and truncated is False
        assert info["success"] in (0.0, 1.0) and info["is_success"] is False
    np.testing.assert_array_equal(goal_of(observation), env.unwrapped._target_pos.astype(np.float32))


def test_episodes_last_500_steps_and_end_by_truncation():
    env = gym.make("sb3_hmp/metaworld-reach-v3")
    env.reset(seed=0)
    for step in range(1, 501):
        _, _, terminated, truncated, _ = env.step(np.zeros(4, dtype=np.float32))
        assert not terminated
        assert truncated == (step == 500)


@pytest.mark.filterwarnings("ignore:Constant.*too high")  # the scripted policy's own gains, clipped by the env
def test_scripted_policy_succeeds_and_success_can_terminate():
    env = gym.make("sb3_hmp/metaworld-reach-v3", terminate_on_success=True)
    policy = policies.SawyerReachV3Policy()
    observation, _ = env.reset(seed=3)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        observation, _, terminated, truncated, info = env.step(policy.get_action(observation).astype(np.float32))
        steps += 1
    assert terminated and info["success"] == 1.0 and info["is_success"] and steps < 200


@pytest.mark.filterwarnings("ignore:Constant.*too high")
def test_is_success_means_success_at_any_step_of_the_episode():
    # Metaworld's definition: the scripted policy reaches the goal, then the hand is driven away from it; the per-step
    # flag falls back to 0 while the episode stays a success, until the next reset.
    env = gym.make("sb3_hmp/metaworld-reach-v3")
    policy = policies.SawyerReachV3Policy()
    observation, _ = env.reset(seed=3)
    info = {"success": 0.0}
    while not info["success"]:
        observation, _, _, _, info = env.step(policy.get_action(observation).astype(np.float32))
    assert info["is_success"] is True
    for _ in range(40):
        away = observation[:3] - goal_of(observation)
        observation, _, _, _, info = env.step(np.append(away / np.linalg.norm(away), 0.0).astype(np.float32))
    assert info["success"] == 0.0 and info["is_success"] is True
    env.reset(seed=4)
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["success"] == 0.0 and info["is_success"] is False


def test_random_goal_changes_every_episode_and_seeds_control_the_sequence():
    env = gym.make("sb3_hmp/metaworld-reach-v3")
    first = [goal_of(env.reset(seed=10)[0])] + [goal_of(env.reset()[0]) for _ in range(3)]
    again = [goal_of(env.reset(seed=10)[0])] + [goal_of(env.reset()[0]) for _ in range(3)]
    other = goal_of(env.reset(seed=11)[0])
    np.testing.assert_array_equal(first, again)
    assert len({tuple(goal) for goal in first}) == 4
    assert not np.array_equal(first[0], other)


def test_fixed_goal_stays_until_the_next_seed():
    env = gym.make("sb3_hmp/metaworld-reach-fixed-v3")
    goals = [goal_of(env.reset(seed=10)[0])] + [goal_of(env.reset()[0]) for _ in range(3)]
    assert all(np.array_equal(goal, goals[0]) for goal in goals)
    assert not np.array_equal(goal_of(env.reset(seed=11)[0]), goals[0])
    np.testing.assert_array_equal(goal_of(env.reset(seed=10)[0]), goals[0])
    random_variant = gym.make("sb3_hmp/metaworld-reach-v3")
    np.testing.assert_array_equal(goal_of(random_variant.reset(seed=10)[0]), goals[0])


def test_same_seed_and_actions_give_identical_rollouts():
    env = gym.make("sb3_hmp/metaworld-pick-place-v3")
    actions = np.random.default_rng(0).uniform(-1, 1, size=(30, 4)).astype(np.float32)

    def rollout(seed):
        observations, rewards = [env.reset(seed=seed)[0]], []
        for action in actions:
            observation, reward, *_ = env.step(action)
            observations.append(observation)
            rewards.append(reward)
        return np.array(observations), np.array(rewards)

    first, second = rollout(5), rollout(5)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def test_subproc_vec_env_builds_envs_through_the_factory():
    vec_env = make_vec_env("sb3_hmp.envs:sb3_hmp/metaworld-reach-v3", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        observations = vec_env.reset()
        assert observations.shape == (2, 39)
        assert not np.array_equal(goal_of(observations[0]), goal_of(observations[1])), "workers get different seeds"
        _, rewards, _, infos = vec_env.step(np.zeros((2, 4), dtype=np.float32))
        assert rewards.shape == (2,) and all("is_success" in info for info in infos)
    finally:
        vec_env.close()


def test_rgb_array_render_is_a_non_blank_image():
    env = gym.make("sb3_hmp/metaworld-reach-v3", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.std() > 10


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"task": "reach"}, "task"),
        ({"task": "reach-v3", "goal": "sometimes"}, "goal"),
        ({"task": "reach-v3", "reward_function_version": "v3"}, "reward_function_version"),
    ],
)
def test_bad_arguments_raise_errors_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        make_metaworld_env(**kwargs)


def test_missing_metaworld_gives_import_error_naming_the_extra():
    script = (
        "import sys; sys.modules['metaworld'] = None\n"
        "import gymnasium as gym, sb3_hmp.envs\n"
        "try:\n"
        "    gym.make('sb3_hmp/metaworld-reach-v3')\n"
        "except ImportError as error:\n"
        "    print(error)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert "pip install sb3_hmp[metaworld]" in result.stdout
