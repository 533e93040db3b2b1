"""Small envs for the tests: a goal-reaching task with Dict observations, and one whose observations are matrices."""

from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class GoalReachEnv(gym.Env):
    """
    A point in [-1, 1]^2 moves by 0.2 * action towards a goal drawn at every reset. Observations are a Dict with the
    point's ``position``, the ``goal`` and a matrix key ``grid`` (2 x 3, position and goal with their distance), so a
    per-key extractor can check that each key keeps its shape. Reward: minus the distance; success within 0.1.

    :param episode_length: Steps before truncation.
    """

    def __init__(self, episode_length: int = 20) -> None:
        self.episode_length = episode_length
        self.observation_space = spaces.Dict(
            {
                "position": spaces.Box(-1.0, 1.0, (2,), np.float32),
                "goal": spaces.Box(-1.0, 1.0, (2,), np.float32),
                "grid": spaces.Box(-3.0, 3.0, (2, 3), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._position = np.zeros(2, np.float32)
        self._goal = np.zeros(2, np.float32)
        self._steps = 0

    def _observation(self) -> dict[str, np.ndarray]:
        distance = np.linalg.norm(self._position - self._goal)
        grid = np.stack([np.append(self._position, distance), np.append(self._goal, -distance)]).astype(np.float32)
        return {"position": self._position.copy(), "goal": self._goal.copy(), "grid": grid}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        super().reset(seed=seed)
        self._position = self.np_random.uniform(-1.0, 1.0, 2).astype(np.float32)
        self._goal = self.np_random.uniform(-1.0, 1.0, 2).astype(np.float32)
        self._steps = 0
        return self._observation(), {}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        self._position = np.clip(self._position + 0.2 * np.clip(action, -1.0, 1.0), -1.0, 1.0).astype(np.float32)
        self._steps += 1
        distance = float(np.linalg.norm(self._position - self._goal))
        return self._observation(), -distance, False, self._steps >= self.episode_length, {"is_success": distance < 0.1}


class MatrixObservationEnv(gym.Env):
    """Observations of shape (2, 3), actions in [-1, 1]; the reward prefers actions near the observation's mean."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, (2, 3), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._observation = np.zeros((2, 3), np.float32)
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._observation = self.np_random.uniform(-1.0, 1.0, (2, 3)).astype(np.float32)
        self._steps = 0
        return self._observation.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = -float(abs(action[0] - self._observation.mean()))
        self._observation = self.np_random.uniform(-1.0, 1.0, (2, 3)).astype(np.float32)
        self._steps += 1
        return self._observation.copy(), reward, False, self._steps >= 20, {}


def _assert_batched(observation: th.Tensor, space: spaces.Space, where: str) -> None:
    assert space.shape is not None
    if observation.dim() != 1 + len(space.shape) or tuple(observation.shape[1:]) != space.shape:
        raise AssertionError(f"{where}: got an observation batch of shape {tuple(observation.shape)}, space {space.shape}")


class ShapeCheckingExtractor(BaseFeaturesExtractor):
    """Flattens observations after checking they come as [batch, *space.shape] (per key for Dict spaces)."""

    def __init__(self, observation_space: spaces.Space) -> None:
        spaces_by_key = observation_space.spaces if isinstance(observation_space, spaces.Dict) else {"": observation_space}
        super().__init__(observation_space, int(sum(np.prod(space.shape) for space in spaces_by_key.values())))
        self.spaces_by_key = spaces_by_key
        self.calls = 0

    def forward(self, observations: th.Tensor | dict[str, th.Tensor]) -> th.Tensor:
        self.calls += 1
        parts = observations if isinstance(observations, dict) else {"": observations}
        assert set(parts) == set(self.spaces_by_key), f"keys {sorted(parts)}"
        for key, space in self.spaces_by_key.items():
            _assert_batched(parts[key], space, f"key {key!r}")
        return th.cat([parts[key].flatten(1) for key in self.spaces_by_key], dim=1)


class ImageEnv(gym.Env):
    """12 x 12 grey images (channel last, uint8) with a bright pixel whose column the action should point at."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0, 255, (12, 12, 1), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._column = 0
        self._steps = 0

    def _image(self) -> np.ndarray:
        image = np.zeros((12, 12, 1), np.uint8)
        image[6, self._column, 0] = 255
        return image

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._column = int(self.np_random.integers(12))
        self._steps = 0
        return self._image(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = -float(abs(action[0] - (self._column / 5.5 - 1.0)))
        self._column = int(self.np_random.integers(12))
        self._steps += 1
        return self._image(), reward, False, self._steps >= 20, {}


class TinyCNN(BaseFeaturesExtractor):
    """One convolution over channel-first images; checks that it gets [batch, C, H, W] scaled to [0, 1]."""

    def __init__(self, observation_space: spaces.Box, features_dim: int = 16) -> None:
        super().__init__(observation_space, features_dim)
        assert observation_space.shape is not None
        channels = observation_space.shape[0]
        self.cnn = th.nn.Sequential(th.nn.Conv2d(channels, 4, 3, stride=2), th.nn.ReLU(), th.nn.Flatten())
        with th.no_grad():
            n_flat = self.cnn(th.zeros(1, *observation_space.shape)).shape[1]
        self.linear = th.nn.Linear(n_flat, features_dim)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        _assert_batched(observations, self._observation_space, "image")
        if observations.min() < 0 or observations.max() > 1:
            raise AssertionError("images reach the extractor unnormalized")
        return th.relu(self.linear(self.cnn(observations)))
