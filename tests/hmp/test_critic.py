"""The critic at many actions per state equals SB3's critic on repeated states, in the targets and in predict."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_hmp import HMP
from tests.hmp.test_stored_densities_and_trust_regions import QuadraticBowlEnv
from tests.hmp.toy_envs import GoalReachEnv


def repeated_state_q_values(critic, observations, actions: th.Tensor) -> th.Tensor:
    """The plain computation: every state repeated once per action, through SB3's ``ContinuousCritic.forward``."""
    n_actions = actions.shape[0]

    def repeat(values: th.Tensor) -> th.Tensor:
        return values.repeat(n_actions, *([1] * (values.dim() - 1)))

    repeated = (
        {key: repeat(value) for key, value in observations.items()} if isinstance(observations, dict) else repeat(observations)
    )
    # The plain ensemble mean of SB3's forward, one output column per Q-network.
    return th.cat(critic(repeated, actions.flatten(0, 1)), dim=-1).mean(-1).view(n_actions, -1)


def model_for(env_kind: str, n_critics: int, critic_activation_fn: type[th.nn.Module] = th.nn.ReLU) -> HMP:
    if env_kind == "dict":
        env, policy = make_vec_env(GoalReachEnv, seed=0), "MultiInputPolicy"
    else:
        env, policy = make_vec_env(QuadraticBowlEnv, seed=0), "MlpPolicy"
    return HMP(
        policy,
        env,
        learning_starts=20,
        batch_size=4,
        sequence_length=4,
        n_action_samples=6,
        gradient_steps=1,
        policy_kwargs=dict(
            components="NKCD",
            net_arch=[16],
            critic_net_arch=[32, 32],
            n_critics=n_critics,
            critic_activation_fn=critic_activation_fn,
        ),
        seed=0,
    )


@pytest.mark.parametrize("env_kind", ["box", "dict"])
@pytest.mark.parametrize("n_critics", [1, 2])
def test_q_values_at_actions_equal_the_critic_on_repeated_states(env_kind, n_critics):
    model = model_for(env_kind, n_critics).learn(80)
    sequences = model.replay_buffer.sample_sequences(4, 4)
    observations = (
        {key: value.flatten(0, 1) for key, value in sequences.observations.items()}
        if isinstance(sequences.observations, dict)
        else sequences.observations.flatten(0, 1)
    )
    actions = th.rand(7, 16, model.actor.action_dim, generator=th.Generator().manual_seed(1)) * 2 - 1
    with th.no_grad():
        expected = repeated_state_q_values(model.critic, observations, actions)
        actual = model.critic.q_values_at_actions(observations, actions)
    th.testing.assert_close(actual, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("activation", [th.nn.ReLU, th.nn.Tanh])
def test_q_values_at_actions_keep_the_critics_gradients(activation):
    # The input layer's add and the ReLUs run in place: with autograd on, the gradients must still be those of the
    # plain computation (and a critic with another activation takes the same path through its own modules).
    model = model_for("box", 2, critic_activation_fn=activation)
    generator = th.Generator().manual_seed(2)
    observations = th.randn(16, *model.observation_space.shape, generator=generator)
    actions = th.rand(7, 16, model.actor.action_dim, generator=generator) * 2 - 1
    upstream = th.randn(7, 16, generator=generator)
    assert sum(isinstance(layer, activation) for layer in model.critic.q_networks[0]) == 2
    parameters = list(model.critic.parameters())
    expected = th.autograd.grad((repeated_state_q_values(model.critic, observations, actions) * upstream).sum(), parameters)
    actual = th.autograd.grad((model.critic.q_values_at_actions(observations, actions) * upstream).sum(), parameters)
    for actual_gradient, expected_gradient in zip(actual, expected, strict=True):
        th.testing.assert_close(actual_gradient, expected_gradient, rtol=1e-5, atol=1e-5)


def test_target_evaluations_equal_the_plain_repeated_state_computation():
    model = model_for("box", 2).learn(80)
    sequences = model.replay_buffer.sample_sequences(4, 4)
    observations = sequences.observations.flatten(0, 1)
    next_observations = sequences.next_observations.flatten(0, 1)
    actions = sequences.actions.flatten(0, 1)
    th.manual_seed(5)
    _, sampled_actions, sampled_q, target_log_probs, target_q = model._target_evaluations(
        observations, actions, next_observations
    )
    with th.no_grad():
        expected_sampled_q = repeated_state_q_values(model.critic_target, next_observations, sampled_actions.clamp(-1, 1))
        expected_q = repeated_state_q_values(model.critic_target, observations, actions.clamp(-1, 1).unsqueeze(0))[0]
    th.testing.assert_close(sampled_q, expected_sampled_q, rtol=1e-5, atol=1e-5)
    th.testing.assert_close(target_q, expected_q, rtol=1e-5, atol=1e-5)
    assert sampled_q.shape == (model.n_action_samples, 16) and target_log_probs.shape == (16,)


def test_the_deterministic_action_is_the_best_rated_eligible_point_action_by_the_plain_critic():
    model = model_for("box", 2).learn(80)
    observations = th.as_tensor(np.random.default_rng(2).uniform(-1, 1, (9, 3)), dtype=th.float32)
    with th.no_grad():
        actions, chosen = model.policy.deterministic_action(observations)
        mixture = model.actor(observations)
        candidates = model.actor.component_point_actions(mixture)
        q_values = repeated_state_q_values(model.critic, observations, candidates)
        selector = mixture.selector_log_probs.exp().T
    eligible = (selector >= model.policy.deterministic_selector_threshold) | (selector == selector.max(0).values)
    states = th.arange(9)
    # Two components can offer the same point action (a centred Kumaraswamy's median and a discrete head's middle bin),
    # so the chosen index may be either of a tie: check that it is eligible and rated highest within float32 rounding.
    assert eligible[chosen, states].all()
    best_q = q_values.masked_fill(~eligible, -th.inf).max(0).values
    th.testing.assert_close(q_values[chosen, states], best_q, rtol=1e-5, atol=1e-5)
    th.testing.assert_close(actions, candidates[chosen, states])
