"""A callback that kills its own process once, for the resume tests (rl-zoo imports callbacks by their module path)."""

import os
import signal
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback


class CrashOnce(BaseCallback):
    """
    SIGKILL the training process when it reaches ``at_steps`` env steps, unless ``marker`` exists (it is created
    first), so that the resumed run, which builds the same callbacks from the run's config, goes on.

    :param at_steps: Env steps at which to die.
    :param marker: File that records the crash.
    """

    def __init__(self, at_steps: int, marker: str) -> None:
        super().__init__()
        self.at_steps, self.marker = at_steps, Path(marker)

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at_steps and not self.marker.exists():
            self.marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return True
