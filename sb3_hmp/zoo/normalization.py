"""Reference scores that map returns onto [0, 1] for aggregate metrics across tasks (rliable's IQM)."""

import numpy as np

# (low, high) returns per task family, by id prefix. DMC rewards are in [0, 1] per step over 1000 steps; Metaworld's
# v2 reward is in [0, 10] over 500 steps; Pendulum-v1 returns lie in about [-1600, 0].
REFERENCE_SCORES: dict[str, tuple[float, float]] = {
    "sb3_hmp/dmc-": (0.0, 1000.0),
    "sb3_hmp/metaworld-": (0.0, 5000.0),
    "Pendulum-v1": (-1600.0, 0.0),
}


def reference_score(env_id: str) -> tuple[float, float] | None:
    """:return: The (low, high) reference of a task, or None when it has none (ANYmal, Gymnasium MuJoCo)."""
    for prefix, bounds in REFERENCE_SCORES.items():
        if env_id.startswith(prefix):
            return bounds
    return None


def normalize_scores(env_id: str, returns: np.ndarray, all_returns_of_task: np.ndarray) -> np.ndarray:
    """
    Normalize returns with the task's reference scores; tasks without them are min-max normalized over every run of
    that task shown in the same figure (so their scores are relative to the compared algorithms).

    :param env_id: Gymnasium id.
    :param returns: Returns to normalize.
    :param all_returns_of_task: Every return of this task in the comparison, for the fallback.
    :return: Normalized returns.
    """
    bounds = reference_score(env_id)
    if bounds is None:
        low, high = float(np.min(all_returns_of_task)), float(np.max(all_returns_of_task))
    else:
        low, high = bounds
    if high <= low:
        return np.zeros_like(returns, dtype=float)
    return (np.asarray(returns, dtype=float) - low) / (high - low)
