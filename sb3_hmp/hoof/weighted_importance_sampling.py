"""
Weighted importance sampling (WIS) of a candidate policy's return on a batch collected by the current policy.

HOOF (Paul, Kurin and Whiteson, NeurIPS 2019) ranks hyperparameter candidates by this estimate. Everything here is a pure
numpy function over arrays laid out like SB3's ``RolloutBuffer`` (``[n_steps, n_envs]``, step-major), with an optional
leading candidate axis.
"""

import numpy as np


def min_max_normalize(rewards: np.ndarray) -> np.ndarray:
    """
    Rescale rewards to [0, 1] using the minimum and maximum over the whole batch, as HOOF's reference code does.

    :param rewards: rewards of any shape
    :return: ``(rewards - min) / (max - min)``; all zeros when every reward is equal (no candidate can then be preferred)
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    spread = rewards.max() - rewards.min()
    if spread == 0.0:
        return np.zeros_like(rewards)
    return (rewards - rewards.min()) / spread


def trajectory_ids(episode_starts: np.ndarray, split_at_episode_starts: bool) -> tuple[np.ndarray, int]:
    """
    Label every step of a step-major batch with the trajectory it belongs to.

    Trajectories never cross environments. HOOF-A2C uses whole per-environment rollout segments
    (``split_at_episode_starts=False``); HOOF-TNPG cuts each environment's column where a new episode starts, so the first
    and last pieces of a column may be partial episodes.

    :param episode_starts: ``[n_steps, n_envs]``, 1 where the observation of that step starts an episode
    :param split_at_episode_starts: whether a new trajectory begins at every episode start
    :return: integer ids ``[n_steps, n_envs]`` (contiguous within each environment, environment-major) and their count
    """
    episode_starts = np.asarray(episode_starts)
    if episode_starts.ndim != 2:
        raise ValueError(f"episode_starts must have shape [n_steps, n_envs], got shape {episode_starts.shape}")
    n_steps, n_envs = episode_starts.shape
    if not split_at_episode_starts:
        ids = np.broadcast_to(np.arange(n_envs), (n_steps, n_envs)).copy()
        return ids, n_envs
    starts_new_trajectory = episode_starts.astype(bool).copy()
    starts_new_trajectory[0, :] = True
    ids_env_major = np.cumsum(starts_new_trajectory.T.reshape(-1)) - 1
    ids = ids_env_major.reshape(n_envs, n_steps).T.copy()
    return ids, int(ids_env_major[-1]) + 1


def sum_per_trajectory(values: np.ndarray, ids: np.ndarray, n_trajectories: int) -> np.ndarray:
    """
    Sum per-step values over each trajectory.

    :param values: ``[..., n_steps, n_envs]`` (leading axes, e.g. candidates, are kept)
    :param ids: ``[n_steps, n_envs]`` trajectory ids from :func:`trajectory_ids`
    :param n_trajectories: number of trajectories
    :return: ``[..., n_trajectories]``
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-2:] != ids.shape:
        raise ValueError(f"values must end with the shape of ids {ids.shape}, got {values.shape}")
    one_hot = np.zeros((ids.size, n_trajectories))
    one_hot[np.arange(ids.size), ids.reshape(-1)] = 1.0
    return values.reshape(*values.shape[:-2], ids.size) @ one_hot


def _normalized_weights(log_weights: np.ndarray) -> np.ndarray:
    # WIS is invariant to a common factor of the weights: shifting by the max keeps exp() finite over 1000-step episodes.
    log_weights = np.asarray(log_weights, dtype=np.float64)
    return np.exp(log_weights - log_weights.max(axis=-1, keepdims=True))


def weighted_importance_sampling(log_weights: np.ndarray, returns: np.ndarray) -> np.ndarray:
    """
    Self-normalised importance-sampling estimate ``sum_k w_k R_k / sum_k w_k``.

    :param log_weights: ``[..., n_trajectories]``, ``log w_k = sum_t log(pi_new(a_t|s_t) / pi_old(a_t|s_t))``
    :param returns: ``[n_trajectories]`` returns of the trajectories
    :return: the estimate, with the leading axes of ``log_weights``
    """
    weights = _normalized_weights(log_weights)
    return (weights * np.asarray(returns, dtype=np.float64)).sum(axis=-1) / weights.sum(axis=-1)


def effective_sample_size(log_weights: np.ndarray) -> np.ndarray:
    """
    Kish's effective sample size ``(sum_k w_k)^2 / sum_k w_k^2`` of importance weights.

    :param log_weights: ``[..., n_trajectories]`` log importance weights
    :return: between 1 (one trajectory dominates) and ``n_trajectories`` (equal weights)
    """
    weights = _normalized_weights(log_weights)
    return weights.sum(axis=-1) ** 2 / (weights**2).sum(axis=-1)
