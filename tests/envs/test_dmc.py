import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import sb3_hmp.envs
from sb3_hmp.envs.dmc import DMC_TASKS, DMCEnv, dmc_env_id

suite = pytest.importorskip("dm_control.suite")
torch.set_num_threads(1)


def reference_env(domain, task, seed, **task_kwargs):
    return suite.load(domain, task, task_kwargs={"random": seed, **task_kwargs}, environment_kwargs={"flat_observation": True})


def to_control(action, spec):
    """Map [-1, 1] affinely onto the action_spec bounds (rounded as the wrapper does, so the two compare exactly)."""
    center, half_range = (spec.maximum + spec.minimum) / 2.0, (spec.maximum - spec.minimum) / 2.0
    clipped = np.clip(action.astype(np.float64), -1.0, 1.0)
    return clipped if np.all(center == 0.0) and np.all(half_range == 1.0) else clipped * half_range + center


def test_task_list_matches_installed_suite():
    assert DMC_TASKS == tuple(suite.ALL_TASKS)


def test_every_task_is_registered_with_our_entry_point():
    for domain, task in DMC_TASKS:
        spec = gym.spec(dmc_env_id(domain, task))
        assert spec.entry_point == "sb3_hmp.envs.dmc:DMCEnv"
        assert spec.kwargs == {"domain": domain, "task": task}
    assert dmc_env_id("cheetah", "run") == "sb3_hmp/dmc-cheetah-run-v0"


@pytest.mark.parametrize("domain, task", [("cartpole", "swingup"), ("walker", "walk"), ("quadruped", "run")])
def test_gymnasium_and_sb3_checkers_pass(domain, task):
    env = gym.make(dmc_env_id(domain, task)).unwrapped
    with warnings.catch_warnings():
        # The only warnings are about the unbounded observation Box, which is what dm_control specifies.
        warnings.filterwarnings("ignore", message=".*infinity.*")
        gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)


@pytest.mark.parametrize(
    "domain, task", [("cartpole", "swingup"), ("cheetah", "run"), ("walker", "walk"), ("quadruped", "run"), ("hopper", "hop")]
)
def test_observations_and_rewards_equal_dm_control_stepped_side_by_side(domain, task):
    seed = 7
    env = DMCEnv(domain, task)
    reference = reference_env(domain, task, seed)
    spec = reference.action_spec()
    observation, _ = env.reset(seed=seed)
    reference_step = reference.reset()
    assert observation.dtype == np.float32
    np.testing.assert_array_equal(observation, reference_step.observation["observations"].astype(np.float32))
    actions = np.random.default_rng(0).uniform(-1.2, 1.2, size=(60, *spec.shape)).astype(np.float32)
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        reference_step = reference.step(to_control(action, spec))
        np.testing.assert_array_equal(observation, reference_step.observation["observations"].astype(np.float32))
        assert reward == reference_step.reward
        assert not terminated and not truncated


def test_quadruped_actions_map_onto_its_asymmetric_bounds():
    env = DMCEnv("quadruped", "run")
    env.reset(seed=0)
    spec = env.dm_env.action_spec()
    assert np.any(spec.maximum != -spec.minimum), "quadruped is expected to have asymmetric bounds"
    for action, expected in [
        (1.0, spec.maximum),
        (-1.0, spec.minimum),
        (5.0, spec.maximum),
        (0.0, (spec.maximum + spec.minimum) / 2),
    ]:
        env.step(np.full(spec.shape, action, dtype=np.float32))
        np.testing.assert_allclose(env.dm_env.physics.data.ctrl, expected, rtol=0, atol=1e-12)


def test_time_limit_is_truncation_and_action_repeat_sums_rewards():
    time_limit = 0.1  # cartpole's control step is 0.01 s: 10 control steps
    env = DMCEnv("cartpole", "swingup", action_repeat=3, task_kwargs={"time_limit": time_limit})
    reference = reference_env("cartpole", "swingup", 3, time_limit=time_limit)
    env.reset(seed=3)
    reference.reset()
    outcomes = []
    for step in range(4):  # ceil(10 / 3) agent steps
        action = np.array([0.5 - 0.3 * step], dtype=np.float32)
        _, reward, terminated, truncated, _ = env.step(action)
        expected = 0.0
        for _ in range(3):
            reference_step = reference.step(action.astype(np.float64))
            expected += reference_step.reward
            if reference_step.last():
                break
        assert reward == pytest.approx(expected, abs=1e-12)
        outcomes.append((terminated, truncated))
    assert outcomes == [(False, False)] * 3 + [(False, True)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1, dtype=np.float32))


@pytest.mark.parametrize("action_repeat", [1, 4])
def test_whole_episodes_equal_dm_control_up_to_the_truncating_step(action_repeat):
    # step() runs dm_control's control loop itself: the default 1000-step limit must end both at the same step.
    env = DMCEnv("cartpole", "swingup", action_repeat=action_repeat)
    reference = reference_env("cartpole", "swingup", 11)
    env.reset(seed=11)
    reference.reset()
    actions = np.random.default_rng(1).uniform(-1.5, 1.5, size=(1000, 1)).astype(np.float32)
    reference_last = None
    for step, action in enumerate(actions, start=1):
        observation, reward, terminated, truncated, _ = env.step(action)
        expected = 0.0
        for _ in range(action_repeat):
            reference_step = reference.step(np.clip(action.astype(np.float64), -1.0, 1.0))
            expected += reference_step.reward
            if reference_step.last():
                reference_last = step
                break
        assert reward == pytest.approx(expected, rel=1e-12, abs=1e-12)
        np.testing.assert_array_equal(observation, reference_step.observation["observations"].astype(np.float32))
        assert not terminated
        assert truncated == (reference_last == step)
        if truncated:
            break
    assert reference_last == step == -(-1000 // action_repeat)


def test_task_failure_terminates_as_dm_control_discounts_it_to_zero():
    env = DMCEnv("lqr", "lqr_2_1")
    reference = reference_env("lqr", "lqr_2_1", 0)
    env.reset(seed=0)
    reference.reset()
    for dm_env in (env.dm_env, reference):
        dm_env.task._TERMINAL_TOL = np.inf  # LQR ends an episode once the state norm falls below this tolerance
    _, reward, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    reference_step = reference.step(np.zeros(env.action_space.shape))
    assert reference_step.last() and reference_step.discount == 0.0
    assert terminated and not truncated
    assert reward == reference_step.reward


def rollout(env, seed, n_steps=30):
    observations, rewards = [env.reset(seed=seed)[0]], []
    actions = np.random.default_rng(123).uniform(-1, 1, size=(n_steps, *env.action_space.shape)).astype(np.float32)
    for action in actions:
        observation, reward, *_ = env.step(action)
        observations.append(observation)
        rewards.append(reward)
    return np.array(observations), np.array(rewards)


def test_same_seed_and_actions_give_identical_rollouts():
    env = gym.make("sb3_hmp/dmc-walker-walk-v0")
    first, second, other = rollout(env, 5), rollout(env, 5), rollout(env, 6)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    assert not np.array_equal(first[0][0], other[0][0])


def test_pickled_env_rebuilds_with_same_configuration():
    env = DMCEnv("reacher", "hard", action_repeat=2, task_kwargs={"time_limit": 5.0})
    clone = pickle.loads(pickle.dumps(env))
    assert clone.action_repeat == 2 and clone.observation_space == env.observation_space
    np.testing.assert_array_equal(rollout(clone, 11)[0], rollout(env, 11)[0])


def _return_env(env):
    return env


def test_subproc_vec_env_runs_pickled_instances():
    envs = [DMCEnv("cartpole", "balance") for _ in range(2)]
    # functools.partial would do too; the point is that the env instance itself travels to the worker by pickling.
    vec_env = SubprocVecEnv([lambda env=env: _return_env(env) for env in envs], start_method="fork")
    try:
        vec_env.seed(4)
        observations = vec_env.reset()
        assert observations.shape == (2, 5) and observations.dtype == np.float32
        observations, rewards, dones, _ = vec_env.step(np.zeros((2, 1), dtype=np.float32))
        assert rewards.shape == (2,) and not dones.any()
    finally:
        vec_env.close()
    single = DMCEnv("cartpole", "balance")
    single.reset(seed=4)  # SB3 seeds worker i with seed + i
    np.testing.assert_array_equal(observations[0], single.step(np.zeros(1, dtype=np.float32))[0])


def test_rgb_array_render_is_a_non_blank_image():
    env = gym.make("sb3_hmp/dmc-cheetah-run-v0", render_mode="rgb_array", render_width=64, render_height=48)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 10, "a blank frame has no variation"
    assert DMCEnv("cheetah", "run").render() is None


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"domain": "cheeta", "task": "run"}, "domain"),
        ({"domain": "cheetah", "task": "walk"}, "task"),
        ({"domain": "cheetah", "task": "run", "action_repeat": 0}, "action_repeat"),
        ({"domain": "cheetah", "task": "run", "render_mode": "human"}, "render_mode"),
        ({"domain": "cheetah", "task": "run", "task_kwargs": {"random": 1}}, "reset\\(seed"),
        ({"domain": "cheetah", "task": "run", "task_kwargs": {"time_limt": 1}}, "time_limt"),
        ({"domain": "cheetah", "task": "run", "environment_kwargs": {"flat_observation": True}}, "flat_observation"),
    ],
)
def test_bad_arguments_raise_errors_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        DMCEnv(**kwargs)


def test_missing_dm_control_gives_import_error_naming_the_extra():
    script = (
        "import sys; sys.modules['dm_control'] = None\n"
        "import gymnasium as gym, sb3_hmp.envs\n"
        "try:\n"
        "    gym.make('sb3_hmp/dmc-cheetah-run-v0')\n"
        "except ImportError as error:\n"
        "    print(error)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert "pip install sb3_hmp[dmc]" in result.stdout
    assert sb3_hmp.envs.DMC_TASKS is DMC_TASKS
