"""scripts/squash_bias.py: the recording buffer keeps each squashed pair's middle state, action and log-density."""

import numpy as np
from gymnasium import spaces

from tests.script_module import load_script

squash_bias = load_script("squash_bias")


def test_each_row_holds_the_second_step_of_its_pair_and_one_step_rows_hold_none():
    buffer = squash_bias.SecondStepRecordingBuffer(
        20, spaces.Box(-10, 10, (2,), np.float32), spaces.Box(-1, 1, (1,), np.float32), "cpu", 1, gamma=0.9
    )
    dones = [False, False, False, False, True]  # pairs (0, 1), (2, 3), then step 4 alone ends the episode
    for t in range(5):
        buffer.pending_behaviour_log_probs = np.array([-0.5 - t], dtype=np.float32)
        obs = np.array([[t, -t]], dtype=np.float32)
        buffer.add(obs, obs + 1, np.array([[0.1 * t]], np.float32), np.array([1.0]), np.array([dones[t]]), [{}])
    assert buffer.pos == 3
    np.testing.assert_allclose(buffer.second_observations[:2, 0], [[1, -1], [3, -3]])
    np.testing.assert_allclose(buffer.second_actions[:2, 0, 0], [0.1, 0.3], rtol=1e-6)
    np.testing.assert_allclose(buffer.second_log_probs[:2, 0], [-1.5, -3.5])
    assert np.isnan(buffer.second_log_probs[2, 0])
    # The squashed rows themselves are those of the parent buffer.
    np.testing.assert_allclose(buffer.observations[:3, 0, 0], [0, 2, 4])
    np.testing.assert_allclose(buffer.behaviour_log_probs[:3, 0], [-0.5, -2.5, -4.5])
