"""HMP as an SB3 algorithm: bad input, save/load, VecEnvs, callbacks, logging."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecNormalize

from sb3_hmp import HMP
from tests.hmp.toy_envs import MatrixObservationEnv

# One gradient step per env step (the class default takes two): these tests check behaviour, not learning.
TINY = dict(learning_starts=50, batch_size=4, sequence_length=4, n_action_samples=4, buffer_size=2000, gradient_steps=1)
TINY_POLICY = dict(selector_net_arch=[8], critic_net_arch=[16])


def tiny_hmp(env="Pendulum-v1", components="NKCD", **kwargs):
    params = {**TINY, **kwargs}
    policy_kwargs = {**TINY_POLICY, "components": components, **params.pop("policy_kwargs", {})}
    return HMP("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=0, **params)


class _SpaceEnv(gym.Env):
    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


BOX_OBS = spaces.Box(-1, 1, (3,), np.float32)
BOX_ACT = spaces.Box(-1, 1, (2,), np.float32)


@pytest.mark.parametrize(
    "policy, observation_space, action_space, match",
    [
        ("MlpPolicy", BOX_OBS, spaces.Discrete(3), "must be a gymnasium.spaces.Box"),
        ("MlpPolicy", BOX_OBS, spaces.Box(-np.inf, np.inf, (2,), np.float32), "must be bounded"),
        ("MlpPolicy", spaces.Dict({"a": BOX_OBS}), BOX_ACT, "Dict observations need policy='MultiInputPolicy'"),
        ("MultiInputPolicy", BOX_OBS, BOX_ACT, "MultiInputPolicy .* needs Dict observations, got Box. Use policy='MlpPolicy'"),
        ("MlpPolicy", spaces.Box(0, 255, (16, 16, 3), np.uint8), BOX_ACT, "image observations need a CNN features extractor"),
    ],
)
def test_bad_spaces_are_rejected_before_training(policy, observation_space, action_space, match):
    with pytest.raises(ValueError, match=match):
        HMP(policy, _SpaceEnv(observation_space, action_space))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(policy_kwargs=dict(components="NOPE")), "not a known preset"),
        (dict(policy_kwargs=dict(components=[{"type": "uniform"}])), "type is unknown"),
        (dict(policy_kwargs=dict(components=[{"type": "categorical", "n_bins": 1}])), "n_bins"),
        (dict(policy_kwargs=dict(components=[{"type": "gaussian", "init_std": 0}])), "init_std"),
        (dict(policy_kwargs=dict(components=[])), "empty"),
        (dict(action_noise=NormalActionNoise(np.zeros(1), np.ones(1))), "action_noise is not supported"),
        (dict(sequence_length=0), "sequence_length"),
        (dict(retrace_lambda=1.5), "retrace_lambda"),
        (dict(tau=0.005), "tau must be 1.0.*target_update_interval"),
        (dict(epsilon=-0.1), "epsilon"),
        (dict(squash_steps=0), "squash_steps"),
    ],
)
def test_bad_arguments_are_rejected_before_training(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HMP("MlpPolicy", "Pendulum-v1", **kwargs)


def test_save_load_gives_identical_actions_and_learning_continues(tmp_path):
    model = tiny_hmp()
    model.learn(200)
    obs = model.env.reset()
    before, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model")
    loaded = HMP.load(tmp_path / "model", env=make_vec_env("Pendulum-v1", n_envs=1))
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(before, after)
    for name in ("log_temperature", "log_multipliers"):
        assert th.equal(getattr(model.duals, name), getattr(loaded.duals, name))
    assert loaded.dual_optimizer.state_dict()["state"], "dual optimizer state was not restored"
    assert th.equal(next(iter(model.actor_target.parameters())), next(iter(loaded.actor_target.parameters()))), (
        "target policy was not restored"
    )
    parameters_before = [p.clone() for p in loaded.actor.parameters()]
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.num_timesteps == 400
    assert any(not th.equal(a, b) for a, b in zip(parameters_before, loaded.actor.parameters(), strict=True))


def test_random_components_survive_save_and_load(tmp_path):
    model = tiny_hmp(components="random:5")
    model.save(tmp_path / "random")
    loaded = HMP.load(tmp_path / "random")
    assert loaded.actor.component_specs == model.actor.component_specs


def test_set_parameters_round_trip():
    model, other = tiny_hmp(), tiny_hmp()
    with th.no_grad():
        for parameter in other.policy.parameters():
            parameter.add_(1.0)
    model.set_parameters(other.get_parameters())
    for a, b in zip(model.policy.parameters(), other.policy.parameters(), strict=True):
        assert th.equal(a, b)


def test_replay_buffer_save_and_load_keeps_log_probs(tmp_path):
    model = tiny_hmp()
    model.learn(120)
    model.save_replay_buffer(tmp_path / "buffer")
    stored = model.replay_buffer.behaviour_log_probs[: model.replay_buffer.pos].copy()
    fresh = tiny_hmp()
    fresh.load_replay_buffer(tmp_path / "buffer")
    np.testing.assert_array_equal(fresh.replay_buffer.behaviour_log_probs[: fresh.replay_buffer.pos], stored)
    assert np.isfinite(stored).all()


def test_multiple_envs_gradient_steps_minus_one_and_vecnormalize():
    env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=3))
    model = tiny_hmp(env, gradient_steps=-1, train_freq=2)
    model.learn(300)
    assert model.num_timesteps == 300
    assert model._n_updates > 0
    stored = model.replay_buffer.n_stored()
    assert 300 / 3 / 2 - 2 <= stored <= 300 / 3 / 2  # squashed: one transition per two steps and env


def test_warm_up_log_probs_are_uniform_and_policy_log_probs_are_recorded():
    model = tiny_hmp(learning_starts=100)
    model.learn(200)
    log_probs = model.replay_buffer.behaviour_log_probs[: model.replay_buffer.pos, 0]
    assert np.allclose(log_probs[:50], -np.log(2.0))  # 1-D action, uniform on [-1, 1]
    assert not np.allclose(log_probs[-20:], -np.log(2.0))


def test_callbacks_progress_bar_and_logged_keys(tmp_path):
    model = tiny_hmp()
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    eval_callback = EvalCallback(make_vec_env("Pendulum-v1"), eval_freq=100, n_eval_episodes=1, log_path=str(tmp_path))
    checkpoints = CheckpointCallback(save_freq=100, save_path=str(tmp_path / "ckpt"))
    model.learn(300, callback=[eval_callback, checkpoints], progress_bar=True, log_interval=1)
    assert (tmp_path / "evaluations.npz").exists()
    assert any((tmp_path / "ckpt").iterdir())
    header = (tmp_path / "log" / "progress.csv").read_text().splitlines()[0].split(",")
    for key in (
        "train/temperature",
        "train/critic_loss",
        "train/q_mean",
        "train/lambda/selector",
        "train/lambda/0_gaussian/mean",
        "train/kl_over_epsilon/1_kumaraswamy/a",
        "train/selector_activation/2_categorical",
        "train/estep_share/3_discrete_gaussian",
        "train/spread/1_kumaraswamy/b",
        "train/spread/3_discrete_gaussian/entropy",
        "rollout/selected_3_discrete_gaussian",
    ):
        assert key in header, key
    last_row = dict(zip(header, (tmp_path / "log" / "progress.csv").read_text().splitlines()[-1].split(","), strict=True))
    shares = [float(value) for key, value in last_row.items() if key.startswith("train/estep_share/")]
    assert len(shares) == 4 and abs(sum(shares) - 1.0) < 1e-4  # each state's shares sum to 1, so their batch means do


@pytest.mark.parametrize("max_grad_norm, clipped", [(1e-9, 1.0), (1e9, 0.0)])
def test_the_log_says_how_often_the_gradient_clip_binds(tmp_path, max_grad_norm, clipped):
    model = tiny_hmp(max_grad_norm=max_grad_norm)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(200, log_interval=1)
    lines = (tmp_path / "progress.csv").read_text().splitlines()
    row = dict(zip(lines[0].split(","), lines[-1].split(","), strict=True))
    assert float(row["train/critic_grad_clipped"]) == clipped and float(row["train/actor_grad_clipped"]) == clipped
    # The norms are those before the clip: positive, and below the bound where it never binds.
    for key in ("train/critic_grad_norm", "train/actor_grad_norm"):
        assert 0.0 < float(row[key]) and (clipped or float(row[key]) < max_grad_norm)


@pytest.mark.parametrize("components", ["NKCD", "random:12"])
def test_stdout_table_prints_every_per_component_key_in_full(capsys, components):
    # SB3's stdout table cuts keys at 36 characters and refuses two that agree once cut (.../3_discrete_gaussian/mean
    # and .../std did): rl-zoo's default verbose=1 then stopped at the first log dump.
    model = tiny_hmp(components=components, verbose=1)
    model.set_logger(configure(None, ["stdout"]))
    model.learn(200, log_interval=1)  # the table is dumped at the end of the first episode (200 steps)
    table = capsys.readouterr().out
    keys = [key for group in model._log_keys.values() for key in group]
    assert any(len(key) > 36 for key in keys)
    for key in keys:
        assert f"   {key[key.index('/') + 1 :]} " in table, key


def test_predict_shapes_and_bounds():
    env = make_vec_env("Pendulum-v1", n_envs=2)
    model = tiny_hmp(env)
    obs = env.reset()
    for deterministic in (True, False):
        actions, _ = model.predict(obs, deterministic=deterministic)
        assert actions.shape == (2, 1)
        assert np.all(np.abs(actions) <= 2.0)
    single, _ = model.predict(obs[0], deterministic=True)
    assert single.shape == (1,)


def test_a_fresh_default_policy_acts_inside_the_box_in_most_states():
    # Pendulum's torque bound is 2. The former rule (a clipped Gaussian's heavier atom, a Kumaraswamy's density argmax)
    # acted at exactly +-2 in 45-85% of these states; the point actions (clipped mean, median, most likely bin) act
    # there only where the critic picks a head whose most likely bin is an edge.
    inside = []
    for seed in range(5):
        model = HMP("MlpPolicy", "Pendulum-v1", seed=seed)
        low, high = model.observation_space.low, model.observation_space.high
        observations = np.random.default_rng(seed).uniform(low, high, (2000, 3)).astype(np.float32)
        actions, _ = model.predict(observations, deterministic=True)
        inside.append(float(np.mean(np.abs(actions) < 2.0)))
    assert np.mean(inside) >= 0.7 and min(inside) > 0.5, inside


def test_the_deterministic_return_of_a_wide_gaussian_is_at_least_its_stochastic_return():
    # Reward -|a - target|: concave in the action, so acting at a well-placed mean beats sampling around it; a
    # wide Gaussian (the std moves by at most its KL bound) clips most samples to +-1, and so did the former rule.
    env = MatrixObservationEnv()
    model = HMP(
        "MlpPolicy",
        env,
        seed=0,
        learning_starts=100,
        batch_size=16,
        sequence_length=5,
        n_action_samples=10,
        policy_kwargs=dict(components="MPO", net_arch=[64]),
    )
    model.learn(600)
    with th.no_grad():
        mixture = model.actor(th.as_tensor(np.random.default_rng(1).uniform(-1, 1, (64, 2, 3)), dtype=th.float32))
        stds = mixture.group_params[0]["std"]
    assert th.all(stds > 0.79), "the test needs a Gaussian whose clipped atoms outweigh any interior ball"
    deterministic, _ = evaluate_policy(model, env, n_eval_episodes=20, deterministic=True, warn=False)
    stochastic, _ = evaluate_policy(model, env, n_eval_episodes=20, deterministic=False, warn=False)
    # Returns of 20-step episodes, measured for seeds 0-2: -4.4, -4.0, -4.7 deterministic against -13.1, -13.7,
    # -12.5 stochastic (-21.1 deterministic under the former rule, seed 0).
    assert deterministic >= stochastic + 4.0, (deterministic, stochastic)


def _flat_parameters(network: th.nn.Module) -> th.Tensor:
    return th.nn.utils.parameters_to_vector(network.parameters()).detach().clone()


def test_target_policy_and_critic_are_copied_each_on_its_own_period():
    model = tiny_hmp(gradient_steps=0, target_update_interval=7, target_policy_update_interval=3)
    model.learn(120)  # fills the buffer; gradient_steps=0 takes no step
    assert model._n_updates == 0
    for update in range(1, 15):
        model.train(gradient_steps=1, batch_size=4)
        assert th.equal(_flat_parameters(model.actor), _flat_parameters(model.actor_target)) == (update % 3 == 0), update
        assert th.equal(_flat_parameters(model.critic), _flat_parameters(model.critic_target)) == (update % 7 == 0), update


def test_target_policy_period_defaults_to_the_critic_period():
    model = tiny_hmp(gradient_steps=0, target_update_interval=4)
    model.learn(120)
    for update in range(1, 9):
        model.train(gradient_steps=1, batch_size=4)
        assert th.equal(_flat_parameters(model.actor), _flat_parameters(model.actor_target)) == (update % 4 == 0), update
