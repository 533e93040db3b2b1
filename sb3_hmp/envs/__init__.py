"""
Gymnasium registrations of the environments used by HMP's experiments.

Importing this module registers every id (``gymnasium.make`` then works, as does rl-zoo3's
``--gym-packages sb3_hmp.envs``). Entry points are strings, so an optional extra (dm_control, metaworld) is only
imported when one of its environments is made; its absence then raises an ``ImportError`` naming the extra.
"""

from typing import Any

import gymnasium as gym

from sb3_hmp.envs.dmc import DMC_TASKS, dmc_env_id
from sb3_hmp.envs.metaworld import EPISODE_STEPS, GOAL_MODES, METAWORLD_TASKS, metaworld_env_id


def _register(env_id: str, entry_point: str, **kwargs: Any) -> None:
    # Re-importing (e.g. after importlib.reload) must not trigger gymnasium's "overriding environment" warnings.
    if env_id not in gym.registry:
        gym.register(id=env_id, entry_point=entry_point, **kwargs)


for _domain, _task in DMC_TASKS:
    # No max_episode_steps: dm_control enforces its own time limit and reports it as truncation.
    _register(dmc_env_id(_domain, _task), "sb3_hmp.envs.dmc:DMCEnv", kwargs={"domain": _domain, "task": _task})

for _task in ("walk", "run"):
    # 1000 control steps of 20 ms: legged_gym's 20 s episodes.
    _register(f"sb3_hmp/anymal-{_task}-v0", "sb3_hmp.envs.anymal:AnymalEnv", kwargs={"task": _task}, max_episode_steps=1000)

for _task in METAWORLD_TASKS:
    for _goal in GOAL_MODES:
        _register(
            metaworld_env_id(_task, _goal),
            "sb3_hmp.envs.metaworld:make_metaworld_env",
            kwargs={"task": _task, "goal": _goal},
            max_episode_steps=EPISODE_STEPS,
        )

__all__ = ["DMC_TASKS", "METAWORLD_TASKS", "dmc_env_id", "metaworld_env_id"]
