"""Replay of squashed transitions with behaviour log-probabilities, sampled as masked sequences for Retrace."""

from collections import deque
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples, TensorDict
from stable_baselines3.common.vec_env import VecNormalize

from sb3_hmp.common.numerical_guards import check_finite_transition

# Observations are an array, or (for Dict observation spaces) a dict of arrays with one entry per key.
Observations = np.ndarray | dict[str, np.ndarray]


def _map(function: Any, observations: Any) -> Any:
    """Apply ``function`` to an array of observations, or to each key's array of a dict."""
    if isinstance(observations, dict):
        return {key: function(value) for key, value in observations.items()}
    return function(observations)


class RetraceSequenceSamples(NamedTuple):
    """A batch of B windows of T consecutive stored transitions from one env each; ``mask`` marks real steps."""

    observations: th.Tensor | TensorDict  # [B, T, *obs_shape], or one such tensor per key of a Dict space
    actions: th.Tensor  # [B, T, D], raw behaviour samples in the normalized action space
    next_observations: th.Tensor | TensorDict  # [B, T, *obs_shape] (per key)
    rewards: th.Tensor  # [B, T], squashed: r_t + gamma r_{t+1} + ...
    discounts: th.Tensor  # [B, T], gamma^n for a transition that squashes n env steps
    terminations: th.Tensor  # [B, T], 1 where the next state is terminal (truncations excluded)
    continues: th.Tensor  # [B, T], 1 where step t + 1 is the successor of step t inside the window
    behaviour_log_probs: th.Tensor  # [B, T], log mu(a_t|s_t); NaN where it was not recorded
    mask: th.Tensor  # [B, T], 1 for steps up to and including the first episode end or the write head


class RetraceReplayBuffer(ReplayBuffer):
    """
    SB3 ``ReplayBuffer`` that squashes ``squash_steps`` consecutive env steps into one stored transition
    (r_t + gamma r_{t+1}, discount gamma^2, next state s_{t+2}; HMP paper section 4.2), stores the behaviour
    log-density of each action, and samples [batch, length] sequences with validity masks for Retrace.

    Squashing is per env: an env whose episode ends mid-way stores a shorter transition. Finished transitions wait in a
    per-env queue until every env has one, because SB3's buffer writes one row for all envs at a time; the rows of
    column i are therefore env i's transitions in order. Sequences never cross the write head, and are masked after the
    first termination or truncation.

    Dict observation spaces are stored by the subclass ``DictRetraceReplayBuffer``.

    :param buffer_size: Max number of stored (squashed) transitions.
    :param observation_space: Observation space.
    :param action_space: Action space.
    :param device: PyTorch device.
    :param n_envs: Number of parallel environments.
    :param optimize_memory_usage: Must be False: a truncated episode's last transition bootstraps from its final
        observation, which the next row (the next episode's reset observation) would overwrite.
    :param handle_timeout_termination: Treat TimeLimit truncation as non-terminal (must be True).
    :param squash_steps: Env steps per stored transition (1 disables squashing).
    :param gamma: Discount used to squash rewards.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        squash_steps: int = 2,
        gamma: float = 0.99,
    ) -> None:
        name = type(self).__name__
        if optimize_memory_usage:
            raise ValueError(
                f"{name}: optimize_memory_usage=True is not supported, because a truncated episode's last transition "
                "bootstraps from its final observation, which the next row (the next episode's reset observation) "
                "would overwrite. Set it to False (HMP(optimize_memory_usage=False), the default)."
            )
        is_dict_buffer = isinstance(self, DictReplayBuffer)
        if isinstance(observation_space, spaces.Dict) != is_dict_buffer:
            fix = "DictRetraceReplayBuffer" if isinstance(observation_space, spaces.Dict) else "RetraceReplayBuffer"
            raise ValueError(
                f"{name}: observation space {type(observation_space).__name__} is stored by {fix}. Use that class, or "
                "leave HMP's replay_buffer_class out to get it."
            )
        if not handle_timeout_termination:
            raise ValueError("RetraceReplayBuffer: handle_timeout_termination must be True for correct bootstrapping.")
        if isinstance(squash_steps, bool) or not isinstance(squash_steps, int) or squash_steps < 1:
            raise ValueError(f"squash_steps must be an integer >= 1, got {squash_steps!r}. Use 1 to disable squashing.")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, True)
        self.squash_steps = squash_steps
        self.gamma = gamma
        self.behaviour_log_probs = np.full((self.buffer_size, self.n_envs), np.nan, dtype=np.float32)
        self.discounts = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        # Set by the algorithm right before ``add``; None (e.g. from ``extend``) stores NaN, which cuts the trace.
        self.pending_behaviour_log_probs: np.ndarray | None = None
        self._squashing: list[dict[str, Any] | None] = [None] * self.n_envs
        self._finished: list[deque[dict[str, Any]]] = [deque() for _ in range(self.n_envs)]

    def add(  # type: ignore[override]
        self,
        obs: Observations,
        next_obs: Observations,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        log_probs = self.pending_behaviour_log_probs
        self.pending_behaviour_log_probs = None
        if isinstance(infos, dict):  # ``ReplayBuffer.extend`` hands over one env's info dict
            infos = [infos]
        obs, next_obs = _map(np.asarray, obs), _map(np.asarray, next_obs)
        action = np.asarray(action).reshape((self.n_envs, self.action_dim))
        reward, done = np.asarray(reward).reshape(self.n_envs), np.asarray(done).reshape(self.n_envs)
        check_finite_transition(obs, next_obs, action, reward)
        for env in range(self.n_envs):
            timeout = bool(infos[env].get("TimeLimit.truncated", False))
            step = self._squashing[env]
            if step is None:
                step = {
                    "obs": _map(lambda values, env=env: np.array(values[env]), obs),
                    "action": np.array(action[env]),
                    "log_prob": np.nan if log_probs is None else float(np.asarray(log_probs).reshape(-1)[env]),
                    "reward": 0.0,
                    "discount": 1.0,
                    "n_steps": 0,
                }
            step["reward"] += step["discount"] * float(reward[env])
            step["discount"] *= self.gamma
            step["n_steps"] += 1
            step.update(
                next_obs=_map(lambda values, env=env: np.array(values[env]), next_obs), done=bool(done[env]), timeout=timeout
            )
            if step["done"] or step["n_steps"] == self.squash_steps:
                self._finished[env].append(step)
                step = None
            self._squashing[env] = step
        while all(self._finished):
            self._write_row([queue.popleft() for queue in self._finished])

    def _write_row(self, steps: list[dict[str, Any]]) -> None:
        self.behaviour_log_probs[self.pos] = [step["log_prob"] for step in steps]
        self.discounts[self.pos] = [step["discount"] for step in steps]
        super().add(
            self._stack([step["obs"] for step in steps]),  # type: ignore[arg-type]
            self._stack([step["next_obs"] for step in steps]),  # type: ignore[arg-type]
            np.stack([step["action"] for step in steps]),
            np.array([step["reward"] for step in steps], dtype=np.float32),
            np.array([step["done"] for step in steps], dtype=np.float32),
            [{"TimeLimit.truncated": step["timeout"]} for step in steps],
        )

    @staticmethod
    def _stack(observations: list[Any]) -> Observations:
        """:return: One row of observations of every env, from each env's own (a dict is stacked per key)."""
        if isinstance(observations[0], dict):
            return {key: np.stack([item[key] for item in observations]) for key in observations[0]}
        return np.stack(observations)

    def _stored(self, storage: Observations, rows: np.ndarray, cols: np.ndarray, env: VecNormalize | None) -> Any:
        """:return: The observations at ``[rows, cols]`` (per key for a dict), normalized by ``env`` if given."""
        return self._normalize_obs(_map(lambda values: values[rows, cols], storage), env)

    def drop_unfinished_transitions(self) -> None:
        """
        Forget transitions still being squashed and end each env's last transition as a truncation (a termination
        stays one), for when the envs are reset outside an episode end (a new ``learn``, a resume): no sequence may
        run from the old episode into the new one.
        """
        self._squashing = [None] * self.n_envs
        newest_row = (self.pos - 1) % self.buffer_size
        for env, queue in enumerate(self._finished):
            if queue:
                if not queue[-1]["done"]:  # a queued termination stays one: it must not bootstrap
                    queue[-1].update(done=True, timeout=True)
            elif self.n_stored() > 0 and not self.dones[newest_row, env]:
                self.dones[newest_row, env] = 1.0
                self.timeouts[newest_row, env] = 1.0

    def n_stored(self) -> int:
        """:return: Number of rows written."""
        return self.buffer_size if self.full else self.pos

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> ReplayBufferSamples | DictReplayBufferSamples:
        # The one-step API of SB3, with the per-transition discount gamma^n that squashing needs.
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        observations = _map(self.to_torch, self._stored(self.observations, batch_inds, env_indices, env))
        next_observations = _map(self.to_torch, self._stored(self.next_observations, batch_inds, env_indices, env))
        samples_class = DictReplayBufferSamples if isinstance(observations, dict) else ReplayBufferSamples
        return samples_class(
            observations=observations,
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations=next_observations,
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env)),
            discounts=self.to_torch(self.discounts[batch_inds, env_indices].reshape(-1, 1)),
        )

    def sample_sequences(
        self, batch_size: int, sequence_length: int, env: VecNormalize | None = None
    ) -> RetraceSequenceSamples:
        """
        :param batch_size: Number of windows B.
        :param sequence_length: Window length T.
        :param env: VecNormalize wrapper whose statistics normalize observations and rewards.
        :return: B windows of T transitions with masks.
        """
        upper = self.n_stored()
        if upper == 0:
            raise RuntimeError("RetraceReplayBuffer: cannot sample before any transition was stored.")
        starts = np.random.randint(0, upper, size=batch_size)
        env_indices = np.random.randint(0, self.n_envs, size=batch_size)
        rows = (starts[:, None] + np.arange(sequence_length)) % self.buffer_size  # [B, T]
        cols = np.broadcast_to(env_indices[:, None], rows.shape)

        newest_row = (self.pos - 1) % self.buffer_size
        boundaries = (self.dones[rows, cols] > 0) | (rows == newest_row)
        mask = np.ones(rows.shape, dtype=bool)
        mask[:, 1:] = np.cumprod(~boundaries[:, :-1], axis=1).astype(bool)
        continues = np.zeros(rows.shape, dtype=bool)
        continues[:, :-1] = mask[:, 1:]
        terminations = self.dones[rows, cols] * (1.0 - self.timeouts[rows, cols])

        def to_torch(array: np.ndarray) -> th.Tensor:
            return self.to_torch(np.asarray(array, dtype=np.float32))

        rewards = self._normalize_reward(self.rewards[rows, cols], env)
        return RetraceSequenceSamples(
            observations=_map(to_torch, self._stored(self.observations, rows, cols, env)),
            actions=to_torch(self.actions[rows, cols]),
            next_observations=_map(to_torch, self._stored(self.next_observations, rows, cols, env)),
            rewards=to_torch(rewards),
            discounts=to_torch(self.discounts[rows, cols]),
            terminations=to_torch(terminations),
            continues=to_torch(continues),
            behaviour_log_probs=to_torch(self.behaviour_log_probs[rows, cols]),
            mask=to_torch(mask),
        )


class DictRetraceReplayBuffer(RetraceReplayBuffer, DictReplayBuffer):  # type: ignore[misc]
    """
    ``RetraceReplayBuffer`` for Dict observation spaces: SB3's ``DictReplayBuffer`` layout (one
    [buffer_size, n_envs, *key_shape] array per key for the observations and for the next observations), with the
    same squashing, behaviour log-probabilities and masked sequence sampling; sequences hold one tensor per key.

    :param buffer_size: Max number of stored (squashed) transitions.
    :param observation_space: A ``gymnasium.spaces.Dict`` observation space.
    :param action_space: Action space.
    :param device: PyTorch device.
    :param n_envs: Number of parallel environments.
    :param optimize_memory_usage: Must be False.
    :param handle_timeout_termination: Treat TimeLimit truncation as non-terminal (must be True).
    :param squash_steps: Env steps per stored transition (1 disables squashing).
    :param gamma: Discount used to squash rewards.
    """

    observation_space: spaces.Dict
    observations: dict[str, np.ndarray]  # type: ignore[assignment]
    next_observations: dict[str, np.ndarray]  # type: ignore[assignment]
