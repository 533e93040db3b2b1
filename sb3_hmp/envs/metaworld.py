"""Metaworld v3 single tasks (MT1) as Gymnasium environments, with a fixed or a randomized goal."""

import pickle
from typing import Any, SupportsFloat, cast

import gymnasium as gym
import numpy as np

from sb3_hmp.envs.headless import default_to_headless_rendering
from sb3_hmp.envs.optional_dependency import import_optional

# Listed here rather than read from ``metaworld.env_dict`` so that ids can be registered without importing
# metaworld (an optional extra); a test checks that the two lists agree.
METAWORLD_TASKS: tuple[str, ...] = (
    "assembly-v3",
    "basketball-v3",
    "bin-picking-v3",
    "box-close-v3",
    "button-press-topdown-v3",
    "button-press-topdown-wall-v3",
    "button-press-v3",
    "button-press-wall-v3",
    "coffee-button-v3",
    "coffee-pull-v3",
    "coffee-push-v3",
    "dial-turn-v3",
    "disassemble-v3",
    "door-close-v3",
    "door-lock-v3",
    "door-open-v3",
    "door-unlock-v3",
    "hand-insert-v3",
    "drawer-close-v3",
    "drawer-open-v3",
    "faucet-open-v3",
    "faucet-close-v3",
    "hammer-v3",
    "handle-press-side-v3",
    "handle-press-v3",
    "handle-pull-side-v3",
    "handle-pull-v3",
    "lever-pull-v3",
    "pick-place-wall-v3",
    "pick-out-of-hole-v3",
    "pick-place-v3",
    "plate-slide-v3",
    "plate-slide-side-v3",
    "plate-slide-back-v3",
    "plate-slide-back-side-v3",
    "peg-insert-side-v3",
    "peg-unplug-side-v3",
    "soccer-v3",
    "stick-push-v3",
    "stick-pull-v3",
    "push-v3",
    "push-wall-v3",
    "push-back-v3",
    "reach-v3",
    "reach-wall-v3",
    "shelf-place-v3",
    "sweep-into-v3",
    "sweep-v3",
    "window-open-v3",
    "window-close-v3",
)

GOAL_MODES = ("random", "fixed")
"""``random``: a new goal (and object placement) every episode; ``fixed``: one goal, drawn when the env is seeded."""

EPISODE_STEPS = 500


def metaworld_env_id(task: str, goal: str = "random") -> str:
    """
    Gymnasium id under which a Metaworld task is registered.

    :param task: Metaworld v3 task name, e.g. ``"reach-v3"``.
    :param goal: ``"random"`` (the default variant) or ``"fixed"``.
    :return: E.g. ``"sb3_hmp/metaworld-reach-v3"`` or ``"sb3_hmp/metaworld-reach-fixed-v3"``.
    """
    name = task.removesuffix("-v3")
    return f"sb3_hmp/metaworld-{name}-v3" if goal == "random" else f"sb3_hmp/metaworld-{name}-{goal}-v3"


class MetaworldGoalSampling(gym.Wrapper):
    """
    Draw the goal of a Metaworld environment from the seeded RNG, either once or at every reset.

    Metaworld's own ``reset`` ignores ``seed`` and its benchmark classes draw goals from numpy's global RNG; here
    ``reset(seed=...)`` seeds the environment's ``np_random`` (via its ``seed`` method) and the goal is drawn from it,
    so that seeds control the goals. ``info`` gains ``is_success`` (SB3's name, read by its ``EvalCallback`` and the
    monitor at the episode's last step): whether ``info["success"]`` has been set at any step of the episode so far,
    Metaworld's definition of a successful episode. ``info["success"]`` stays Metaworld's per-step flag.

    Observations are cast to float32, the dtype of the other ``sb3_hmp`` environments: Metaworld computes them in float64,
    which SB3 would otherwise store in replay buffers at twice the size, and cast to float32 anyway before its networks.

    :param env: A Metaworld ``SawyerXYZEnv`` whose task has been set, with the observation space of its visible goal.
    :param randomize_goal: Draw a new goal at every reset (else only at the first reset and at seeded resets).
    """

    def __init__(self, env: gym.Env, randomize_goal: bool) -> None:
        super().__init__(env)
        space = cast(gym.spaces.Box, env.observation_space)
        # Rounding to nearest is monotone, so float32 observations stay inside the float32-rounded bounds.
        self.observation_space = gym.spaces.Box(space.low.astype(np.float32), space.high.astype(np.float32), dtype=np.float32)
        self.randomize_goal = randomize_goal
        self._has_goal = False
        self._succeeded = False
        # A SawyerXYZEnv, whose goal sampling is reachable only through these attributes (Metaworld's own benchmark
        # classes set them too).
        self._sawyer: Any = cast(Any, env.unwrapped)
        self._sawyer.seeded_rand_vec = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """
        Reset, drawing a new goal when the goal is random, on the first reset, or when ``seed`` is given.

        :param seed: Seeds the environment's RNG, hence the goal sequence.
        :param options: Passed on to Metaworld.
        :return: The first observation (float32) and info.
        """
        if seed is not None:
            self._sawyer.seed(seed)
        draw_goal = self.randomize_goal or seed is not None or not self._has_goal
        self._sawyer._freeze_rand_vec = not draw_goal
        observation, info = self.env.reset(options=options)
        self._sawyer._freeze_rand_vec = True
        self._has_goal = True
        self._succeeded = False
        return observation.astype(np.float32), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """
        Step Metaworld and add ``is_success`` (success at any step of the episode so far) to ``info``.

        :param action: Action in [-1, 1]^4.
        :return: Observation (float32), reward, terminated, truncated, info.
        """
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._succeeded = self._succeeded or bool(info["success"])
        info["is_success"] = self._succeeded
        return observation.astype(np.float32), reward, terminated, truncated, info


def make_metaworld_env(
    task: str,
    goal: str = "random",
    terminate_on_success: bool = False,
    reward_function_version: str = "v2",
    render_mode: str | None = None,
    camera_name: str = "corner",
    width: int = 480,
    height: int = 480,
) -> gym.Env:
    """
    Create a Metaworld v3 task with its goal visible in the observation (39-d, float32), 500 steps per episode.

    A factory rather than a class because Metaworld environments do not pickle: SubprocVecEnv ships this function
    and its arguments to the workers instead.

    :param task: Metaworld v3 task name, e.g. ``"reach-v3"`` (see :data:`METAWORLD_TASKS`).
    :param goal: ``"random"`` or ``"fixed"`` (see :data:`GOAL_MODES`).
    :param terminate_on_success: End the episode (``terminated=True``) on the first successful step.
    :param reward_function_version: Metaworld's ``"v2"`` (default, rewards in [0, 10]) or ``"v1"`` reward.
    :param render_mode: ``None``, ``"human"``, ``"rgb_array"`` or ``"depth_array"``.
    :param camera_name: Metaworld camera for rendering, e.g. ``"corner"``, ``"topview"``, ``"gripperPOV"``.
    :param width: Width in pixels of rendered frames.
    :param height: Height in pixels of rendered frames.
    :return: The environment.
    """
    if task not in METAWORLD_TASKS:
        raise ValueError(f"Unknown Metaworld task={task!r}; choose one of {list(METAWORLD_TASKS)}.")
    if goal not in GOAL_MODES:
        raise ValueError(f"goal must be one of {GOAL_MODES}, got {goal!r}.")
    if reward_function_version not in ("v1", "v2"):
        raise ValueError(f"reward_function_version must be 'v1' or 'v2', got {reward_function_version!r}.")
    default_to_headless_rendering()
    metaworld = import_optional("metaworld", extra="metaworld")
    env_dict = import_optional("metaworld.env_dict", extra="metaworld")
    wrappers = import_optional("metaworld.wrappers", extra="metaworld")

    env_class = env_dict.ALL_V3_ENVIRONMENTS[task]
    env = env_class(
        render_mode=render_mode,
        camera_name=camera_name,
        width=width,
        height=height,
        reward_function_version=reward_function_version,
    )
    task_kwargs = {key: value for key, value in env_dict.ML1_ARGS_KWARGS[task]["kwargs"].items() if key != "task_id"}
    # The goal here is a placeholder: MetaworldGoalSampling draws the real one at the first reset.
    placeholder_goal = np.zeros(env._random_reset_space.shape)
    task_data = {"env_cls": env_class, "rand_vec": placeholder_goal, "partially_observable": False, **task_kwargs}
    env.set_task(metaworld.Task(env_name=task, data=pickle.dumps(task_data)))
    # Metaworld sets observation_space for a hidden goal and does not update it when set_task reveals the goal.
    env.observation_space = env.sawyer_observation_space
    wrapped: gym.Env = MetaworldGoalSampling(env, randomize_goal=goal == "random")
    if terminate_on_success:
        wrapped = wrappers.AutoTerminateOnSuccessWrapper(wrapped)
    return wrapped
