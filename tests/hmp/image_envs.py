"""A small pixel-observation env for the CnnPolicy tests: 1-D target reaching seen only through an RGB image."""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class PixelReachEnv(gym.Env):
    """
    A point on [-1, 1] moves by ``step_size * action`` towards a target; both are drawn at random at every reset. The
    agent sees neither coordinate, only a channel-last uint8 RGB image (H, W, 3) from a camera that moves with the
    point: the green channel lights the columns between the image's centre (the point) and the target, the width
    spanning target offsets of [-2, 2]. Reward: minus the distance; truncation after ``episode_length`` steps.

    :param size: Height and width of the image (NatureCNN needs at least 36).
    :param episode_length: Steps before truncation.
    :param step_size: Distance moved by a full action.
    """

    def __init__(self, size: int = 36, episode_length: int = 20, step_size: float = 0.25) -> None:
        self.size = size
        self.episode_length = episode_length
        self.step_size = step_size
        self.observation_space = spaces.Box(0, 255, (size, size, 3), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.position = 0.0
        self.target = 0.0
        self._steps = 0

    def _image(self) -> np.ndarray:
        image = np.zeros((self.size, self.size, 3), np.uint8)
        centre = self.size // 2
        column = centre + round((self.target - self.position) / 4.0 * self.size)
        image[:, min(centre, column) : max(centre, column) + 1, 1] = 255
        return image

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.position, self.target = (float(value) for value in self.np_random.uniform(-1.0, 1.0, 2))
        self._steps = 0
        return self._image(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        move = self.step_size * float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))
        self.position = float(np.clip(self.position + move, -1.0, 1.0))
        self._steps += 1
        return self._image(), -abs(self.position - self.target), False, self._steps >= self.episode_length, {}
