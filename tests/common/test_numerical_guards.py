"""Numerical guards: NaN and inf in observations, rewards, actions, losses and duals stop training and name the source."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_hmp import HMP
from sb3_hmp.common.mpo_duals import MPODuals
from sb3_hmp.common.mpo_losses import DUAL_OFFSET, MIN_LOG_DUAL
from sb3_hmp.common.numerical_guards import NonFiniteValueError, check_duals, check_finite_tensor, check_finite_transition

TINY = dict(learning_starts=50, batch_size=4, sequence_length=4, n_action_samples=4, buffer_size=2000, seed=0)
TINY_POLICY = dict(components="NKCD", selector_net_arch=[8], critic_net_arch=[16])


class _CorruptAtStep(gym.Wrapper):
    """Pendulum that returns ``value`` in the observation or reward at env step ``at_step`` (or at reset)."""

    def __init__(self, env: gym.Env, where: str, value: float, at_step: int = 60) -> None:
        super().__init__(env)
        self.where, self.value, self.at_step, self.steps = where, value, at_step, 0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if self.where == "reset":
            obs = np.full_like(obs, self.value)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if self.steps == self.at_step:
            if self.where == "observation":
                obs = obs.copy()
                obs[1] = self.value
            elif self.where == "reward":
                reward = self.value
        return obs, reward, terminated, truncated, info


def _model(where: str | None = None, value: float = np.nan) -> HMP:
    wrapper_kwargs = None if where is None else dict(where=where, value=value)
    wrapper = None if where is None else _CorruptAtStep
    env = make_vec_env("Pendulum-v1", n_envs=1, wrapper_class=wrapper, wrapper_kwargs=wrapper_kwargs)
    return HMP("MlpPolicy", env, policy_kwargs=TINY_POLICY, **TINY)


@pytest.mark.parametrize(
    "where, value, match",
    [
        ("observation", np.nan, r"non-finite next observation \(1 NaN\) returned by env.step\(\) in env\(s\) \[0\]"),
        ("observation", np.inf, r"non-finite next observation \(1 inf\)"),
        ("reward", np.nan, r"non-finite reward \(1 NaN\) returned by env.step\(\)"),
        ("reward", -np.inf, r"non-finite reward \(1 inf\)"),
        ("reset", np.nan, r"non-finite observation \(3 NaN\) returned by env.reset\(\)"),
    ],
)
def test_non_finite_env_output_is_named_and_not_stored(where, value, match):
    model = _model(where, value)
    with pytest.raises(NonFiniteValueError, match=match) as error:
        model.learn(100)
    assert "VecCheckNan" in str(error.value)
    stored = model.replay_buffer.n_stored()
    assert np.isfinite(model.replay_buffer.observations[:stored]).all()
    assert np.isfinite(model.replay_buffer.next_observations[:stored]).all()
    assert np.isfinite(model.replay_buffer.rewards[:stored]).all()


class _AtFirstUpdate(BaseCallback):
    """Runs ``corrupt(model)`` once, right before the first rollout whose end triggers training."""

    def __init__(self, corrupt) -> None:
        super().__init__()
        self.corrupt, self.done = corrupt, False
        self.snapshot: dict[str, th.Tensor] = {}

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if not self.done and self.model.num_timesteps > self.model.learning_starts:
            self.done = True
            self.corrupt(self.model)
            self.snapshot = {
                "actor": th.cat([p.detach().reshape(-1).clone() for p in self.model.actor.parameters()]),
                "critic": th.cat([p.detach().reshape(-1).clone() for p in self.model.critic.parameters()]),
                "duals": th.cat([p.detach().reshape(-1).clone() for p in self.model.duals.parameters()]),
            }


def _first_component_weight(model: HMP) -> th.Tensor:
    return next(p for name, p in model.actor.named_parameters() if name.startswith("group_networks.0.") and p.dim() == 2)


def _set_nan(tensor: th.Tensor) -> None:
    with th.no_grad():
        tensor.view(-1)[0] = float("nan")


@pytest.mark.parametrize(
    "corrupt, match, unchanged",
    [
        # A NaN critic weight: Q(s, a) is not finite, the targets (from the target critic) are.
        (
            lambda m: _set_nan(next(m.critic.parameters())),
            r"critic loss is 1 NaN at gradient step 0 \(non-finite inputs: Q\(s, a\)\)",
            ("actor", "critic", "duals"),
        ),
        # A NaN in a component head of the online actor: the critic's loss is fine, the M-step's is not, and the
        # critic must not have stepped either.
        (
            lambda m: _set_nan(_first_component_weight(m)),
            r"policy loss is 1 NaN at gradient step 0 \(non-finite inputs: log-likelihood, KL\)",
            ("actor", "critic", "duals"),
        ),
        (
            lambda m: _set_nan(m.duals.log_temperature),
            r"dual variable\(s\) temperature=nan at gradient step 0",
            ("actor", "critic", "duals"),
        ),
        (
            lambda m: _set_nan(m.duals.log_multipliers),
            r"dual variable\(s\) lambda\[selector\]=nan",
            ("actor", "critic", "duals"),
        ),
    ],
    ids=["critic-loss", "policy-loss", "temperature", "multiplier"],
)
def test_non_finite_losses_and_duals_are_named_before_any_optimizer_step(corrupt, match, unchanged):
    model = _model()
    callback = _AtFirstUpdate(corrupt)
    with pytest.raises(NonFiniteValueError, match=match):
        model.learn(100, callback=callback)
    assert callback.done
    after = {
        "actor": th.cat([p.detach().reshape(-1) for p in model.actor.parameters()]),
        "critic": th.cat([p.detach().reshape(-1) for p in model.critic.parameters()]),
        "duals": th.cat([p.detach().reshape(-1) for p in model.duals.parameters()]),
    }
    for name in unchanged:
        assert th.equal(after[name].nan_to_num(), callback.snapshot[name].nan_to_num()), f"{name} was updated"


def test_overflowing_loss_with_finite_inputs_is_reported_as_overflow():
    model = _model()
    model.learn(60)
    sequences = model.replay_buffer.sample_sequences(4, 4)
    huge_rewards = sequences._replace(rewards=th.full_like(sequences.rewards, 1e30))  # finite, but its square is not
    with pytest.raises(NonFiniteValueError, match=r"critic loss is 1 (NaN|inf) .*all its inputs are finite, so it overflowed"):
        model._gradient_step(huge_rewards)


def test_non_finite_action_is_blamed_on_the_policy_not_the_env():
    obs = np.zeros((2, 3), np.float32)
    with pytest.raises(NonFiniteValueError, match=r"non-finite action \(1 NaN\) sampled by the policy in env\(s\) \[1\]"):
        check_finite_transition(obs, np.full((2, 3), np.nan), np.array([[0.0], [np.nan]]), np.array([np.nan, 0.0]))


def test_finite_values_pass():
    check_finite_transition(np.zeros((2, 3)), np.ones((2, 3)), np.zeros((2, 1)), np.array([1.0, -1e30]))
    check_finite_tensor("critic loss", th.tensor(1e30), 0, {"Q(s, a)": th.tensor([float("nan")])})


# The least value a dual can take: softplus of the clipped log-parameter, plus the offset.
DUAL_FLOOR = th.nn.functional.softplus(th.tensor(MIN_LOG_DUAL)) + DUAL_OFFSET


def test_duals_stay_finite_and_positive_under_extreme_gradients():
    duals = MPODuals(1e-6, 1e-6, [1e-6, 1000.0])
    optimizer = th.optim.Adam(duals.parameters(), lr=1.0)
    for direction in (1e30, -1e30):  # push every dual towards 0, then towards infinity
        for _ in range(300):
            optimizer.zero_grad()
            loss = direction * (duals.temperature() + duals.penalty_temperature() + duals.multipliers().sum())
            loss.sum().backward()
            optimizer.step()
            duals.project_()
            values = th.cat([duals.temperature(), duals.penalty_temperature(), duals.multipliers()])
            assert th.isfinite(values).all()
            assert (values >= DUAL_FLOOR * (1 - 1e-6)).all()
        check_duals(duals, ["selector", "0_gaussian/mean"], 0)


def test_training_keeps_every_dual_finite_and_positive():
    model = _model()
    model.learn(250)
    values = th.cat([model.duals.temperature(), model.duals.penalty_temperature(), model.duals.multipliers()])
    assert th.isfinite(values).all() and (values >= DUAL_FLOOR * (1 - 1e-6)).all()
    assert model._n_updates > 100
