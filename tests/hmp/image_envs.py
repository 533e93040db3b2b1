"""A small pixel-observation env for the CnnPolicy tests: 1-D target reaching seen only through an RGB image."""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class PixelReachEnv(gym.Env):
    """
    A point on [-1, 1], placed at random at every reset, moves by ``step_size * action`` towards a target. The agent
    sees neither coordinate, only a channel-last uint8 RGB image (H, W, 3) drawn as two gauges: the red channel lights
    the columns left of the point, the green one those left of the target. A gauge changes the image in proportion to
    how far the coordinate moves, where a thin marker would change it the same for any move longer than its width; at
    NatureCNN's random initialization the images of different states give nearly the same features either way, and the
    proportional change is what the networks learn to read first. Reward: minus the distance; truncation after
    ``episode_length`` steps.

    :param size: Height and width of the image (NatureCNN needs at least 36).
    :param episode_length: Steps before truncation.
    :param step_size: Distance moved by a full action.
    :param target: Where the target stays; None draws it at every reset.
    """

    def __init__(
        self, size: int = 36, episode_length: int = 20, step_size: float = 0.25, target: float | None = None
    ) -> None:
        self.size = size
        self.episode_length = episode_length
        self.step_size = step_size
        self.fixed_target = target
        self.observation_space = spaces.Box(0, 255, (size, size, 3), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.position = 0.0
        self.target = 0.0 if target is None else target
        self._steps = 0

    def _image(self) -> np.ndarray:
        image = np.zeros((self.size, self.size, 3), np.uint8)
        for channel, coordinate in ((0, self.position), (1, self.target)):
            image[:, : round((coordinate + 1.0) / 2.0 * self.size), channel] = 255
        return image

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.position, target = (float(value) for value in self.np_random.uniform(-1.0, 1.0, 2))
        self.target = target if self.fixed_target is None else self.fixed_target
        self._steps = 0
        return self._image(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        move = self.step_size * float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))
        self.position = float(np.clip(self.position + move, -1.0, 1.0))
        self._steps += 1
        return self._image(), -abs(self.position - self.target), False, self._steps >= self.episode_length, {}
