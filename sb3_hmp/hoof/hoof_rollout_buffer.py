"""Rollout buffer that keeps the raw rewards and episode boundaries HOOF's off-policy estimate needs."""

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.buffers import RolloutBuffer


class HOOFRolloutBuffer(RolloutBuffer):
    """
    SB3's ``RolloutBuffer`` plus the data that SB3 overwrites or drops before ``train()`` runs.

    ``collect_rollouts`` adds ``gamma * V(terminal_obs)`` to the reward of truncated steps in place and never stores the
    final values and dones. HOOF scores candidates on raw rewards, and HOOF-TNPG needs the truncated episodes' terminal
    observations to bootstrap with each candidate's own ``(gamma, lambda)``. :class:`RawRewardRecorder` fills
    :meth:`record_step` right after every environment step.

    Constructor arguments are those of :class:`stable_baselines3.common.buffers.RolloutBuffer`.
    """

    raw_rewards: np.ndarray
    truncated: np.ndarray
    terminal_observations: dict[tuple[int, int], np.ndarray]
    last_values: np.ndarray
    last_dones: np.ndarray

    def reset(self) -> None:
        super().reset()
        self.raw_rewards = np.zeros((self.buffer_size, self.n_envs), dtype=np.float64)
        self.truncated = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
        self.terminal_observations = {}
        self.last_values = np.zeros(self.n_envs, dtype=np.float32)
        self.last_dones = np.zeros(self.n_envs, dtype=bool)

    def record_step(self, raw_rewards: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """
        Store the raw rewards of the step about to be added, and the terminal observation of every truncated episode.

        :param raw_rewards: ``[n_envs]`` rewards before any normalisation or timeout bootstrap
        :param dones: ``[n_envs]`` episode ends
        :param infos: per-environment info dicts of the step
        """
        self.raw_rewards[self.pos] = raw_rewards
        for env_index, done in enumerate(dones):
            info = infos[env_index]
            if done and info.get("TimeLimit.truncated", False) and info.get("terminal_observation") is not None:
                self.truncated[self.pos, env_index] = True
                self.terminal_observations[(self.pos, env_index)] = np.asarray(info["terminal_observation"])

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
        self.last_values = last_values.clone().cpu().numpy().flatten()
        self.last_dones = np.asarray(dones, dtype=bool).copy()
        super().compute_returns_and_advantage(last_values, dones)

    def next_episode_starts(self) -> np.ndarray:
        """
        :return: ``[n_steps, n_envs]``, 1 where the episode ends after that step (the last row uses the final dones)
        """
        return np.concatenate([self.episode_starts[1:], self.last_dones[None].astype(np.float32)], axis=0)

    def segment_rewards(self) -> np.ndarray:
        """
        Raw rewards with the undiscounted ``V(s_T)`` added at the end of every segment whose episode is still running.

        This is HOOF-A2C's trajectory reward: each environment's column is one trajectory, closed by the critic.

        :return: ``[n_steps, n_envs]``
        """
        rewards = self.raw_rewards.copy()
        rewards[-1] += (1.0 - self.last_dones) * self.last_values
        return rewards
