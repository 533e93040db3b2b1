"""HMP behaves like an SB3 algorithm: predict, reproducibility, modes, callbacks, VecEnv wrappers, parameters, devices."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import (
    CallbackList,
    CheckpointCallback,
    EvalCallback,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import SubprocVecEnv, VecFrameStack, VecNormalize

from sb3_hmp import HMP
from sb3_hmp.hmp.policies import MlpPolicy

COMPONENTS = [{"type": family, "net_arch": [16]} for family in ("gaussian", "kumaraswamy", "categorical", "discrete_gaussian")]
TINY = dict(learning_starts=50, batch_size=4, sequence_length=4, n_action_samples=4, buffer_size=2000, seed=0)


def tiny_hmp(env="Pendulum-v1", **kwargs) -> HMP:
    policy_kwargs = dict(components=COMPONENTS, selector_net_arch=[8], critic_net_arch=[16])
    return HMP("MlpPolicy", env, policy_kwargs=policy_kwargs, **{**TINY, **kwargs})


def _parameters(model: HMP) -> dict[str, th.Tensor]:
    return {key: value.clone() for key, value in model.policy.state_dict().items()}


def test_predict_deterministic_is_repeatable_and_stochastic_explores():
    model = tiny_hmp(make_vec_env("Pendulum-v1", n_envs=3))
    obs = model.env.reset()
    first, state = model.predict(obs, deterministic=True)
    again, _ = model.predict(obs, deterministic=True)
    assert state is None and first.shape == (3, 1)
    np.testing.assert_array_equal(first, again)
    samples = np.stack([model.predict(obs, deterministic=False)[0] for _ in range(20)])
    assert samples.std(axis=0).min() > 0 and np.all(np.abs(samples) <= 2.0)
    single, _ = model.predict(obs[1], deterministic=True)  # one unbatched observation gives one unbatched action
    np.testing.assert_array_equal(single, first[1])


def test_same_seed_gives_identical_parameters_and_logged_losses(tmp_path):
    runs = []
    for name in ("first", "second"):
        model = tiny_hmp(make_vec_env("Pendulum-v1", env_kwargs=dict(max_episode_steps=50)))  # logs at every episode end
        model.set_logger(configure(str(tmp_path / name), ["csv"]))
        model.learn(150, log_interval=1)
        runs.append((model, (tmp_path / name / "progress.csv").read_text().splitlines()))
    (first, first_log), (second, second_log) = runs
    assert all(th.equal(a, b) for a, b in zip(_parameters(first).values(), _parameters(second).values(), strict=True))
    header = first_log[0].split(",")
    losses = [i for i, key in enumerate(header) if key in ("train/critic_loss", "train/policy_loss", "train/temperature")]
    assert len(losses) == 3 and len(first_log) == 1 + 3  # a header and one row per episode end
    for a, b in zip(first_log[1:], second_log[1:], strict=True):
        assert [a.split(",")[i] for i in losses] == [b.split(",")[i] for i in losses]
    other = tiny_hmp(seed=1)
    other.learn(150)
    assert any(not th.equal(a, b) for a, b in zip(_parameters(first).values(), _parameters(other).values(), strict=True))


def test_train_sets_training_mode_and_predict_sets_eval_mode():
    model = tiny_hmp()
    model.learn(60)
    model.policy.set_training_mode(False)
    model.train(gradient_steps=1, batch_size=4)
    assert model.policy.training and model.actor.training and model.critic.training
    model.predict(model.env.reset())
    assert not model.policy.training and not model.actor.training


def test_eval_callback_stops_on_reward_threshold_inside_a_callback_list(tmp_path):
    stop = StopTrainingOnRewardThreshold(reward_threshold=-1e9, verbose=0)  # any return beats it: stop at once
    evaluation = EvalCallback(
        make_vec_env("Pendulum-v1"),
        callback_on_new_best=stop,
        eval_freq=60,
        n_eval_episodes=1,
        log_path=str(tmp_path),
        best_model_save_path=str(tmp_path),
    )
    checkpoints = CheckpointCallback(save_freq=30, save_path=str(tmp_path / "ckpt"), save_replay_buffer=True)
    model = tiny_hmp()
    model.learn(10_000, callback=CallbackList([evaluation, checkpoints]))
    assert model.num_timesteps == 60
    assert (tmp_path / "best_model.zip").exists() and HMP.load(tmp_path / "best_model.zip").num_timesteps == 60
    assert sorted(path.name for path in (tmp_path / "ckpt").iterdir()) == [
        "rl_model_30_steps.zip",
        "rl_model_60_steps.zip",
        "rl_model_replay_buffer_30_steps.pkl",
        "rl_model_replay_buffer_60_steps.pkl",
    ]


def test_vecnormalize_is_saved_and_loaded_with_the_model(tmp_path):
    env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=2))
    model = tiny_hmp(env)
    model.learn(100)
    model.save(tmp_path / "model")
    env.save(str(tmp_path / "vecnormalize.pkl"))
    raw_obs = env.get_original_obs()

    loaded_env = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), make_vec_env("Pendulum-v1", n_envs=2))
    loaded = HMP.load(tmp_path / "model", env=loaded_env)
    assert loaded.get_vec_normalize_env() is loaded_env
    np.testing.assert_array_equal(loaded_env.obs_rms.mean, env.obs_rms.mean)
    expected, _ = model.predict(env.normalize_obs(raw_obs), deterministic=True)
    actual, _ = loaded.predict(loaded_env.normalize_obs(raw_obs), deterministic=True)
    np.testing.assert_array_equal(expected, actual)
    loaded.learn(60, reset_num_timesteps=False)
    assert loaded_env.obs_rms.count > env.obs_rms.count


def test_vecframestack_stacks_observations_for_the_policy():
    model = tiny_hmp(VecFrameStack(make_vec_env("Pendulum-v1", n_envs=2), n_stack=3))
    model.learn(80)
    assert model.observation_space.shape == (9,)
    assert model.replay_buffer.observations.shape[1:] == (2, 9)
    assert model._n_updates > 0


def test_subprocvecenv_trains():
    env = make_vec_env("Pendulum-v1", n_envs=2, vec_env_cls=SubprocVecEnv)
    try:
        model = tiny_hmp(env)
        model.learn(120)
        assert model.num_timesteps == 120 and model._n_updates > 0
        assert model.replay_buffer.n_stored() >= 25  # 2 envs, 2 steps squashed into each transition
    finally:
        env.close()


def test_another_number_of_envs_goes_through_load_as_in_sb3(tmp_path):
    model = tiny_hmp()
    model.learn(60)
    with pytest.raises(AssertionError, match=r"different from the number of environments in the model: \(2 != 1\)"):
        model.set_env(make_vec_env("Pendulum-v1", n_envs=2))
    model.set_env(make_vec_env("Pendulum-v1", n_envs=1))  # the same number is accepted
    model.save(tmp_path / "model")
    loaded = HMP.load(tmp_path / "model", env=make_vec_env("Pendulum-v1", n_envs=2))
    loaded.learn(120, reset_num_timesteps=False)
    assert loaded.n_envs == 2 and loaded.replay_buffer.n_envs == 2 and loaded.num_timesteps == 180


def test_get_and_set_parameters_from_a_dict_and_a_file(tmp_path):
    trained, fresh = tiny_hmp(), tiny_hmp(seed=1)
    trained.learn(100)
    trained.save(tmp_path / "trained")
    fresh.set_parameters(str(tmp_path / "trained.zip"))
    assert all(th.equal(a, b) for a, b in zip(_parameters(trained).values(), _parameters(fresh).values(), strict=True))
    parameters = trained.get_parameters()
    assert set(parameters) == {"policy", "actor.optimizer", "critic.optimizer", "duals", "dual_optimizer"}
    partial = {"duals": {key: value + 1.0 for key, value in parameters["duals"].items()}}
    fresh.set_parameters(partial, exact_match=False)
    assert th.equal(fresh.duals.log_temperature, trained.duals.log_temperature + 1.0)
    with pytest.raises(ValueError, match="Names of parameters do not match"):
        fresh.set_parameters(partial, exact_match=True)


def test_policy_alone_is_saved_and_loaded(tmp_path):
    model = tiny_hmp()
    model.learn(100)
    model.policy.save(tmp_path / "policy.pth")
    policy = MlpPolicy.load(tmp_path / "policy.pth")
    obs = model.env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], policy.predict(obs, deterministic=True)[0])
    assert policy.actor.component_specs == model.actor.component_specs


@pytest.mark.parametrize(
    "device",
    [
        "cpu",
        pytest.param("cuda", marks=pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device on this machine")),
    ],
)
def test_load_onto_a_device(tmp_path, device):
    model = tiny_hmp()
    model.learn(60)
    model.save(tmp_path / "model")
    loaded = HMP.load(tmp_path / "model", device=device, env=make_vec_env("Pendulum-v1"))
    assert loaded.device.type == device
    assert all(parameter.device.type == device for parameter in loaded.policy.parameters())
    assert loaded.duals.log_temperature.device.type == device and loaded.constraint_epsilons.device.type == device
    obs = model.env.reset()
    np.testing.assert_allclose(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0], rtol=1e-5
    )
    loaded.learn(60, reset_num_timesteps=False)
