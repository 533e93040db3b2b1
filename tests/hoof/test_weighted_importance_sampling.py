import numpy as np
import pytest

from sb3_hmp.hoof.weighted_importance_sampling import (
    effective_sample_size,
    min_max_normalize,
    sum_per_trajectory,
    trajectory_ids,
    weighted_importance_sampling,
)

# Two environments, three steps. Column 0 starts a new episode at step 2, column 1 at step 1.
EPISODE_STARTS = np.array([[1, 0], [0, 1], [1, 0]], dtype=np.float32)
LOG_RATIOS = np.log(np.array([[2.0, 4.0], [0.5, 0.25], [3.0, 1.0]]))
REWARDS = np.array([[1.0, 0.0], [2.0, 4.0], [3.0, 1.0]])


def test_min_max_normalize_uses_the_batch_extremes():
    np.testing.assert_allclose(min_max_normalize(REWARDS), [[0.25, 0.0], [0.5, 1.0], [0.75, 0.25]])
    np.testing.assert_array_equal(min_max_normalize(np.full((2, 3), 7.0)), np.zeros((2, 3)))


def test_trajectory_ids_split_each_column_at_episode_starts():
    ids, count = trajectory_ids(EPISODE_STARTS, split_at_episode_starts=True)
    assert count == 4
    np.testing.assert_array_equal(ids, [[0, 2], [0, 3], [1, 3]])
    segment_ids, segment_count = trajectory_ids(EPISODE_STARTS, split_at_episode_starts=False)
    assert segment_count == 2
    np.testing.assert_array_equal(segment_ids, [[0, 1], [0, 1], [0, 1]])


def test_wis_over_episode_pieces_matches_hand_computation():
    ids, count = trajectory_ids(EPISODE_STARTS, split_at_episode_starts=True)
    log_weights = sum_per_trajectory(LOG_RATIOS, ids, count)
    returns = sum_per_trajectory(min_max_normalize(REWARDS), ids, count)
    # Pieces: env 0 steps 0-1 (w = 2 * 0.5, R = 0.25 + 0.5), env 0 step 2 (w = 3, R = 0.75),
    # env 1 step 0 (w = 4, R = 0), env 1 steps 1-2 (w = 0.25 * 1, R = 1 + 0.25).
    np.testing.assert_allclose(np.exp(log_weights), [1.0, 3.0, 4.0, 0.25])
    np.testing.assert_allclose(returns, [0.75, 0.75, 0.0, 1.25])
    expected = (1.0 * 0.75 + 3.0 * 0.75 + 4.0 * 0.0 + 0.25 * 1.25) / (1.0 + 3.0 + 4.0 + 0.25)
    assert weighted_importance_sampling(log_weights, returns) == pytest.approx(expected)
    assert effective_sample_size(log_weights) == pytest.approx(8.25**2 / (1 + 9 + 16 + 0.0625))


def test_wis_over_whole_segments_matches_hand_computation():
    ids, count = trajectory_ids(EPISODE_STARTS, split_at_episode_starts=False)
    log_weights = sum_per_trajectory(LOG_RATIOS, ids, count)
    returns = sum_per_trajectory(min_max_normalize(REWARDS), ids, count)
    # Segment weights 2 * 0.5 * 3 = 3 and 4 * 0.25 * 1 = 1, returns 1.5 and 1.25.
    assert weighted_importance_sampling(log_weights, returns) == pytest.approx((3 * 1.5 + 1 * 1.25) / 4)


def test_wis_is_computed_in_log_space():
    # exp(1000) overflows float64; the estimate only depends on the weights' ratio, here 1 : 3.
    log_weights = np.array([1000.0, 1000.0 + np.log(3.0)])
    assert weighted_importance_sampling(log_weights, np.array([1.0, 0.0])) == pytest.approx(0.25)
    assert effective_sample_size(log_weights) == pytest.approx(16 / 10)


def test_wis_keeps_a_leading_candidate_axis():
    returns = np.array([1.0, 2.0, 4.0])
    candidates = np.log(np.array([[1.0, 1.0, 2.0], [2.0, 1.0, 1.0]]))
    np.testing.assert_allclose(weighted_importance_sampling(candidates, returns), [(1 + 2 + 8) / 4, (2 + 2 + 4) / 4])


def test_equal_weights_give_the_mean_return():
    returns = np.array([3.0, -1.0, 5.0, 1.0])
    assert weighted_importance_sampling(np.zeros(4), returns) == pytest.approx(2.0)
    assert effective_sample_size(np.zeros(4)) == pytest.approx(4.0)


def test_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match="episode_starts"):
        trajectory_ids(np.zeros(5), split_at_episode_starts=True)
    ids, count = trajectory_ids(EPISODE_STARTS, split_at_episode_starts=True)
    with pytest.raises(ValueError, match="values"):
        sum_per_trajectory(np.zeros((2, 2)), ids, count)
