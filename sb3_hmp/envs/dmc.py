"""DeepMind Control Suite tasks as Gymnasium environments."""

import importlib
import inspect
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import EzPickle

from sb3_hmp.envs.headless import default_to_headless_rendering
from sb3_hmp.envs.optional_dependency import import_optional

# Listed here rather than read from ``dm_control.suite.ALL_TASKS`` so that ids can be registered without importing
# dm_control (an optional extra); a test checks that the two lists agree.
DMC_TASKS: tuple[tuple[str, str], ...] = (
    ("acrobot", "swingup"),
    ("acrobot", "swingup_sparse"),
    ("ball_in_cup", "catch"),
    ("cartpole", "balance"),
    ("cartpole", "balance_sparse"),
    ("cartpole", "swingup"),
    ("cartpole", "swingup_sparse"),
    ("cartpole", "two_poles"),
    ("cartpole", "three_poles"),
    ("cheetah", "run"),
    ("dog", "stand"),
    ("dog", "walk"),
    ("dog", "trot"),
    ("dog", "run"),
    ("dog", "fetch"),
    ("finger", "spin"),
    ("finger", "turn_easy"),
    ("finger", "turn_hard"),
    ("fish", "upright"),
    ("fish", "swim"),
    ("hopper", "stand"),
    ("hopper", "hop"),
    ("humanoid", "stand"),
    ("humanoid", "walk"),
    ("humanoid", "run"),
    ("humanoid", "run_pure_state"),
    ("humanoid_CMU", "stand"),
    ("humanoid_CMU", "walk"),
    ("humanoid_CMU", "run"),
    ("lqr", "lqr_2_1"),
    ("lqr", "lqr_6_2"),
    ("manipulator", "bring_ball"),
    ("manipulator", "bring_peg"),
    ("manipulator", "insert_ball"),
    ("manipulator", "insert_peg"),
    ("pendulum", "swingup"),
    ("point_mass", "easy"),
    ("point_mass", "hard"),
    ("quadruped", "walk"),
    ("quadruped", "run"),
    ("quadruped", "escape"),
    ("quadruped", "fetch"),
    ("reacher", "easy"),
    ("reacher", "hard"),
    ("stacker", "stack_2"),
    ("stacker", "stack_4"),
    ("swimmer", "swimmer6"),
    ("swimmer", "swimmer15"),
    ("walker", "stand"),
    ("walker", "walk"),
    ("walker", "run"),
)

# dm_control marks actuators without a control range by bounds of +-1e10 (LQR); such dimensions are passed through.
_UNBOUNDED = 1e6


def dmc_env_id(domain: str, task: str) -> str:
    """
    Gymnasium id under which a DeepMind Control Suite task is registered.

    :param domain: Suite domain, e.g. ``"cheetah"``.
    :param task: Task of that domain, e.g. ``"run"``.
    :return: The id, e.g. ``"sb3_hmp/dmc-cheetah-run-v0"``.
    """
    return f"sb3_hmp/dmc-{domain}-{task}-v0"


def _validate_task(domain: str, task: str) -> None:
    domains = sorted({known_domain for known_domain, _ in DMC_TASKS})
    if domain not in domains:
        raise ValueError(f"Unknown dm_control domain={domain!r}; choose one of {domains}.")
    tasks = [known_task for known_domain, known_task in DMC_TASKS if known_domain == domain]
    if task not in tasks:
        raise ValueError(f"Unknown task={task!r} for dm_control domain {domain!r}; choose one of {tasks}.")


def _validate_task_kwargs(domain: str, task: str, task_kwargs: Mapping[str, Any]) -> None:
    if "random" in task_kwargs:
        raise ValueError("task_kwargs must not contain 'random': seed the task with env.reset(seed=...) instead.")
    task_factory = importlib.import_module(f"dm_control.suite.{domain}").SUITE[task]
    accepted = [name for name in inspect.signature(task_factory).parameters if name != "random"]
    unknown = sorted(set(task_kwargs) - set(accepted))
    if unknown:
        raise ValueError(f"task_kwargs has unknown keys {unknown} for dm_control task {domain}-{task}; accepted: {accepted}.")


class DMCEnv(gym.Env[np.ndarray, np.ndarray], EzPickle):
    """
    A DeepMind Control Suite task with Gymnasium's API.

    Written by hand because shimmy, the maintained adapter, sorts the observation keys, keeps float64 observations and
    seeds through the legacy global RNG. Here observations are the task's observations flattened to float32 in
    dm_control's own key order, actions in [-1, 1] are mapped affinely onto the task's ``action_spec`` bounds (which
    are asymmetric for quadruped), and the suite's time limit ends an episode with ``truncated=True``. An environment
    pickles by its constructor arguments, so SubprocVecEnv can ship it to workers.

    :param domain: Suite domain, e.g. ``"cheetah"``.
    :param task: Task of that domain, e.g. ``"run"``.
    :param action_repeat: Number of control steps each action is applied for; rewards are summed over them.
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param render_width: Width in pixels of rendered frames.
    :param render_height: Height in pixels of rendered frames.
    :param camera_id: dm_control camera used by :meth:`render`.
    :param task_kwargs: Extra keyword arguments of the suite's task factory (e.g. ``time_limit``), without ``random``.
    :param environment_kwargs: Extra keyword arguments of ``dm_control.rl.control.Environment``.
    """

    # An instance attribute in gymnasium.Env (render_fps depends on the task), hence no ClassVar.
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012

    def __init__(
        self,
        domain: str,
        task: str,
        action_repeat: int = 1,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 240,
        camera_id: int = 0,
        task_kwargs: Mapping[str, Any] | None = None,
        environment_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        EzPickle.__init__(
            self,
            domain,
            task,
            action_repeat,
            render_mode,
            render_width,
            render_height,
            camera_id,
            task_kwargs,
            environment_kwargs,
        )
        _validate_task(domain, task)
        if not isinstance(action_repeat, int) or action_repeat < 1:
            raise ValueError(f"action_repeat must be a positive integer, got {action_repeat!r}.")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}.")
        if render_width < 1 or render_height < 1:
            raise ValueError(f"render_width and render_height must be positive, got {render_width}x{render_height}.")
        self._environment_kwargs = dict(environment_kwargs or {})
        if self._environment_kwargs.get("flat_observation"):
            raise ValueError("environment_kwargs must not set 'flat_observation': observations are always flattened.")
        default_to_headless_rendering()
        self._suite = import_optional("dm_control.suite", extra="dmc")
        self._task_kwargs = dict(task_kwargs or {})
        _validate_task_kwargs(domain, task, self._task_kwargs)

        self.domain = domain
        self.task = task
        self.action_repeat = action_repeat
        self.render_mode = render_mode
        self.render_width = render_width
        self.render_height = render_height
        self.camera_id = camera_id
        self._load(seed=None)
        self._needs_reset = True
        self._elapsed_steps = 0

        spec = self._env.action_spec()
        minimum = np.broadcast_to(np.asarray(spec.minimum, dtype=np.float64), spec.shape)
        maximum = np.broadcast_to(np.asarray(spec.maximum, dtype=np.float64), spec.shape)
        bounded = (np.abs(minimum) < _UNBOUNDED) & (np.abs(maximum) < _UNBOUNDED)
        self._action_center = np.where(bounded, (maximum + minimum) / 2.0, 0.0)
        self._action_half_range = np.where(bounded, (maximum - minimum) / 2.0, 1.0)
        self._rescale_actions = not (np.all(self._action_center == 0.0) and np.all(self._action_half_range == 1.0))
        # Clipping bounds of the action's own dtype: numpy resolves mixed or Python-scalar operands more slowly.
        self._action_low = np.full(spec.shape, -1.0, dtype=np.float32)
        self._action_high = np.full(spec.shape, 1.0, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=spec.shape, dtype=np.float32)

        observation_spec = self._env.observation_spec()
        self._vector_observations = all(len(array_spec.shape) == 1 for array_spec in observation_spec.values())
        observation_size = sum(int(np.prod(array_spec.shape)) for array_spec in observation_spec.values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(observation_size,), dtype=np.float32)
        control_timestep = self._env.control_timestep() * action_repeat
        self.metadata = {**self.metadata, "render_fps": round(1.0 / control_timestep)}

    def _load(self, seed: int | None) -> None:
        self._env = self._suite.load(
            self.domain,
            self.task,
            task_kwargs={**self._task_kwargs, "random": seed},
            environment_kwargs=self._environment_kwargs,
        )
        # step() runs the control loop of dm_control's Environment.step itself (see there), on these.
        self._dm_task, self._physics = self._env.task, self._env.physics
        self._n_sub_steps = round(self._env.control_timestep() / self._physics.timestep())
        self._step_limit = self._env._step_limit  # private, but the only record of the task's time limit

    @property
    def dm_env(self) -> Any:
        """The wrapped ``dm_control.rl.control.Environment``."""
        return self._env

    def _flatten(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        if self._vector_observations:
            # Skipping ravel() when every value is already 1-D halves the cost of flattening.
            return np.concatenate(tuple(observation.values()), dtype=np.float32)
        return np.concatenate([np.ravel(value) for value in observation.values()], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """
        Start an episode.

        :param seed: When given, the task is rebuilt with ``task_kwargs={"random": seed}``, exactly as
            ``suite.load`` would seed it, so that tasks drawing random numbers while loading (LQR) are seeded too.
        :param options: Unused.
        :return: The first observation and an empty info dict.
        """
        super().reset(seed=seed)
        if seed is not None:
            self._load(seed=seed)
        time_step = self._env.reset()
        self._needs_reset = False
        self._elapsed_steps = 0
        return self._flatten(time_step.observation), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """
        Apply ``action`` for ``action_repeat`` control steps.

        :param action: Action in [-1, 1]; values outside are clipped.
        :return: Observation, summed reward, terminated (the task ended with discount 0), truncated (time limit), info.
        """
        if self._needs_reset:
            raise RuntimeError("The episode has ended (or never started): call reset() before step().")
        # Rewards read the (clipped) control, so MuJoCo's own clamping is not enough; two ufuncs cost less than np.clip.
        control = np.minimum(np.maximum(action, self._action_low), self._action_high)
        if self._rescale_actions:
            control = control * self._action_half_range + self._action_center
        # The loop of dm_control's Environment.step, without its TimeStep per control step: that bookkeeping was a
        # third of this wrapper's cost on fast tasks such as cheetah, and with action_repeat the observations of the
        # skipped steps are not built. A test steps the two side by side through whole episodes.
        dm_task, physics = self._dm_task, self._physics
        reward = 0.0
        terminated = truncated = False
        for _ in range(self.action_repeat):
            dm_task.before_step(control, physics)
            physics.step(self._n_sub_steps)
            dm_task.after_step(physics)
            reward += dm_task.get_reward(physics)
            self._elapsed_steps += 1
            if self._elapsed_steps >= self._step_limit:
                truncated = True
                break
            discount = dm_task.get_termination(physics)
            if discount is not None:
                # dm_control ends an episode with discount 0 when the task failed, and 1 when it may go on.
                terminated = discount == 0.0
                truncated = not terminated
                break
        self._needs_reset = terminated or truncated
        return self._flatten(dm_task.get_observation(physics)), float(reward), terminated, truncated, {}

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """
        Render the current frame.

        :return: An ``(render_height, render_width, 3)`` uint8 image when ``render_mode="rgb_array"``, else ``None``.
        """
        if self.render_mode is None:
            return None
        return self._env.physics.render(height=self.render_height, width=self.render_width, camera_id=self.camera_id)

    def close(self) -> None:
        """Release the dm_control environment."""
        self._env.close()
