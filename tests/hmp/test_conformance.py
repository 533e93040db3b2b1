"""HMP behaves like an SB3 algorithm: predict, reproducibility, modes, callbacks, VecEnv wrappers, parameters, devices."""

import tempfile
from copy import deepcopy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
    EveryNTimesteps,
    LogEveryNTimesteps,
    StopTrainingOnMaxEpisodes,
    StopTrainingOnNoModelImprovement,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import IdentityEnvBox
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import HParam, configure
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecFrameStack, VecNormalize

from sb3_hmp import HMP
from sb3_hmp.hmp.policies import MlpPolicy
from tests.float32 import assert_float32_close
from tests.hmp.toy_envs import GoalReachEnv, ImageEnv, TinyCNN

COMPONENTS = [{"type": family, "net_arch": [16]} for family in ("gaussian", "kumaraswamy", "categorical", "discrete_gaussian")]
# One gradient step per env step (the class default takes two): these tests check behaviour, not learning.
TINY = dict(
    learning_starts=50, batch_size=4, sequence_length=4, n_action_samples=4, buffer_size=2000, gradient_steps=1, seed=0
)


def tiny_hmp(env="Pendulum-v1", **kwargs) -> HMP:
    policy_kwargs = dict(components=COMPONENTS, selector_net_arch=[8], critic_net_arch=[16], **kwargs.pop("policy_kwargs", {}))
    return HMP("MlpPolicy", env, policy_kwargs=policy_kwargs, **{**TINY, **kwargs})


BOX_SPACE_FLOAT32 = spaces.Box(-1, 1, shape=(2,), dtype=np.float32)
BOX_SPACE_FLOAT64 = spaces.Box(-1, 1, shape=(2,), dtype=np.float64)


class _DummyEnv(gym.Env):
    """Random observations of any space, zero reward; remembers the last action it was given."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space
        self.last_action = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        self.last_action = np.asarray(action)
        return self.observation_space.sample(), 0.0, False, False, {}


class FlattenBatchNormDropoutExtractor(BaseFeaturesExtractor):
    """Flatten, then batch norm and dropout: features whose output depends on the training mode."""

    def __init__(self, observation_space: spaces.Space) -> None:
        super().__init__(observation_space, get_flattened_obs_dim(observation_space))
        self.batch_norm = th.nn.BatchNorm1d(self.features_dim)
        self.dropout = th.nn.Dropout(0.5)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.dropout(self.batch_norm(observations.flatten(1)))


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
    assert_float32_close(actual, expected)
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
    assert_float32_close(policy.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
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


# ---------------------------------------------------------------------------------------------------------------------
# The cases SB3's own test files run with SAC, on HMP (docs/reliability.md lists each with its SB3 test and ours).
# ---------------------------------------------------------------------------------------------------------------------


def _tiny_policy(**policy_kwargs) -> dict:
    return dict(components="NC2", selector_net_arch=[8], critic_net_arch=[16], **policy_kwargs)


def test_set_parameters_rejects_bad_dicts_and_save_load_keeps_parameters_on_every_device(tmp_path):
    model = tiny_hmp(IdentityEnvBox(-10, 10))
    model.learn(100)
    original = deepcopy(model.get_parameters())
    with pytest.raises(ValueError, match="not_an_object"):
        model.set_parameters({**original, "not_an_object": {}}, exact_match=False)
    with pytest.raises(ValueError):
        model.set_parameters({key: original[key] for key in list(original)[:-1]}, exact_match=True)
    missing_tensor = {name: dict(list(state.items())[:-1]) for name, state in original.items()}
    with pytest.raises(RuntimeError):
        model.set_parameters(missing_tensor, exact_match=True)
    randomized = {
        "policy": {name: th.rand_like(value) for name, value in list(original["policy"].items())[:-1]},
        "duals": {name: th.rand_like(value) for name, value in original["duals"].items()},
    }
    model.set_parameters(randomized, exact_match=False)
    policy = model.policy.state_dict()
    last = list(original["policy"])[-1]
    assert th.equal(policy[last], original["policy"][last])
    assert all(not th.equal(policy[name], original["policy"][name]) for name in randomized["policy"])

    observations = np.linspace(-10, 10, 7, dtype=np.float32).reshape(-1, 1)
    expected, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "model.zip")
    devices = ["auto", "cpu"] + (["cuda"] if th.cuda.is_available() else [])
    for device in devices:
        loaded = HMP.load(tmp_path / "model.zip", env=DummyVecEnv([lambda: IdentityEnvBox(-10, 10)]), device=device)
        assert loaded.device.type == get_device(device).type
        for name, value in loaded.policy.state_dict().items():
            assert value.device.type == loaded.device.type and th.equal(value.cpu(), policy[name].cpu()), name
        np.testing.assert_allclose(loaded.predict(observations, deterministic=True)[0], expected, rtol=1e-5)
        loaded.learn(60)


def test_set_env_force_reset_and_the_timestep_count(tmp_path):
    def env():
        return IdentityEnvBox(-10, 10)

    model = tiny_hmp(DummyVecEnv([env]), train_freq=4)
    model.learn(64)
    model.set_env(DummyVecEnv([env]), force_reset=True)
    assert model._last_obs is None
    model.learn(64, reset_num_timesteps=True)
    assert model.num_timesteps == 64
    model.set_env(env())  # wrapped into a VecEnv
    model.learn(64)
    with pytest.raises(AssertionError):
        model.set_env(DummyVecEnv([env, env]))
    model.set_env(model.get_env(), force_reset=False)
    assert model._last_obs is not None
    model.learn(64, reset_num_timesteps=False)
    assert model.num_timesteps == 128

    current = model.get_env()
    model.save(tmp_path / "model.zip")
    kept = HMP.load(tmp_path / "model.zip", env=current, force_reset=False)
    assert kept._last_obs is not None
    kept.learn(64, reset_num_timesteps=False)
    assert kept.num_timesteps == 192
    reset = HMP.load(tmp_path / "model.zip", env=env(), force_reset=True)
    assert reset._last_obs is None
    reset.learn(64, reset_num_timesteps=False)
    assert reset.num_timesteps == 192
    HMP.load(tmp_path / "model.zip", env=DummyVecEnv([env, env])).learn(64)


def test_save_excludes_and_includes_parameters_and_load_takes_custom_objects(tmp_path):
    model = tiny_hmp(verbose=2)
    model.save(tmp_path / "model", exclude=["verbose"])
    assert HMP.load(tmp_path / "model.zip").verbose == 0
    model.save(tmp_path / "model", exclude=["verbose"], include=["verbose"])
    loaded = HMP.load(tmp_path / "model.zip", custom_objects=dict(learning_rate=2e-5, dummy=1.0), print_system_info=True)
    assert loaded.verbose == 2 and loaded.learning_rate == 2e-5 and not hasattr(loaded, "dummy")


def test_duals_are_restored_and_still_optimized_after_load(tmp_path):
    # SB3's test_save_load_pytorch_var checks SAC's entropy coefficient; HMP's learned scalars are its duals.
    model = tiny_hmp()
    model.learn(100)
    model.save(tmp_path / "model")
    before = {name: value.clone() for name, value in model.duals.state_dict().items()}
    loaded = HMP.load(tmp_path / "model", env=model.get_env())
    assert all(th.equal(loaded.duals.state_dict()[name], value) for name, value in before.items())
    loaded.learn(60)
    assert not th.equal(loaded.duals.log_temperature, before["log_temperature"])


def test_replay_buffer_round_trips_on_devices_and_extends(tmp_path):
    model = tiny_hmp(IdentityEnvBox(-10, 10), buffer_size=1000, learning_starts=200)
    model.learn(300)
    old = deepcopy(model.replay_buffer)
    path = tmp_path / "logs" / "replay_buffer.pkl"
    path.parent.mkdir(parents=True)
    model.save_replay_buffer(path)
    model.replay_buffer = None
    for device in ["cpu"] + (["cuda"] if th.cuda.is_available() else []):
        model.device = th.device(device)
        model.load_replay_buffer(path)
        assert model.replay_buffer.device.type == device
    for name in ("observations", "actions", "rewards", "dones", "timeouts", "discounts", "behaviour_log_probs"):
        np.testing.assert_array_equal(getattr(model.replay_buffer, name), getattr(old, name))
    infos = [[{"TimeLimit.truncated": truncated}] for truncated in old.timeouts]
    stored = model.replay_buffer.n_stored()
    model.replay_buffer.extend(old.observations, old.observations, old.actions, old.rewards, old.dones, infos)
    # 1000 more env steps, squashed two by two (the episode ends fall on the second step of a pair).
    assert stored == 150 and model.replay_buffer.n_stored() == stored + 500
    assert np.isnan(model.replay_buffer.behaviour_log_probs[stored : stored + 500]).all()  # no recorded density


def test_several_learn_calls_give_no_warning(recwarn):
    model = tiny_hmp(IdentityEnvBox(-10, 10), buffer_size=100, learning_starts=10, optimize_memory_usage=False)
    model.learn(60)
    model.learn(60, reset_num_timesteps=False)
    model.learn(60)
    assert [str(warning.message) for warning in recwarn] == []


@pytest.mark.filterwarnings("error")
def test_replay_buffer_files_are_closed_and_file_objects_left_open(tmp_path):
    model = tiny_hmp(buffer_size=200)
    for path in (tmp_path / "replay", str(tmp_path / "replay")):
        model.save_replay_buffer(path)
        model.load_replay_buffer(path)
    with tempfile.TemporaryFile() as file:
        model.save_replay_buffer(file)
        file.seek(0)
        model.load_replay_buffer(file)
        assert not file.closed


@pytest.mark.parametrize("env_class", [IdentityEnvBox, ImageEnv])
def test_policy_with_random_parameters_is_saved_and_loaded_alone(tmp_path, env_class):
    policy_kwargs = _tiny_policy(**({"features_extractor_class": TinyCNN} if env_class is ImageEnv else {}))
    model = HMP("MlpPolicy", DummyVecEnv([env_class]), policy_kwargs=policy_kwargs, **{**TINY, "buffer_size": 250})
    model.learn(100)
    env = model.get_env()
    env.reset()
    observations = np.concatenate([env.step(np.array([env.action_space.sample()]))[0] for _ in range(10)])
    random_parameters = {name: th.rand_like(value) for name, value in model.policy.state_dict().items()}
    model.policy.load_state_dict(random_parameters)
    expected, _ = model.policy.predict(observations, deterministic=True)
    model.policy.save(tmp_path / "policy.pkl")
    policy = type(model.policy).load(tmp_path / "policy.pkl")
    for name, value in policy.state_dict().items():
        assert th.equal(value, random_parameters[name]), name
    np.testing.assert_allclose(policy.predict(observations, deterministic=True)[0], expected, rtol=1e-5)


def test_a_gym_env_is_wrapped_and_predict_takes_single_and_batched_observations():
    model = tiny_hmp(gym.make("Pendulum-v1"), device="cpu")
    model.learn(60)
    assert model.policy.device.type == "cpu" and isinstance(model.get_env(), DummyVecEnv)
    env = gym.make("Pendulum-v1")
    action, _ = model.predict(env.reset(seed=0)[0])
    assert isinstance(action, np.ndarray) and action.shape == env.action_space.shape and env.action_space.contains(action)
    vec_env = DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2)
    actions, _ = model.predict(vec_env.reset())
    assert actions.shape == (2, 1)


class _SubclassedBox(spaces.Box):
    pass


class _SubclassedSpaceEnv(gym.Env):
    def __init__(self) -> None:
        self.observation_space = _SubclassedBox(-1, 1, shape=(2,), dtype=np.float32)
        self.action_space = _SubclassedBox(-1, 1, shape=(2,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, bool(np.random.rand() > 0.5), False, {}


def test_subclassed_box_spaces_train_and_predict():
    env = _SubclassedSpaceEnv()
    model = HMP("MlpPolicy", env, policy_kwargs=_tiny_policy(net_arch=[32]), **TINY)
    model.learn(100)
    action, _ = model.predict(env.reset()[0])
    env.step(action)
    assert env.action_space.contains(action)


@pytest.mark.parametrize("n_critics", [1, 3])
def test_n_critics_train(n_critics):
    model = HMP(
        "MlpPolicy",
        "Pendulum-v1",
        policy_kwargs=dict(net_arch=[64, 64], n_critics=n_critics, components="NC2", selector_net_arch=[8]),
        **{**TINY, "learning_starts": 100, "buffer_size": 250},
    )
    model.learn(200)
    assert len(model.critic.q_networks) == n_critics and model._n_updates > 0


@pytest.mark.parametrize("train_freq", [4, (4, "step"), (1, "episode")])
def test_train_freq_survives_save_and_load(tmp_path, train_freq):
    env = make_vec_env("Pendulum-v1", env_kwargs=dict(max_episode_steps=50))
    model = tiny_hmp(env, train_freq=train_freq, learning_starts=40)
    model.learn(150)
    frequency = model.train_freq
    model.save(tmp_path / "model.zip")
    loaded = HMP.load(tmp_path / "model.zip", env=env)
    assert loaded.train_freq == frequency
    loaded.learn(150)
    HMP.load(tmp_path / "model.zip", train_freq=train_freq, env=env).learn(150)


@pytest.mark.parametrize("train_freq", ["4", ("1", "episode"), "non_sense", (1, "close")])
def test_bad_train_freq_is_rejected(train_freq):
    with pytest.raises(ValueError, match="train_freq must be a positive integer or"):
        tiny_hmp(train_freq=train_freq)


def test_several_envs_with_time_limits_and_gradient_steps_minus_one():
    env = make_vec_env(lambda: gym.wrappers.TimeLimit(gym.make("Pendulum-v1"), 50), n_envs=2)
    model = tiny_hmp(env, train_freq=5, learning_starts=100)
    model.learn(150)
    assert model._n_updates > 0
    model = tiny_hmp(env, learning_starts=0, train_freq=3, gradient_steps=-1)
    model.learn(3)
    # As many gradient steps as env steps collected: 3 per env.
    assert model.logger.name_to_value["train/n_updates"] == 3 * env.num_envs


def test_callbacks_of_sb3_see_the_locals_and_count_like_the_model(tmp_path):
    env = VecNormalize(make_vec_env("Pendulum-v1"))
    model = tiny_hmp(env)
    checkpoint = CheckpointCallback(save_freq=100, save_path=str(tmp_path), save_replay_buffer=True, save_vecnormalize=True)
    evaluation = EvalCallback(
        VecNormalize(make_vec_env("Pendulum-v1"), training=False),
        callback_on_new_best=StopTrainingOnRewardThreshold(reward_threshold=-1e9),
        callback_after_eval=StopTrainingOnNoModelImprovement(max_no_improvement_evals=1000, min_evals=5),
        best_model_save_path=str(tmp_path),
        log_path=str(tmp_path),
        eval_freq=1000,
        n_eval_episodes=1,
        warn=False,
    )
    on_event = CheckpointCallback(save_freq=1, save_path=str(tmp_path), name_prefix="event")
    every_n = EveryNTimesteps(n_steps=100, callback=on_event)
    log_every = LogEveryNTimesteps(n_steps=50)
    max_episodes = StopTrainingOnMaxEpisodes(max_episodes=100)
    callback = CallbackList([checkpoint, evaluation, every_n, log_every, max_episodes])
    model.learn(200, callback=callback)
    np.testing.assert_allclose(env.unnormalize_obs(callback.locals["new_obs"]), env.get_original_obs(), rtol=1e-5, atol=1e-6)
    for child in (checkpoint, every_n, on_event):
        assert child.locals["new_obs"] is callback.locals["new_obs"]
    assert every_n.num_timesteps == every_n.n_calls == model.num_timesteps == 200
    for name in ("rl_model_200_steps.zip", "rl_model_replay_buffer_200_steps.pkl", "rl_model_vecnormalize_200_steps.pkl"):
        assert (tmp_path / name).exists(), name
    assert (tmp_path / "event_200_steps.zip").exists()
    model.learn(60, callback=None)
    model.learn(60, callback=[checkpoint, evaluation])
    calls = []
    model.learn(60, callback=lambda _locals, _globals: calls.append(1) is None)
    assert len(calls) == 60


def test_training_updates_batch_norm_and_the_targets_get_its_statistics_at_each_copy():
    model = tiny_hmp(
        learning_starts=0,
        target_update_interval=1000,
        policy_kwargs=dict(features_extractor_class=FlattenBatchNormDropoutExtractor, net_arch=[16, 16]),
    )

    def statistics(network):
        batch_norm = network.features_extractor.batch_norm
        return batch_norm.bias.clone(), batch_norm.running_mean.clone()

    networks = ("actor", "critic", "actor_target", "critic_target")
    before = {name: statistics(getattr(model, name)) for name in networks}
    model.learn(100)
    after = {name: statistics(getattr(model, name)) for name in networks}
    for name in ("actor", "critic"):
        assert not th.allclose(before[name][0], after[name][0]) and not th.allclose(before[name][1], after[name][1])
    for name in ("actor_target", "critic_target"):  # no copy yet, and targets never train nor update statistics
        assert th.equal(before[name][0], after[name][0]) and th.equal(before[name][1], after[name][1])
    for online, target in (("actor", "actor_target"), ("critic", "critic_target")):
        HMP._copy_to_target(getattr(model, online), getattr(model, target))
        copied, source = statistics(getattr(model, target)), statistics(getattr(model, online))
        assert th.equal(copied[0], source[0]) and th.equal(copied[1], source[1])


def test_collecting_without_gradient_steps_leaves_batch_norm_unchanged():
    model = tiny_hmp(
        learning_starts=10,
        gradient_steps=0,
        policy_kwargs=dict(features_extractor_class=FlattenBatchNormDropoutExtractor, net_arch=[16, 16]),
    )
    before = [tensor.clone() for tensor in model.policy.state_dict().values()]
    model.learn(100)
    assert all(th.equal(a, b) for a, b in zip(before, model.policy.state_dict().values(), strict=True))


def test_predict_with_dropout_and_batch_norm_is_repeatable_and_changes_no_statistics():
    model = tiny_hmp(
        learning_starts=0, policy_kwargs=dict(features_extractor_class=FlattenBatchNormDropoutExtractor, net_arch=[16, 16])
    )
    before = [tensor.clone() for tensor in model.policy.state_dict().values()]
    observation = model.get_env().reset()
    first, _ = model.predict(observation, deterministic=True)
    for _ in range(5):
        assert_float32_close(model.predict(observation, deterministic=True)[0], first)
    assert all(th.equal(a, b) for a, b in zip(before, model.policy.state_dict().values(), strict=True))


@pytest.mark.parametrize(
    "observation_space",
    [spaces.MultiDiscrete([4, 3]), spaces.MultiBinary(8), spaces.MultiBinary((3, 2))],
    ids=["multidiscrete", "multibinary", "multibinary_2d"],
)
def test_multidiscrete_and_multibinary_observations(observation_space):
    env = gym.wrappers.TimeLimit(_DummyEnv(observation_space, BOX_SPACE_FLOAT32), max_episode_steps=100)
    model = HMP("MlpPolicy", env, gamma=0.5, policy_kwargs=_tiny_policy(net_arch=[64]), **TINY)
    model.learn(200)
    assert model._n_updates > 0
    evaluate_policy(model, env, n_eval_episodes=2, warn=False)


def test_multidimensional_action_box():
    env = _DummyEnv(BOX_SPACE_FLOAT32, spaces.Box(-1, 1, shape=(2, 2), dtype=np.float32))
    model = HMP("MlpPolicy", env, policy_kwargs=_tiny_policy(), **{**TINY, "learning_starts": 2, "train_freq": 32})
    model.learn(64)
    assert model._n_updates > 0 and env.last_action.shape == (2, 2)
    action, _ = model.predict(env.reset()[0])
    assert action.shape == (2, 2) and env.action_space.contains(action)


@pytest.mark.parametrize("action_space", [BOX_SPACE_FLOAT32, BOX_SPACE_FLOAT64], ids=["act32", "act64"])
@pytest.mark.parametrize(
    "observation_space",
    [
        BOX_SPACE_FLOAT32,
        BOX_SPACE_FLOAT64,
        spaces.Dict({"a": BOX_SPACE_FLOAT32, "b": BOX_SPACE_FLOAT32}),
        spaces.Dict({"a": BOX_SPACE_FLOAT32, "b": BOX_SPACE_FLOAT64}),
    ],
    ids=["obs32", "obs64", "dict32", "dict_mixed"],
)
def test_float64_spaces_give_actions_of_the_action_dtype(observation_space, action_space):
    env = gym.wrappers.TimeLimit(_DummyEnv(observation_space, action_space), max_episode_steps=200)
    policy = "MultiInputPolicy" if isinstance(observation_space, spaces.Dict) else "MlpPolicy"
    model = HMP(policy, env, policy_kwargs=_tiny_policy(net_arch=[12]), **{**TINY, "learning_starts": 60})
    model.learn(64)
    action, _ = model.predict(env.reset()[0], deterministic=False)
    assert action.dtype == env.action_space.dtype


@pytest.mark.parametrize("make_env", ["Pendulum-v1", "dict"])
def test_vecnormalize_follows_set_env(make_env):
    def env(training=True):
        maker = (lambda: GoalReachEnv()) if make_env == "dict" else make_env
        return VecNormalize(make_vec_env(maker), training=training, norm_obs=True, norm_reward=training, clip_obs=10.0)

    train_env, eval_env = env(), env(training=False)
    policy = "MultiInputPolicy" if make_env == "dict" else "MlpPolicy"
    model = HMP(policy, train_env, policy_kwargs=_tiny_policy(net_arch=[64]), **{**TINY, "learning_starts": 100})
    assert model.get_vec_normalize_env() is train_env
    model.set_env(eval_env)
    assert model.get_vec_normalize_env() is eval_env
    model.learn(10)
    model.set_env(train_env)
    model.learn(150)
    assert isinstance(model.get_vec_normalize_env(), VecNormalize) and model._n_updates > 0


@pytest.mark.parametrize("net_arch", [[], [4], [4, 4], dict(qf=[8], pi=[8, 4])], ids=str)
def test_custom_net_arch_trains(net_arch):
    # The widths themselves are checked in test_policy_kwargs.py; here every architecture takes gradient steps.
    model = tiny_hmp(policy_kwargs=dict(net_arch=net_arch), learning_starts=100)
    before = [parameter.detach().clone() for parameter in (*model.actor.parameters(), *model.critic.parameters())]
    model.learn(200)
    after = [*model.actor.parameters(), *model.critic.parameters()]
    assert model._n_updates > 0
    assert all(th.isfinite(parameter).all() for parameter in after)
    assert sum(not th.equal(old, new) for old, new in zip(before, after, strict=True)) > len(before) // 2


@pytest.mark.parametrize("optimizer_kwargs", [None, dict(weight_decay=0.0)], ids=["default", "weight_decay"])
def test_custom_optimizer_trains(optimizer_kwargs):
    policy_kwargs = _tiny_policy(optimizer_class=th.optim.AdamW, optimizer_kwargs=optimizer_kwargs, net_arch=[32])
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=policy_kwargs, **{**TINY, "learning_starts": 100})
    model.learn(200)
    assert isinstance(model.actor.optimizer, th.optim.AdamW) and isinstance(model.critic.optimizer, th.optim.AdamW)


def test_same_seed_gives_the_same_actions_and_rewards_after_training():
    results = []
    for _ in range(2):
        model = tiny_hmp(train_freq=4, learning_starts=100, policy_kwargs=dict(net_arch=[64]))
        model.learn(300)
        env = model.get_env()
        observation = env.reset()
        actions, rewards = [], []
        for _ in range(50):
            action, _ = model.predict(observation, deterministic=False)
            observation, reward, _, _ = env.step(action)
            actions.append(action)
            rewards.append(reward)
        results.append((np.concatenate(actions), np.concatenate(rewards)))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])


class _HParamCallback(BaseCallback):
    def _on_training_start(self) -> None:
        hparams = {"algorithm": type(self.model).__name__, "gamma": self.model.gamma}
        self.logger.record("hparams", HParam(hparams, {"rollout/ep_len_mean": 0}), exclude=("stdout", "log", "json", "csv"))

    def _on_step(self) -> bool:
        return True


def test_tensorboard_runs_are_numbered_like_sb3(tmp_path):
    pytest.importorskip("tensorboard")
    model = tiny_hmp(train_freq=2, tensorboard_log=str(tmp_path), verbose=1)
    model.learn(100, callback=_HParamCallback())
    model.learn(100, reset_num_timesteps=False)
    assert (tmp_path / "HMP_1").is_dir() and not (tmp_path / "HMP_2").is_dir()
    assert any(path.name.startswith("events.out.tfevents") for path in (tmp_path / "HMP_1").iterdir())
    model.learn(100, tb_log_name="runs")
    model.learn(100, tb_log_name="runs")
    assert (tmp_path / "runs_1").is_dir() and (tmp_path / "runs_2").is_dir()
