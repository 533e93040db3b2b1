"""RetraceReplayBuffer: two-step squashing, per-env queues, sequence masks, wrap-around and save/load."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import DictReplayBufferSamples

from sb3_hmp.common.buffers import DictRetraceReplayBuffer, RetraceReplayBuffer
from sb3_hmp.common.numerical_guards import NonFiniteValueError

GAMMA = 0.9


def make_buffer(buffer_size=50, n_envs=1, squash_steps=2):
    observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)
    return RetraceReplayBuffer(
        buffer_size, observation_space, action_space, "cpu", n_envs, squash_steps=squash_steps, gamma=GAMMA
    )


def step(buffer, obs, next_obs, action, reward, done, truncated, log_prob):
    buffer.pending_behaviour_log_probs = np.asarray(log_prob, dtype=np.float32)
    infos = [{"TimeLimit.truncated": bool(t)} for t in truncated]
    buffer.add(
        np.asarray(obs, np.float32),
        np.asarray(next_obs, np.float32),
        np.asarray(action, np.float32).reshape(-1, 1),
        np.asarray(reward, np.float32),
        np.asarray(done, np.float32),
        infos,
    )


def test_two_steps_are_squashed_into_one_transition():
    buffer = make_buffer()
    states = [[float(t), 0.0] for t in range(6)]
    rewards = [1.0, 2.0, 3.0, 4.0, 5.0]
    dones = [False, False, False, False, True]  # a terminal episode of odd length 5
    for t in range(5):
        step(buffer, [states[t]], [states[t + 1]], [0.1 * t], [rewards[t]], [dones[t]], [False], [-0.5 - t])
    assert buffer.pos == 3
    np.testing.assert_allclose(buffer.rewards[:3, 0], [1 + GAMMA * 2, 3 + GAMMA * 4, 5], rtol=1e-6)
    np.testing.assert_allclose(buffer.discounts[:3, 0], [GAMMA**2, GAMMA**2, GAMMA], rtol=1e-6)
    np.testing.assert_allclose(buffer.observations[:3, 0, 0], [0, 2, 4])
    np.testing.assert_allclose(buffer.next_observations[:3, 0, 0], [2, 4, 5])
    np.testing.assert_allclose(buffer.actions[:3, 0, 0], [0.0, 0.2, 0.4], rtol=1e-6)
    np.testing.assert_allclose(buffer.behaviour_log_probs[:3, 0], [-0.5, -2.5, -4.5])
    np.testing.assert_allclose(buffer.dones[:3, 0], [0, 0, 1])


def test_squash_length_one_stores_every_step():
    buffer = make_buffer(squash_steps=1)
    for t in range(4):
        step(buffer, [[t, 0]], [[t + 1, 0]], [0.0], [t], [False], [False], [0.0])
    assert buffer.pos == 4
    np.testing.assert_allclose(buffer.discounts[:4, 0], GAMMA)


def test_out_of_phase_envs_keep_their_own_order():
    buffer = make_buffer(n_envs=2)
    # env 0 ends an episode after 1 step, env 1 never does: their squashed transitions stay in order per column.
    for t in range(6):
        done = [t in (0, 3), False]
        step(buffer, [[t, 0], [t, 1]], [[t + 1, 0], [t + 1, 1]], [0.0, 0.0], [1.0, 1.0], done, [False, False], [0.0, 0.0])
    np.testing.assert_allclose(buffer.observations[: buffer.pos, 1, 0], [0, 2, 4])
    np.testing.assert_allclose(buffer.observations[: buffer.pos, 0, 0], [0, 1, 3])
    assert len(buffer._finished[0]) == 1 and len(buffer._finished[1]) == 0  # env 0 is one transition ahead


def test_truncation_is_stored_as_timeout_and_not_termination():
    buffer = make_buffer()
    step(buffer, [[0, 0]], [[1, 0]], [0.0], [1.0], [False], [False], [0.0])
    step(buffer, [[1, 0]], [[2, 0]], [0.0], [1.0], [True], [True], [0.0])
    sequences = buffer.sample_sequences(4, 3)
    assert sequences.terminations[:, 0].sum() == 0
    assert buffer.timeouts[0, 0] == 1


def fill_random(buffer, n_steps, rng):
    """Random episodes with terminations and truncations; observations are (step id, env) so rows can be identified."""
    n_envs = buffer.n_envs
    for t in range(n_steps):
        done = rng.random(n_envs) < 0.08
        truncated = done & (rng.random(n_envs) < 0.5)
        obs = np.stack([np.full(n_envs, t), np.arange(n_envs)], axis=1)
        next_obs = obs + np.array([0.5, 0.0])
        step(
            buffer,
            obs,
            next_obs,
            rng.uniform(-1.5, 1.5, n_envs),
            rng.normal(size=n_envs),
            done,
            truncated,
            rng.normal(-1.0, 0.3, n_envs),
        )


@pytest.mark.parametrize("n_envs, n_steps", [(1, 40), (2, 200), (3, 500)])
def test_sequences_never_cross_the_write_head_or_an_episode_end(n_envs, n_steps):
    rng = np.random.default_rng(n_envs)
    buffer = make_buffer(buffer_size=37, n_envs=n_envs)
    fill_random(buffer, n_steps, rng)
    sequences = buffer.sample_sequences(256, 10)
    mask = sequences.mask.numpy().astype(bool)
    obs_ids = sequences.observations[..., 0].numpy()
    newest_ids = buffer.observations[(buffer.pos - 1) % buffer.buffer_size, :, 0]
    for b in range(256):
        valid = np.flatnonzero(mask[b])
        assert valid.tolist() == list(range(len(valid)))  # a prefix
        env = int(sequences.observations[b, 0, 1])
        ids = obs_ids[b, valid]
        assert np.all(np.diff(ids) > 0)  # time only moves forward inside a window
        assert not np.any(ids[:-1] == newest_ids[env])  # nothing after the newest transition
        assert not np.any(sequences.terminations[b, valid[:-1]].numpy() > 0)
        ends = buffer.dones[:, env] > 0
        episode_end_ids = set(buffer.observations[ends, env, 0].tolist())
        assert not any(i in episode_end_ids for i in ids[:-1])
        assert sequences.continues[b, valid[:-1]].all() and sequences.continues[b, valid[-1]] == 0


def test_save_and_load_keep_behaviour_log_probs(tmp_path):
    from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl

    buffer = make_buffer(n_envs=2)
    fill_random(buffer, 60, np.random.default_rng(3))
    save_to_pkl(tmp_path / "buffer.pkl", buffer)
    loaded = load_from_pkl(tmp_path / "buffer.pkl")
    np.testing.assert_array_equal(loaded.behaviour_log_probs, buffer.behaviour_log_probs)
    np.testing.assert_array_equal(loaded.discounts, buffer.discounts)
    assert loaded.pos == buffer.pos


def test_extend_without_log_probs_stores_nan():
    buffer = make_buffer(squash_steps=1)
    buffer.extend(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 1)), np.ones(1), np.zeros(1), [{}])
    assert np.isnan(buffer.behaviour_log_probs[0, 0])


def test_bad_buffer_arguments_are_rejected():
    with pytest.raises(ValueError, match="squash_steps"):
        make_buffer(squash_steps=0)
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        RetraceReplayBuffer(10, spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (1,)), optimize_memory_usage=True)


def test_a_reset_outside_an_episode_end_cuts_the_sequences():
    buffer = make_buffer(squash_steps=1)
    for t in range(3):
        step(buffer, [[t, 0]], [[t + 1, 0]], [0.0], [1.0], [False], [False], [0.0])
    buffer.drop_unfinished_transitions()  # e.g. learn() resets the envs mid-episode
    for t in range(10, 13):
        step(buffer, [[t, 0]], [[t + 1, 0]], [0.0], [1.0], [False], [False], [0.0])
    assert buffer.dones[2, 0] == 1 and buffer.timeouts[2, 0] == 1  # a truncation: bootstraps, never crossed
    sequences = buffer.sample_sequences(64, 6)
    for b in range(64):
        ids = sequences.observations[b, sequences.mask[b] > 0, 0]
        assert not ((ids < 10).any() and (ids >= 10).any())


def _step_both(buffer, t, dones):
    observations = [[t, 0], [t, 1]]
    next_observations = [[t + 1, 0], [t + 1, 1]]
    step(buffer, observations, next_observations, [0.0, 0.0], [1.0, 1.0], dones, [False, False], [0.0, 0.0])


@pytest.mark.parametrize("queued_transition_terminates", [True, False])
def test_a_reset_keeps_a_queued_termination_and_truncates_a_queued_pair(queued_transition_terminates):
    # Env 1's transition is finished but waits in its queue for env 0, whose pair is half-squashed when the envs
    # are reset: a terminal stays terminal (no bootstrap from it), an unfinished episode ends as a truncation.
    buffer = make_buffer(n_envs=2)
    if queued_transition_terminates:
        _step_both(buffer, 0, [False, False])
        _step_both(buffer, 1, [False, False])  # row 0 is written, mid-episode for both envs
        _step_both(buffer, 2, [False, True])  # env 1's one-step terminal transition waits for env 0's pair
    else:
        _step_both(buffer, 0, [False, True])
        _step_both(buffer, 1, [False, False])  # row 0 is written; env 1 is one step into its next pair
        _step_both(buffer, 2, [False, False])  # env 1's pair is finished, env 0 is one step into its next pair
    row = buffer.pos
    written_ends = (buffer.dones[row - 1, 1], buffer.timeouts[row - 1, 1])
    buffer.drop_unfinished_transitions()
    _step_both(buffer, 10, [False, False])
    _step_both(buffer, 11, [False, False])
    assert buffer.pos == row + 1
    # Env 1's row before its queued transition keeps its end: the cut goes after the env's last transition. Env 0's
    # half-squashed pair is dropped, so its newest written transition is the one cut.
    assert (buffer.dones[row - 1, 1], buffer.timeouts[row - 1, 1]) == written_ends
    assert buffer.dones[row - 1, 0] == 1 and buffer.timeouts[row - 1, 0] == 1
    assert buffer.dones[row, 1] == 1
    assert buffer.timeouts[row, 1] == (0 if queued_transition_terminates else 1)


DICT_SPACE = spaces.Dict(
    {"ids": spaces.Box(-np.inf, np.inf, (2,), np.float32), "grid": spaces.Box(-np.inf, np.inf, (2, 3), np.float32)}
)


def _as_dict(observations):
    """The Dict observation of the array observation (step id, env): ``ids`` as is, ``grid`` a matrix made from it."""
    observations = np.asarray(observations, np.float32)
    grid = observations[:, :, None] * np.array([1.0, 10.0, 100.0], np.float32)  # [n_envs, 2, 3]
    return {"ids": observations, "grid": grid}


class _DictStepper:
    """Feeds a DictRetraceReplayBuffer the Dict form of every step given to a plain buffer by ``step``."""

    def __init__(self, plain, dict_buffer):
        self.plain, self.dict_buffer = plain, dict_buffer
        self.pending_behaviour_log_probs = None

    def add(self, obs, next_obs, action, reward, done, infos):
        for buffer in (self.plain, self.dict_buffer):
            buffer.pending_behaviour_log_probs = self.pending_behaviour_log_probs
        self.dict_buffer.add(_as_dict(obs), _as_dict(next_obs), action, reward, done, infos)
        self.plain.add(obs, next_obs, action, reward, done, infos)

    def __getattr__(self, name):
        return getattr(self.plain, name)


@pytest.mark.parametrize("n_envs, n_steps", [(1, 40), (3, 300)])
def test_dict_observations_are_stored_per_key_with_the_same_sequences(n_envs, n_steps):
    plain = make_buffer(buffer_size=37, n_envs=n_envs)
    dict_buffer = DictRetraceReplayBuffer(37, DICT_SPACE, plain.action_space, "cpu", n_envs, squash_steps=2, gamma=GAMMA)
    fill_random(_DictStepper(plain, dict_buffer), n_steps, np.random.default_rng(n_envs))
    assert dict_buffer.observations["grid"].shape == (plain.buffer_size, n_envs, 2, 3)
    np.testing.assert_array_equal(dict_buffer.observations["ids"], plain.observations)
    np.testing.assert_array_equal(dict_buffer.next_observations["ids"], plain.next_observations)
    np.testing.assert_array_equal(dict_buffer.behaviour_log_probs, plain.behaviour_log_probs)
    assert not np.isnan(dict_buffer.behaviour_log_probs[: dict_buffer.pos]).any()

    np.random.seed(5)
    expected = plain.sample_sequences(64, 6)
    np.random.seed(5)
    sequences = dict_buffer.sample_sequences(64, 6)
    for name in ("actions", "rewards", "discounts", "terminations", "continues", "behaviour_log_probs", "mask"):
        # Rows past the write head are masked and hold NaN behaviour log-probs in both.
        th.testing.assert_close(getattr(sequences, name), getattr(expected, name), rtol=0, atol=0, equal_nan=True)
    for field in ("observations", "next_observations"):
        by_key = getattr(sequences, field)
        assert set(by_key) == {"ids", "grid"} and by_key["grid"].shape == (64, 6, 2, 3)
        assert th.equal(by_key["ids"], getattr(expected, field))
        assert th.equal(by_key["grid"][..., 1, 2], 100.0 * getattr(expected, field)[..., 1])

    samples = dict_buffer.sample(16)  # SB3's one-step API
    assert isinstance(samples, DictReplayBufferSamples) and samples.observations["grid"].shape == (16, 2, 3)
    assert samples.discounts is not None
    distance_to_gamma_powers = np.abs(samples.discounts.numpy() - np.array([GAMMA**2, GAMMA])).min(axis=1)
    assert distance_to_gamma_powers.max() < 1e-6


def test_buffer_classes_name_the_one_for_the_observation_space():
    with pytest.raises(ValueError, match="RetraceReplayBuffer: observation space Dict is stored by DictRetraceReplayBuffer"):
        RetraceReplayBuffer(10, DICT_SPACE, spaces.Box(-1, 1, (1,)))
    with pytest.raises(ValueError, match="DictRetraceReplayBuffer: observation space Box is stored by RetraceReplayBuffer"):
        DictRetraceReplayBuffer(10, spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (1,)))


def test_a_non_finite_dict_observation_names_its_key_and_is_not_stored():
    buffer = DictRetraceReplayBuffer(10, DICT_SPACE, spaces.Box(-1, 1, (1,)), "cpu", 1, squash_steps=1, gamma=GAMMA)
    next_obs = _as_dict([[1.0, 0.0]])
    next_obs["grid"][0, 1, 2] = np.nan
    with pytest.raises(NonFiniteValueError, match=r"non-finite next observation\['grid'\] \(1 NaN\) returned by env.step"):
        buffer.add(_as_dict([[0.0, 0.0]]), next_obs, np.zeros((1, 1)), np.ones(1), np.zeros(1), [{}])
    assert buffer.pos == 0 and not buffer._finished[0]
