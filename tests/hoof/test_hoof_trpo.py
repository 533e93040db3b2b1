import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_hmp.hoof import HOOF_TRPO, GammaLambdaActorCriticPolicy
from sb3_hmp.hoof.weighted_importance_sampling import (
    min_max_normalize,
    sum_per_trajectory,
    trajectory_ids,
    weighted_importance_sampling,
)
from tests.float32 import assert_float32_close

SMALL = dict(n_steps=256, batch_size=64, n_gamma_lambda_candidates=3, n_target_kl_candidates=4, n_critic_updates=2)


def small_model(seed: int = 0, **settings) -> HOOF_TRPO:
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=seed)
    return HOOF_TRPO("MlpPolicy", env, seed=seed, **{**SMALL, **settings})


def test_chosen_policy_has_the_logged_wis_estimate():
    model = small_model()
    model.learn(512)
    before = {}
    hoof_train = model.train

    def train_with_snapshot() -> None:
        before["policy"] = copy.deepcopy(model.policy)
        hoof_train()

    model.train = train_with_snapshot
    model.learn(512, reset_num_timesteps=False)
    buffer = model.rollout_buffer
    observations = th.as_tensor(buffer.observations.reshape(-1, *buffer.obs_shape))
    actions = th.as_tensor(buffer.actions.reshape(-1, buffer.action_dim))
    with th.no_grad():
        old_log_prob = before["policy"].get_distribution(observations).log_prob(actions)
        new_log_prob = model.policy.get_distribution(observations).log_prob(actions)
    ids, count = trajectory_ids(buffer.episode_starts, split_at_episode_starts=True)
    log_weights = sum_per_trajectory((new_log_prob - old_log_prob).numpy().reshape(256, 2), ids, count)
    returns = sum_per_trajectory(min_max_normalize(buffer.raw_rewards), ids, count)
    chosen = model.hyperparameter_history[-1]
    assert weighted_importance_sampling(log_weights, returns) == pytest.approx(chosen["wis_return"], rel=1e-4)
    assert 0.0 < chosen["kl"] < 0.5
    assert not th.allclose(old_log_prob, new_log_prob)


def test_truncated_steps_bootstrap_with_each_candidates_own_critic():
    model = small_model()
    model.learn(512)  # 256 steps per env: Pendulum's 200-step time limit truncates once in each env
    buffer = model.rollout_buffer
    assert sorted(buffer.terminal_observations) == [(199, 0), (199, 1)]
    gammas, lambdas = np.array([0.9, 0.99]), np.array([0.95, 0.9])
    observations = th.as_tensor(buffer.observations.reshape(-1, *buffer.obs_shape))
    advantages, values = model._candidate_advantages(observations, gammas, lambdas)
    for index, (gamma, gae_lambda) in enumerate(zip(gammas, lambdas, strict=True)):
        terminal = th.as_tensor(buffer.terminal_observations[(199, 0)][None])
        with th.no_grad():
            terminal_value = model.policy.values_for(terminal, th.tensor([gamma, gae_lambda], dtype=th.float32)).item()
        # The episode ends after step 199, so its advantage is a one-step TD error with the bootstrapped reward.
        expected = buffer.raw_rewards[199, 0] + gamma * terminal_value - values[index, 199, 0]
        assert advantages[index, 199, 0] == pytest.approx(expected, rel=1e-5)


def test_critic_learns_values_that_depend_on_gamma():
    model = small_model()
    observations = th.randn(200, 3)
    gammas, lambdas = np.array([0.2, 0.4, 0.6, 0.8, 1.0]), np.full(5, 0.95)
    returns = np.repeat((10.0 * gammas)[:, None], 200, axis=1)
    model.n_critic_updates = 200
    model.policy.optimizer = th.optim.Adam(model.policy.value_net.parameters(), lr=3e-3)
    model._fit_critic(observations, returns, gammas, lambdas, actor_params=[])
    with th.no_grad():
        low = model.policy.values_for(observations, th.tensor([0.2, 0.95])).mean().item()
        between = model.policy.values_for(observations, th.tensor([0.5, 0.95])).mean().item()
    # Targets are 10 * gamma for the trained pairs; gamma = 0.5 was never seen and must interpolate.
    assert low == pytest.approx(2.0, abs=0.4)
    assert between == pytest.approx(5.0, abs=0.4)


def test_logs_the_chosen_hyperparameters_at_every_update(tmp_path):
    model = small_model()
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(3 * 512, log_interval=1)
    rows = np.genfromtxt(tmp_path / "progress.csv", delimiter=",", names=True)[1:]
    history = model.hyperparameter_history
    assert len(history) == 3
    np.testing.assert_allclose(rows["hoofgamma"], [entry["gamma"] for entry in history[:-1]], rtol=1e-5)
    np.testing.assert_allclose(rows["hooftarget_kl"], [entry["target_kl"] for entry in history[:-1]], rtol=1e-5)
    for entry in history:
        assert 0.85 <= entry["gamma"] <= 1.0 and 0.85 <= entry["gae_lambda"] <= 1.0
        assert 0.001 <= entry["target_kl"] <= 0.1
    th.testing.assert_close(model.policy.gamma_lambda, th.tensor([history[-1]["gamma"], history[-1]["gae_lambda"]]))


def test_save_and_load_round_trip(tmp_path):
    model = small_model()
    model.learn(1024)
    observations = th.randn(4, 3)
    expected_actions, _ = model.predict(observations.numpy(), deterministic=True)
    with th.no_grad():
        expected_values = model.policy.predict_values(observations)
    model.save(tmp_path / "hoof_trpo")
    loaded = HOOF_TRPO.load(tmp_path / "hoof_trpo", env=model.get_env())
    actions, _ = loaded.predict(observations.numpy(), deterministic=True)
    assert_float32_close(actions, expected_actions)
    with th.no_grad():
        th.testing.assert_close(loaded.policy.predict_values(observations), expected_values)
    th.testing.assert_close(loaded.policy.gamma_lambda, model.policy.gamma_lambda)
    assert loaded.n_gamma_lambda_candidates == 3 and tuple(loaded.target_kl_range) == (0.001, 0.1)
    loaded.learn(512, reset_num_timesteps=False)
    assert len(loaded.hyperparameter_history) == 1


def test_load_without_env_predicts_like_the_saved_model(tmp_path):
    model = small_model()
    model.learn(512)
    observations = th.as_tensor(np.random.default_rng(1).uniform(-1.0, 1.0, size=(6, 3)), dtype=th.float32)
    expected_actions, _ = model.predict(observations.numpy(), deterministic=True)
    with th.no_grad():
        expected_values = model.policy.predict_values(observations)
    model.save(tmp_path / "hoof_trpo")
    loaded = HOOF_TRPO.load(tmp_path / "hoof_trpo")
    assert loaded.get_env() is None
    actions, _ = loaded.predict(observations.numpy(), deterministic=True)
    assert_float32_close(actions, expected_actions)
    with th.no_grad():
        th.testing.assert_close(loaded.policy.predict_values(observations), expected_values)


def test_constructor_without_env_defers_the_networks():
    model = HOOF_TRPO("MlpPolicy", None, n_gamma_lambda_candidates=3, _init_setup_model=False)
    assert model.n_gamma_lambda_candidates == 3 and model.hyperparameter_history == []
    with pytest.raises(ValueError, match=r"env is None.*_init_setup_model=False"):
        HOOF_TRPO("MlpPolicy", None)


def test_policy_critic_is_left_out_of_the_natural_gradient():
    model = small_model()
    names = [name for name, _ in model.policy.named_parameters() if "value" in name]
    critic_parameters = sum(parameter.numel() for parameter in model.policy.value_net.parameters())
    assert names and all(name.startswith("value_net.") for name in names)
    assert critic_parameters == (3 + 2) * 64 + 64 + 64 * 64 + 64 + 64 + 1


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        (dict(gamma_range=(0.9, 1.2)), "gamma_range"),
        (dict(lambda_range=(0.99, 0.9)), "lambda_range"),
        (dict(target_kl_range=(0.0, 0.1)), "target_kl_range"),
        (dict(n_gamma_lambda_candidates=0), "n_gamma_lambda_candidates"),
        (dict(n_target_kl_candidates=1.5), "n_target_kl_candidates"),
    ],
)
def test_invalid_settings_are_rejected_by_name(settings, field):
    with pytest.raises(ValueError, match=field):
        HOOF_TRPO("MlpPolicy", "Pendulum-v1", **settings)


def test_policy_without_conditioned_critic_is_rejected():
    from stable_baselines3.common.policies import ActorCriticPolicy

    with pytest.raises(ValueError, match="GammaLambdaActorCriticPolicy"):
        HOOF_TRPO(ActorCriticPolicy, "Pendulum-v1")
    assert issubclass(HOOF_TRPO.policy_aliases["MlpPolicy"], GammaLambdaActorCriticPolicy)
