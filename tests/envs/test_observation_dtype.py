"""Every ``sb3_hmp`` environment family observes in float32, the dtype SB3's networks use."""

import importlib.util

import gymnasium as gym
import numpy as np
import pytest

import sb3_hmp.envs  # noqa: F401  (registers the ids)

# One or two tasks per family; the families are read from the registry so that a new one cannot go untested.
FAMILY_ENVS = {
    "dmc": ["sb3_hmp/dmc-cartpole-swingup-v0", "sb3_hmp/dmc-quadruped-run-v0"],
    "anymal": ["sb3_hmp/anymal-walk-v0", "sb3_hmp/anymal-run-v0"],
    "metaworld": ["sb3_hmp/metaworld-reach-v3", "sb3_hmp/metaworld-pick-place-fixed-v3"],
}
OPTIONAL_DEPENDENCY = {"dmc": "dm_control", "metaworld": "metaworld"}


def family_of(env_id: str) -> str:
    return env_id.removeprefix("sb3_hmp/").split("-", 1)[0]


def test_every_registered_family_is_covered():
    registered = {family_of(env_id) for env_id in gym.registry if env_id.startswith("sb3_hmp/")}
    assert registered == set(FAMILY_ENVS)


def assert_float32_inside(observation, space):
    assert isinstance(observation, np.ndarray) and observation.dtype == np.float32
    assert space.contains(observation)


@pytest.mark.parametrize("env_id", [env_id for env_ids in FAMILY_ENVS.values() for env_id in env_ids])
def test_observations_are_float32_and_inside_the_space(env_id):
    dependency = OPTIONAL_DEPENDENCY.get(family_of(env_id))
    if dependency is not None and importlib.util.find_spec(dependency) is None:
        pytest.skip(f"{dependency} is not installed")
    env = gym.make(env_id)
    space = env.observation_space
    assert isinstance(space, gym.spaces.Box) and space.dtype == np.float32
    assert space.low.dtype == space.high.dtype == np.float32
    observation, _ = env.reset(seed=0)
    assert_float32_inside(observation, space)
    env.action_space.seed(0)
    for _ in range(10):
        observation, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert_float32_inside(observation, space)
        if terminated or truncated:
            observation, _ = env.reset()
            assert_float32_inside(observation, space)
    env.close()


def test_metaworld_observations_are_its_float64_ones_rounded():
    pytest.importorskip("metaworld")
    from sb3_hmp.envs.metaworld import make_metaworld_env

    # Two envs with the same seed stay identical; one is stepped through our wrapper, the other underneath it.
    env, twin = make_metaworld_env("push-v3"), make_metaworld_env("push-v3")
    env.reset(seed=3)
    twin.reset(seed=3)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, size=(20, 4)).astype(np.float32)
    for action in actions:
        observation, reward, terminated, truncated, info = env.step(action)
        raw_observation, raw_reward, raw_terminated, raw_truncated, raw_info = twin.env.step(action)
        assert raw_observation.dtype == np.float64
        np.testing.assert_array_equal(observation, raw_observation.astype(np.float32))
        assert (reward, terminated, truncated) == (raw_reward, raw_terminated, raw_truncated)
        assert info == {**raw_info, "is_success": bool(raw_info["success"])}
