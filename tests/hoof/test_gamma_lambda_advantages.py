import numpy as np
import pytest

from sb3_hmp.hoof.gamma_lambda_advantages import gamma_lambda_advantages


def test_matches_a_hand_computed_recursion_for_two_candidates():
    # One environment, three steps, the episode ends after step 1 (so step 2 starts a new one).
    rewards = np.array([[1.0, 2.0, 3.0]])[:, :, None].repeat(2, axis=0)
    values = np.array([[0.5, 1.0, 2.0], [0.0, 0.0, 0.0]])[:, :, None]
    last_values = np.array([[4.0], [1.0]])
    next_dones = np.array([[0.0], [1.0], [0.0]])
    gammas, lambdas = np.array([0.9, 0.5]), np.array([0.8, 1.0])
    advantages = gamma_lambda_advantages(rewards, values, last_values, next_dones, gammas, lambdas)

    # Candidate 0: delta_2 = 3 + 0.9 * 4 - 2 = 4.6; delta_1 = 2 - 1 = 1 (terminal); delta_0 = 1 + 0.9 * 1 - 0.5 = 1.4.
    assert advantages[0, :, 0] == pytest.approx([1.4 + 0.9 * 0.8 * 1.0, 1.0, 4.6])
    # Candidate 1: delta_2 = 3 + 0.5 * 1 = 3.5; delta_1 = 2; delta_0 = 1; A_0 = 1 + 0.5 * 1 * 2 = 2.
    assert advantages[1, :, 0] == pytest.approx([2.0, 2.0, 3.5])


def test_lambda_one_gives_discounted_returns_minus_values():
    rng = np.random.default_rng(0)
    rewards = rng.normal(size=(1, 6, 2))
    values = rng.normal(size=(1, 6, 2))
    last_values = rng.normal(size=(1, 2))
    gamma = 0.95
    advantages = gamma_lambda_advantages(rewards, values, last_values, np.zeros((6, 2)), np.array([gamma]), np.array([1.0]))
    discounts = gamma ** np.arange(6)
    expected_first = (discounts[:, None] * rewards[0]).sum(axis=0) + gamma**6 * last_values[0] - values[0, 0]
    np.testing.assert_allclose(advantages[0, 0], expected_first)


def test_shape_mismatch_is_rejected():
    with pytest.raises(ValueError, match="gammas"):
        gamma_lambda_advantages(
            np.zeros((2, 3, 1)), np.zeros((2, 3, 1)), np.zeros((2, 1)), np.zeros((3, 1)), np.ones(3), np.ones(2)
        )
