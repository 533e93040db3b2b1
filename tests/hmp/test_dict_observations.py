"""MultiInputPolicy: HMP on Dict observations, with VecNormalize keys, save/load, checkpoints and exact resume."""

import random

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.torch_layers import CombinedExtractor
from stable_baselines3.common.vec_env import VecNormalize

from sb3_hmp import HMP
from sb3_hmp.common.buffers import DictRetraceReplayBuffer
from sb3_hmp.common.checkpoints import CrashSafeCheckpoint, load_checkpoint
from sb3_hmp.hmp.policies import MultiInputPolicy
from tests.float32 import assert_float32_close
from tests.hmp.toy_envs import GoalReachEnv

EPISODE_STEPS = 20
TINY = dict(learning_starts=40, batch_size=4, sequence_length=4, n_action_samples=4, buffer_size=2000, seed=0)
POLICY = dict(components="NC2", net_arch=[16], selector_net_arch=[8])


def make_env(n_envs: int = 1):
    return make_vec_env(GoalReachEnv, n_envs=n_envs, env_kwargs=dict(episode_length=EPISODE_STEPS), seed=0)


def dict_hmp(env, **kwargs) -> HMP:
    return HMP("MultiInputPolicy", env, policy_kwargs=POLICY, **{**TINY, **kwargs})


def _fixed_observations(n: int = 5) -> dict[str, np.ndarray]:
    env = GoalReachEnv()
    observations = [env.reset(seed=seed)[0] for seed in range(n)]
    return {key: np.stack([observation[key] for observation in observations]) for key in observations[0]}


def test_multi_input_policy_trains_on_dict_observations_and_predicts():
    model = dict_hmp(make_env(n_envs=2))
    model.learn(200)
    assert isinstance(model.policy, MultiInputPolicy) and isinstance(model.replay_buffer, DictRetraceReplayBuffer)
    for network in (model.actor, model.actor_target, model.critic, model.critic_target):
        assert isinstance(network.features_extractor, CombinedExtractor)
    assert model.actor.features_extractor is not model.critic.features_extractor
    buffer = model.replay_buffer
    assert {key: value.shape[1:] for key, value in buffer.observations.items()} == {
        "position": (2, 2),
        "goal": (2, 2),
        "grid": (2, 2, 3),
    }
    # 40 warm-up timesteps are 20 steps of the 2 envs, squashed into 10 rows with the uniform density; then the
    # policy's own log-probs.
    np.testing.assert_allclose(buffer.behaviour_log_probs[:10], -2 * np.log(2.0), rtol=1e-6)
    assert np.isfinite(buffer.behaviour_log_probs[10 : buffer.pos]).all()
    assert len(np.unique(buffer.behaviour_log_probs[10 : buffer.pos])) > 10
    assert model._n_updates > 0

    observations = _fixed_observations()
    actions, _ = model.predict(observations, deterministic=True)
    assert actions.shape == (5, 2) and np.all(np.abs(actions) <= 1.0)
    single, _ = model.predict({key: value[2] for key, value in observations.items()}, deterministic=True)
    np.testing.assert_allclose(single, actions[2], rtol=1e-6)


def test_vecnormalize_normalizes_only_the_chosen_keys_and_round_trips(tmp_path):
    env = VecNormalize(make_env(n_envs=2), norm_obs_keys=["position", "grid"], norm_reward=False)
    model = dict_hmp(env)
    model.learn(120)
    assert set(env.obs_rms) == {"position", "grid"}

    np.random.seed(3)
    normalized = model.replay_buffer.sample_sequences(8, 4, env=env)
    np.random.seed(3)
    raw = model.replay_buffer.sample_sequences(8, 4)
    th.testing.assert_close(normalized.observations["goal"], raw.observations["goal"])
    rms = env.obs_rms["position"]
    by_hand = np.clip((raw.observations["position"].numpy() - rms.mean) / np.sqrt(rms.var + env.epsilon), -10, 10)
    np.testing.assert_allclose(normalized.observations["position"].numpy(), by_hand, rtol=1e-5, atol=1e-6)

    model.save(tmp_path / "model")
    env.save(str(tmp_path / "vecnormalize.pkl"))
    loaded_env = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), make_env(n_envs=2))
    loaded = HMP.load(tmp_path / "model", env=loaded_env)
    observations = _fixed_observations()
    expected, _ = model.predict(env.normalize_obs(observations), deterministic=True)
    actual, _ = loaded.predict(loaded_env.normalize_obs(observations), deterministic=True)
    assert_float32_close(actual, expected)
    loaded.learn(40, reset_num_timesteps=False)
    assert loaded.num_timesteps == 160


def test_save_load_with_and_without_env_and_replay_buffer(tmp_path):
    model = dict_hmp(make_env())
    model.learn(100)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    observations = _fixed_observations()
    expected, _ = model.predict(observations, deterministic=True)

    without_env = HMP.load(tmp_path / "model")
    assert without_env.get_env() is None
    assert_float32_close(without_env.predict(observations, deterministic=True)[0], expected)

    with_env = HMP.load(tmp_path / "model", env=make_env())
    with_env.load_replay_buffer(tmp_path / "buffer.pkl")
    for key in ("position", "goal", "grid"):
        np.testing.assert_array_equal(with_env.replay_buffer.observations[key], model.replay_buffer.observations[key])
    np.testing.assert_array_equal(with_env.replay_buffer.behaviour_log_probs, model.replay_buffer.behaviour_log_probs)
    with_env.learn(40, reset_num_timesteps=False)
    assert with_env.num_timesteps == 140 and with_env._n_updates > model._n_updates


@pytest.mark.parametrize("normalize", [False, True], ids=["plain", "vecnormalize"])
def test_interrupted_run_resumes_exactly_from_a_checkpoint(tmp_path, normalize):
    def fresh_model():
        env = make_env()
        return dict_hmp(VecNormalize(env, norm_obs_keys=["position"]) if normalize else env)

    uninterrupted = fresh_model()
    uninterrupted.learn(3 * EPISODE_STEPS, callback=CrashSafeCheckpoint(EPISODE_STEPS, tmp_path / "a"))
    interrupted = fresh_model()
    interrupted.learn(2 * EPISODE_STEPS, callback=CrashSafeCheckpoint(EPISODE_STEPS, tmp_path / "b"))
    del interrupted
    random.random(), np.random.rand(), th.rand(1)  # what happens between a crash and a resume

    resumed = load_checkpoint(HMP, tmp_path / "b", make_env())
    assert isinstance(resumed.replay_buffer, DictRetraceReplayBuffer)
    assert resumed.num_timesteps == 2 * EPISODE_STEPS
    resumed.learn(EPISODE_STEPS, reset_num_timesteps=False)

    assert resumed._n_updates == uninterrupted._n_updates > 0
    first, second = uninterrupted.policy.state_dict(), resumed.policy.state_dict()
    assert all(th.equal(first[key], second[key]) for key in first)
    for key in ("position", "goal", "grid"):
        np.testing.assert_array_equal(resumed.replay_buffer.observations[key], uninterrupted.replay_buffer.observations[key])
    if normalize:
        np.testing.assert_array_equal(
            resumed.get_vec_normalize_env().obs_rms["position"].mean,
            uninterrupted.get_vec_normalize_env().obs_rms["position"].mean,
        )
