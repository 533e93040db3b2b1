import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3 import A2C
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike
from torch import nn
from torch.nn.utils import parameters_to_vector

from sb3_hmp.hoof import HOOF_A2C
from sb3_hmp.hoof.hoof_a2c import clone_optimizer_state
from tests.float32 import assert_float32_close

TF_RMSPROP = dict(optimizer_class=RMSpropTFLike, optimizer_kwargs=dict(alpha=0.99, eps=1e-5, weight_decay=0))
OPTIMIZERS = {
    "RMSpropTFLike": TF_RMSPROP,
    "RMSprop": dict(optimizer_class=th.optim.RMSprop, optimizer_kwargs=dict(alpha=0.99, eps=1e-5)),
    "Adam": dict(optimizer_class=th.optim.Adam, optimizer_kwargs=dict(eps=1e-5)),
    "SGD-momentum": dict(optimizer_class=th.optim.SGD, optimizer_kwargs=dict(momentum=0.9)),
}


@pytest.mark.parametrize("optimizer_name", list(OPTIMIZERS))
def test_optimizer_step_at_rate_alpha_is_alpha_times_the_unit_step(optimizer_name):
    th.manual_seed(0)
    network = nn.Sequential(nn.Linear(3, 8), nn.Tanh(), nn.Linear(8, 2))
    settings = OPTIMIZERS[optimizer_name]
    optimizer = settings["optimizer_class"](network.parameters(), lr=1.0, **settings["optimizer_kwargs"])
    inputs, targets = th.randn(16, 3), th.randn(16, 2)

    def clipped_step(learning_rate: float) -> None:
        for group in optimizer.param_groups:
            group["lr"] = learning_rate
        optimizer.zero_grad()
        nn.functional.mse_loss(network(inputs), targets).backward()
        th.nn.utils.clip_grad_norm_(network.parameters(), 0.5)
        optimizer.step()

    for _ in range(3):  # non-trivial optimizer state (moments, momentum)
        clipped_step(1e-3)
    start_parameters = parameters_to_vector(network.parameters()).detach().clone()
    start_network, start_state = copy.deepcopy(network.state_dict()), clone_optimizer_state(optimizer.state_dict())
    clipped_step(1.0)
    unit_step = parameters_to_vector(network.parameters()).detach() - start_parameters
    unit_state = clone_optimizer_state(optimizer.state_dict())

    network.load_state_dict(start_network)
    optimizer.load_state_dict(clone_optimizer_state(start_state))
    clipped_step(0.0137)
    step = parameters_to_vector(network.parameters()).detach() - start_parameters
    assert th.linalg.norm(unit_step) > 1e-3
    th.testing.assert_close(step, 0.0137 * unit_step, atol=1e-7, rtol=1e-5)
    # The state carried to the next update does not depend on the rate either.
    for slot, unit_slot in zip(optimizer.state_dict()["state"].values(), unit_state["state"].values(), strict=True):
        for key, value in slot.items():
            if isinstance(value, th.Tensor) and value.numel() > 1:
                th.testing.assert_close(value, unit_slot[key])


@pytest.mark.parametrize("optimizer_name", ["RMSpropTFLike", "Adam"])
def test_hoof_update_equals_a2c_step_at_the_chosen_rate(optimizer_name):
    env = make_vec_env("Pendulum-v1", n_envs=4, seed=0)
    model = HOOF_A2C("MlpPolicy", env, n_lr_candidates=8, seed=0, policy_kwargs=OPTIMIZERS[optimizer_name])
    model.learn(4 * 5 * 3)
    before = {}
    hoof_train = model.train

    def train_with_snapshot() -> None:
        before["policy"] = copy.deepcopy(model.policy.state_dict())
        before["optimizer"] = clone_optimizer_state(model.policy.optimizer.state_dict())
        before["buffer"] = copy.deepcopy(model.rollout_buffer)
        hoof_train()

    model.train = train_with_snapshot
    model.learn(4 * 5, reset_num_timesteps=False)
    chosen_rate = model.hyperparameter_history[-1]["learning_rate"]

    replay = A2C("MlpPolicy", env, learning_rate=chosen_rate, ent_coef=0.01, seed=0, policy_kwargs=OPTIMIZERS[optimizer_name])
    replay.set_logger(configure(None, [""]))
    replay.policy.load_state_dict(before["policy"])
    replay.policy.optimizer.load_state_dict(before["optimizer"])
    replay.rollout_buffer = before["buffer"]
    replay.train()
    th.testing.assert_close(
        parameters_to_vector(replay.policy.parameters()), parameters_to_vector(model.policy.parameters()), atol=1e-6, rtol=1e-5
    )


def test_beats_a2c_with_a_bad_fixed_learning_rate_over_seeds():
    # One seed is no test on another CPU: float32 kernels differ, and seed 1 scored 38 here but 23 (random play) on an
    # AMD EPYC. Measured over seeds 0-5 at 10k steps (Intel Xeon): HOOF 37-71 (mean 52), the stuck A2C 21-23 (a random
    # CartPole policy scores about 22). The mean gap of 30 over five seeds keeps a margin of 20 (over 3 standard
    # errors of HOOF's mean) for a seed that learns nothing.
    gaps = []
    for seed in range(5):
        returns = {}
        for name in ("hoof", "a2c"):
            env = make_vec_env("CartPole-v1", n_envs=8, seed=seed)
            if name == "hoof":
                model = HOOF_A2C("MlpPolicy", env, n_lr_candidates=20, seed=seed)
            else:
                model = A2C("MlpPolicy", env, learning_rate=1e-5, ent_coef=0.01, seed=seed, policy_kwargs=TF_RMSPROP)
            model.learn(10_000)
            returns[name] = np.mean([episode["r"] for episode in model.ep_info_buffer])
        gaps.append(returns["hoof"] - returns["a2c"])
    assert np.mean(gaps) > 10, gaps


@pytest.mark.slow
def test_beats_a2c_with_a_too_small_learning_rate_over_seeds():
    # Not a too-large rate: with TF-style RMSProp (accumulator starting at 1) even lr 1.0 learns CartPole somewhat
    # (seed 2: about 58 against HOOF's 62 at 30k steps), so it makes no reliable "bad" baseline.
    for seed in (0, 1, 2):
        returns = {}
        for name in ("hoof", "a2c"):
            env = make_vec_env("CartPole-v1", n_envs=8, seed=seed)
            if name == "hoof":
                model = HOOF_A2C("MlpPolicy", env, seed=seed)
            else:
                model = A2C("MlpPolicy", env, learning_rate=1e-5, ent_coef=0.01, seed=seed, policy_kwargs=TF_RMSPROP)
            model.learn(30_000)
            returns[name] = np.mean([episode["r"] for episode in model.ep_info_buffer])
        assert returns["hoof"] > 1.5 * returns["a2c"], (seed, returns)


def test_logs_the_chosen_hyperparameters_at_every_update(tmp_path):
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = HOOF_A2C("MlpPolicy", env, n_lr_candidates=5, ent_coef_upper_bound=0.1, n_ent_coef_candidates=3, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(2 * 5 * 6, log_interval=1)
    # SB3 dumps the log before each update, so row i holds what update i - 1 chose (row 0 precedes any update).
    rows = np.genfromtxt(tmp_path / "progress.csv", delimiter=",", names=True)[1:]
    history = model.hyperparameter_history[:-1]
    assert len(rows) == len(history) == 5
    np.testing.assert_allclose(rows["hooflearning_rate"], [entry["learning_rate"] for entry in history], rtol=1e-5)
    np.testing.assert_allclose(rows["trainlearning_rate"], rows["hooflearning_rate"], rtol=1e-5)
    np.testing.assert_allclose(rows["hoofent_coef"], [entry["ent_coef"] for entry in history], rtol=1e-5)
    assert np.all((rows["hooflearning_rate"] > 0) & (rows["hooflearning_rate"] < rows["hooflr_upper_bound"]))
    assert np.all((rows["hoofent_coef"] > 0) & (rows["hoofent_coef"] < 0.1))
    assert np.all((rows["hoofkl"] < 0.03) | (rows["hoofkl_rejection_fraction"] == 1))
    assert np.all((rows["hoofeffective_sample_size"] >= 1) & (rows["hoofeffective_sample_size"] <= 2 + 1e-9))
    np.testing.assert_array_equal(rows["trainn_updates"], np.arange(1, 6))


def test_upper_bound_adapts_to_kl_rejections():
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    strict = HOOF_A2C("MlpPolicy", env, n_lr_candidates=5, max_kl=1e-30, seed=0)
    strict.learn(2 * 5)
    # Every candidate breaks the limit: the fallback is the smallest rate and the bound shrinks by 1.25.
    assert strict.lr_upper_bound == pytest.approx(0.01 / 1.25)
    assert strict.hyperparameter_history[0]["kl_rejection_fraction"] == 1.0
    loose = HOOF_A2C("MlpPolicy", env, n_lr_candidates=5, max_kl=1e30, seed=0)
    loose.learn(2 * 5 * 2)
    assert loose.lr_upper_bound == pytest.approx(0.01 * 1.25**2)
    unconstrained = HOOF_A2C("MlpPolicy", env, n_lr_candidates=5, max_kl=None, seed=0)
    unconstrained.learn(2 * 5 * 2)
    assert unconstrained.lr_upper_bound == 0.01


def test_save_and_load_round_trip(tmp_path):
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = HOOF_A2C("MlpPolicy", env, n_lr_candidates=5, seed=0)
    model.learn(2 * 5 * 4)
    observations = env.observation_space.sample()[None].repeat(3, axis=0)
    expected_actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "hoof_a2c")
    loaded = HOOF_A2C.load(tmp_path / "hoof_a2c", env=env)
    actions, _ = loaded.predict(observations, deterministic=True)
    assert_float32_close(actions, expected_actions)
    assert loaded.lr_upper_bound == model.lr_upper_bound
    assert loaded.n_lr_candidates == 5
    assert loaded.policy.optimizer.__class__ is RMSpropTFLike
    loaded.learn(2 * 5 * 2, reset_num_timesteps=False)
    assert len(loaded.hyperparameter_history) == 2


def test_load_without_env_predicts_like_the_saved_model(tmp_path):
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = HOOF_A2C("MlpPolicy", env, n_lr_candidates=5, seed=0)
    model.learn(2 * 5 * 4)
    observations = np.random.default_rng(1).uniform(-1.0, 1.0, size=(6, 3)).astype(np.float32)
    expected_actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "hoof_a2c")
    loaded = HOOF_A2C.load(tmp_path / "hoof_a2c")
    assert loaded.get_env() is None
    actions, _ = loaded.predict(observations, deterministic=True)
    assert_float32_close(actions, expected_actions)
    # Training resumes once an env is attached.
    loaded.set_env(env)
    loaded.learn(2 * 5, reset_num_timesteps=False)
    assert len(loaded.hyperparameter_history) == 1


def test_constructor_without_env_defers_the_networks():
    model = HOOF_A2C("MlpPolicy", None, n_lr_candidates=5, _init_setup_model=False)
    assert model.n_lr_candidates == 5 and model.hyperparameter_history == []
    with pytest.raises(ValueError, match=r"env is None.*_init_setup_model=False"):
        HOOF_A2C("MlpPolicy", None)


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        (dict(lr_upper_bound=0.0), "lr_upper_bound"),
        (dict(n_lr_candidates=0), "n_lr_candidates"),
        (dict(ent_coef_upper_bound=-1.0), "ent_coef_upper_bound"),
        (dict(max_kl=0.0), "max_kl"),
        (dict(bound_adaptation_factor=1.0), "bound_adaptation_factor"),
        (dict(max_rejection_fraction=1.0), "max_rejection_fraction"),
    ],
)
def test_invalid_settings_are_rejected_by_name(settings, field):
    with pytest.raises(ValueError, match=field):
        HOOF_A2C("MlpPolicy", "Pendulum-v1", **settings)


def test_unsupported_spaces_are_rejected():
    with pytest.raises(ValueError, match="Dict observation"):
        HOOF_A2C("MultiInputPolicy", make_vec_env("Pendulum-v1", wrapper_class=DictObservation))


class DictObservation:
    """Wraps Pendulum's observation in a Dict space."""

    def __new__(cls, env):
        from gymnasium import spaces
        from gymnasium.wrappers import TransformObservation

        space = spaces.Dict({"state": env.observation_space})
        return TransformObservation(env, lambda observation: {"state": observation}, space)
