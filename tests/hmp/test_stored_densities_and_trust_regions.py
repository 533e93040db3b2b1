"""
What one gradient step reads: the behaviour densities stored with each action, and the per-dimension trust regions of
``kl_per_action_dim`` (their count, their order, and which KL each multiplier bounds).
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy.stats import norm
from stable_baselines3.common.env_util import make_vec_env

from sb3_hmp import HMP

ACTION_DIM = 3
# NKCD's parameter groups in the constraint order (group, then parameter): every component family once.
NKCD_PARAMETERS = [
    "0_gaussian/mean",
    "0_gaussian/std",
    "1_kumaraswamy/a",
    "1_kumaraswamy/b",
    "2_categorical/logits",
    "3_discrete_gaussian/mean",
    "3_discrete_gaussian/std",
]


class QuadraticBowlEnv(gym.Env):
    """Observations in [-1, 1]^3, actions in [-1, 1]^3; reward is minus the squared distance of the action to -obs."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self._observation = np.zeros(3, np.float32)
        self._steps = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._steps = 0
        self._observation = self.np_random.uniform(-1.0, 1.0, 3).astype(np.float32)
        return self._observation, {}

    def step(self, action):
        reward = -float(np.sum((np.asarray(action) + self._observation) ** 2))
        self._steps += 1
        self._observation = self.np_random.uniform(-1.0, 1.0, 3).astype(np.float32)
        return self._observation, reward, False, self._steps >= 25, {}


def frozen_nkcd(components: str = "NKCD", **kwargs) -> HMP:
    """A mixture that collects but never trains (``gradient_steps=0``), so every stored action comes from one policy."""
    return HMP(
        "MlpPolicy",
        make_vec_env(QuadraticBowlEnv, n_envs=2, seed=3),
        learning_starts=20,
        batch_size=4,
        sequence_length=4,
        n_action_samples=4,
        gradient_steps=0,
        policy_kwargs=dict(components=components, net_arch=[16], selector_net_arch=[8]),
        seed=0,
        **kwargs,
    )


def _nc2_log_density(model: HMP, observations: th.Tensor, actions: np.ndarray) -> np.ndarray:
    """
    NC2's mixture density in closed form, from its parameters: the selector's weights of N(mean, std) (scipy) and of
    the bang-bang head's eq. (9) pseudo-density, P(bin) / 0.1 on each bin's ball [0.9, 1] or [-1, -0.9] inside the box
    and 1e-8 elsewhere, per dimension.
    """
    with th.no_grad():
        mixture = model.actor(observations)
    selector = mixture.selector_log_probs.exp().numpy()  # [B, 2]: Gaussian, bang-bang
    gaussian_params, categorical_params = mixture.group_params
    mean, std = gaussian_params["mean"][0].numpy(), gaussian_params["std"][0].numpy()  # [B, D]
    bins = categorical_params["logits"][0].softmax(-1).numpy()  # [B, D, 2]: P(-1), P(+1)
    gaussian = norm.pdf(actions, mean, std).prod(-1)
    upper = (actions >= 0.9) & (actions <= 1.0)
    lower = (actions <= -0.9) & (actions >= -1.0)
    bang_bang = np.where(upper, bins[..., 1] / 0.1, np.where(lower, bins[..., 0] / 0.1, 1e-8)).prod(-1)
    return np.log(selector[:, 0] * gaussian + selector[:, 1] * bang_bang)


@pytest.mark.parametrize("squash_steps", [1, 2])
def test_stored_behaviour_log_probs_are_the_policys_density_of_the_stored_raw_actions(squash_steps):
    model = frozen_nkcd("NC2", squash_steps=squash_steps).learn(200)
    buffer = model.replay_buffer
    rows = buffer.pos
    observations = th.as_tensor(buffer.observations[:rows].reshape(rows * 2, -1))
    actions = buffer.actions[:rows].reshape(rows * 2, ACTION_DIM)
    stored = buffer.behaviour_log_probs[:rows].reshape(rows * 2)
    # Each stored transition starts with the action a_t taken at s_t: uniform warm-up actions have density
    # 2^-D on the box, the policy's own ones the mixture's (pseudo-)density of the raw sample.
    warm_up = np.isclose(stored, -ACTION_DIM * np.log(2.0), rtol=0, atol=1e-6)
    assert 0 < warm_up.sum() < len(stored)
    assert np.all(np.abs(actions[warm_up]) <= 1.0)
    policy_rows = ~warm_up
    expected = _nc2_log_density(model, observations, actions)
    np.testing.assert_allclose(stored[policy_rows], expected[policy_rows], rtol=1e-5, atol=1e-4)
    # Both members acted: the reference is checked on the Gaussian's samples and on the bang-bang head's.
    in_balls = (np.abs(actions[policy_rows]) >= 0.9).all(-1) & (np.abs(actions[policy_rows]) <= 1.0).all(-1)
    assert 0 < in_balls.sum() < policy_rows.sum()


@pytest.mark.parametrize("per_dim, expected_count", [(True, 1 + len(NKCD_PARAMETERS) * ACTION_DIM), (False, 1 + 7)])
def test_kl_per_action_dim_gives_one_multiplier_per_parameter_and_dimension_in_the_documented_order(per_dim, expected_count):
    model = frozen_nkcd(kl_per_action_dim=per_dim)
    assert model.duals.multipliers().numel() == expected_count == len(model.multiplier_names)
    if per_dim:
        expected = ["selector"] + [f"{name}[{dim}]" for name in NKCD_PARAMETERS for dim in range(ACTION_DIM)]
    else:
        expected = ["selector", *NKCD_PARAMETERS]
    assert model.multiplier_names == expected
    assert model.constraint_epsilons.numel() == expected_count


@pytest.mark.parametrize("per_dim", [True, False])
def test_each_multiplier_bounds_the_kl_of_its_own_parameter_and_dimension(per_dim):
    # Shift the online Gaussian's mean in action dimension 1 only, by delta at every state: the targets are still the
    # initial copies, so the only KL is the Gaussian mean's, delta^2 / (2 sigma^2) per state in dimension 1 (or that
    # averaged over the D dimensions without per-dimension bounds), sigma being the target's std there (about 1).
    model = frozen_nkcd(kl_per_action_dim=per_dim).learn(100)
    delta = 0.3
    gaussian_output_layer = model.actor.group_networks[0].members[0][-1]
    with th.no_grad():
        gaussian_output_layer.bias[1] += delta
    sequences = model.replay_buffer.sample_sequences(4, 4)
    with th.no_grad():
        target_std = model.actor_target(sequences.next_observations.flatten(0, 1)).group_params[0]["std"][0, :, 1]
    mask = sequences.mask.flatten()
    closed_form = float((mask * delta**2 / (2.0 * target_std.double() ** 2)).sum() / mask.sum())
    statistics = model._gradient_step(sequences)
    kl = (statistics["kl_relative"] * model.constraint_epsilons).numpy()
    expected = np.zeros_like(kl)
    if per_dim:
        expected[model.multiplier_names.index("0_gaussian/mean[1]")] = closed_form
    else:
        expected[model.multiplier_names.index("0_gaussian/mean")] = closed_form / ACTION_DIM
    np.testing.assert_allclose(kl, expected, rtol=1e-4, atol=1e-6)
