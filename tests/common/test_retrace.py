"""Retrace targets on sampled windows equal a plain reference loop over the raw stored transitions."""

import numpy as np
import pytest
import torch as th

from sb3_hmp.common.retrace import retrace_targets
from tests.common.test_buffers import fill_random, make_buffer
from tests.inductor import needs_cpp_compiler

LAMBDA = 0.9


def state_value(next_obs):  # an arbitrary V(s')
    return np.sin(next_obs[..., 0]) + 0.1 * next_obs[..., 1]


def action_value(obs, action):  # an arbitrary Q'(s, a)
    return np.cos(obs[..., 0]) + action[..., 0] ** 2


def target_log_prob(obs, action):  # an arbitrary log pi'(a|s)
    return -0.5 * (action[..., 0] - 0.1 * np.sin(obs[..., 0])) ** 2


def reference_target(buffer, start_row, env, length):
    """G_0 of the window starting at start_row, walking the stored arrays one transition at a time."""
    newest = (buffer.pos - 1) % buffer.buffer_size
    rows = []
    for t in range(length):
        row = (start_row + t) % buffer.buffer_size
        rows.append(row)
        if buffer.dones[row, env] or row == newest:
            break
    targets = [0.0] * len(rows)
    for k in reversed(range(len(rows))):
        row = rows[k]
        terminal = buffer.dones[row, env] and not buffer.timeouts[row, env]
        value = state_value(buffer.next_observations[row, env])
        if k + 1 < len(rows):
            following = rows[k + 1]
            obs, action = buffer.observations[following, env], buffer.actions[following, env]
            ratio = np.exp(target_log_prob(obs, action) - buffer.behaviour_log_probs[following, env])
            trace = LAMBDA * min(1.0, ratio)
            value += trace * (targets[k + 1] - action_value(obs, action))
        targets[k] = buffer.rewards[row, env] + buffer.discounts[row, env] * (0.0 if terminal else value)
    return targets


@pytest.mark.parametrize("n_envs", [1, 2])
def test_retrace_targets_match_the_reference_loop(n_envs):
    rng = np.random.default_rng(7)
    buffer = make_buffer(buffer_size=41, n_envs=n_envs)
    fill_random(buffer, 300, rng)  # wraps around several times
    length = 10
    sequences = buffer.sample_sequences(128, length)
    obs, actions, next_obs = (
        x.numpy().astype(np.float64) for x in (sequences.observations, sequences.actions, sequences.next_observations)
    )
    q_next = np.zeros((128, length))
    q_next[:, :-1] = action_value(obs[:, 1:], actions[:, 1:])
    log_ratio = target_log_prob(obs, actions) - sequences.behaviour_log_probs.numpy()
    next_log_ratio = np.full((128, length), -np.inf)
    next_log_ratio[:, :-1] = log_ratio[:, 1:]
    targets = retrace_targets(
        sequences.rewards.double(),
        sequences.discounts.double(),
        sequences.terminations.double(),
        sequences.continues.double(),
        th.tensor(state_value(next_obs)),
        th.tensor(q_next),
        th.tensor(next_log_ratio),
        LAMBDA,
    ).numpy()

    ids = {(float(buffer.observations[row, env, 0]), env): row for row in range(buffer.n_stored()) for env in range(n_envs)}
    mask = sequences.mask.numpy().astype(bool)
    for b in range(128):
        env = int(obs[b, 0, 1])
        expected = reference_target(buffer, ids[(obs[b, 0, 0], env)], env, length)
        np.testing.assert_allclose(targets[b, mask[b]], expected, rtol=1e-5, atol=1e-5)


def test_lambda_zero_gives_one_step_expected_sarsa_targets():
    rewards = th.tensor([[1.0, 2.0, 3.0]])
    discounts = th.full((1, 3), 0.9)
    values = th.tensor([[10.0, 20.0, 30.0]])
    targets = retrace_targets(
        rewards, discounts, th.zeros(1, 3), th.tensor([[1.0, 1.0, 0.0]]), values, th.full((1, 3), 5.0), th.zeros(1, 3), 0.0
    )
    assert th.allclose(targets, rewards + 0.9 * values)


def test_on_policy_lambda_one_sums_the_discounted_rewards():
    # With pi == mu, lambda = 1 and Q' == V at the next step, Retrace telescopes to the discounted return + V(s_T).
    rewards = th.tensor([[1.0, 2.0, 3.0]])
    values = th.tensor([[4.0, 5.0, 6.0]])
    q_next = th.tensor([[4.0, 5.0, 0.0]])
    targets = retrace_targets(
        rewards, th.full((1, 3), 0.5), th.zeros(1, 3), th.tensor([[1.0, 1.0, 0.0]]), values, q_next, th.zeros(1, 3), 1.0
    )
    assert targets[0, 0].item() == pytest.approx(1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 6)


def plain_retrace(rewards, discounts, terminations, continues, values, next_q, next_log_ratios, retrace_lambda):
    """Eq. (10) one window and one step at a time, reading the next column only where the window continues."""
    batch, length = rewards.shape
    targets = np.zeros((batch, length))
    for b in range(batch):
        following = 0.0
        for t in reversed(range(length)):
            bootstrap = values[b, t]
            if continues[b, t] > 0:
                trace = retrace_lambda * min(1.0, np.exp(next_log_ratios[b, t]))
                bootstrap += trace * (following - next_q[b, t])
            targets[b, t] = rewards[b, t] + discounts[b, t] * (1.0 - terminations[b, t]) * bootstrap
            following = targets[b, t]
    return targets


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=needs_cpp_compiler)])
def test_a_trace_cut_at_any_position_ignores_whatever_its_next_column_holds(compiled):
    # One window per cut position; at a cut the next ratio and Q' hold -inf, inf or NaN, as a missing behaviour
    # density or another episode leaves them. Compiled kernels turn any arithmetic on them into NaN.
    rng = np.random.default_rng(0)
    length = 6
    batch = length
    continues = np.ones((batch, length))
    continues[:, -1] = 0.0
    for b in range(batch - 1):
        continues[b, b] = 0.0  # window b is cut after step b; the last window only at its end
    garbage = np.array([-np.inf, np.inf, np.nan])
    next_log_ratios = rng.normal(0.0, 1.0, (batch, length))
    next_q = rng.normal(0.0, 3.0, (batch, length))
    cut = continues == 0
    next_log_ratios[cut] = garbage[rng.integers(0, 3, cut.sum())]
    next_q[cut] = garbage[rng.integers(0, 3, cut.sum())]
    rewards, values = rng.normal(size=(batch, length)), rng.normal(size=(batch, length))
    discounts = np.full((batch, length), 0.97)
    terminations = (rng.random((batch, length)) < 0.1).astype(float)
    arrays = (rewards, discounts, terminations, continues, values, next_q, next_log_ratios)
    function = th.compile(retrace_targets, dynamic=False) if compiled else retrace_targets
    targets = function(*(th.tensor(a, dtype=th.float32) for a in arrays), LAMBDA).numpy()
    expected = plain_retrace(*(np.where(cut, 0.0, a) if a is next_q or a is next_log_ratios else a for a in arrays), LAMBDA)
    assert np.isfinite(targets).all()
    np.testing.assert_allclose(targets, expected, rtol=1e-5, atol=1e-5)
