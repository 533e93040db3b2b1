"""Callback that copies each step's raw rewards into a :class:`HOOFRolloutBuffer` before SB3 modifies them."""

from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_hmp.hoof.hoof_rollout_buffer import HOOFRolloutBuffer


class RawRewardRecorder(BaseCallback):
    """
    Records raw rewards, truncations and terminal observations at every environment step.

    ``on_step`` runs before SB3 adds the timeout bootstrap to ``rewards`` in place, and the step's buffer row is still
    ``rollout_buffer.pos``. Under ``VecNormalize`` the unnormalised rewards are taken from ``get_original_reward()``.
    """

    def _on_step(self) -> bool:
        buffer = self.model.rollout_buffer  # type: ignore[attr-defined]
        assert isinstance(buffer, HOOFRolloutBuffer)
        vec_normalize_env = self.model.get_vec_normalize_env()
        rewards = self.locals["rewards"] if vec_normalize_env is None else vec_normalize_env.get_original_reward()
        buffer.record_step(rewards.copy(), self.locals["dones"], self.locals["infos"])
        return True


def with_raw_reward_recorder(callback: MaybeCallback) -> CallbackList:
    """
    Append a :class:`RawRewardRecorder` to the user's callbacks.

    :param callback: what the user passed to ``learn()``
    :return: a callback list that runs the user's callbacks first
    """
    callbacks: list[Any]
    if callback is None:
        callbacks = []
    elif isinstance(callback, list):
        callbacks = list(callback)
    else:
        callbacks = [callback]
    converted = [each if isinstance(each, BaseCallback) else ConvertCallback(each) for each in callbacks]
    return CallbackList([*converted, RawRewardRecorder()])
