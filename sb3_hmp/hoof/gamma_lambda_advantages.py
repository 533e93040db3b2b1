"""GAE for many (gamma, lambda) pairs at once, with HOOF's per-candidate bootstrap of truncated episodes."""

import numpy as np


def gamma_lambda_advantages(
    rewards: np.ndarray,
    values: np.ndarray,
    last_values: np.ndarray,
    next_dones: np.ndarray,
    gammas: np.ndarray,
    gae_lambdas: np.ndarray,
) -> np.ndarray:
    """
    Generalized advantage estimates for K candidate (gamma, lambda) pairs in one backward pass over the batch.

    SB3's ``RolloutBuffer.compute_returns_and_advantage`` handles one scalar pair; HOOF-TNPG needs fifty per update, so
    this vectorises the same recursion over a leading candidate axis. Truncated episodes must already carry
    ``gamma_k * V_k(terminal_obs)`` in ``rewards`` and count as done in ``next_dones``, as in SB3.

    :param rewards: ``[K, n_steps, n_envs]`` rewards (per candidate, because the truncation bootstrap depends on it)
    :param values: ``[K, n_steps, n_envs]`` ``V_k(s_t)``
    :param last_values: ``[K, n_envs]`` ``V_k`` of the observation after the last step
    :param next_dones: ``[n_steps, n_envs]``, 1 where the episode ends after step t
    :param gammas: ``[K]`` discount factors
    :param gae_lambdas: ``[K]`` GAE parameters
    :return: ``[K, n_steps, n_envs]`` advantages (add ``values`` for the TD(lambda) returns)
    """
    n_candidates, n_steps, _ = values.shape
    if rewards.shape != values.shape or next_dones.shape != values.shape[1:]:
        raise ValueError(
            f"rewards {rewards.shape}, values {values.shape} and next_dones {next_dones.shape} must share [n_steps, n_envs]"
        )
    if gammas.shape != (n_candidates,) or gae_lambdas.shape != (n_candidates,):
        raise ValueError(f"gammas {gammas.shape} and gae_lambdas {gae_lambdas.shape} must have shape ({n_candidates},)")
    gammas = gammas[:, None]
    gae_lambdas = gae_lambdas[:, None]
    advantages = np.zeros_like(values, dtype=np.float64)
    running_advantage = np.zeros_like(last_values, dtype=np.float64)
    for step in reversed(range(n_steps)):
        next_non_terminal = 1.0 - next_dones[step]
        next_values = last_values if step == n_steps - 1 else values[:, step + 1]
        delta = rewards[:, step] + gammas * next_values * next_non_terminal - values[:, step]
        running_advantage = delta + gammas * gae_lambdas * next_non_terminal * running_advantage
        advantages[:, step] = running_advantage
    return advantages
