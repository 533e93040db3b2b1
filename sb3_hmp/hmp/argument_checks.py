"""
Checks of the HMP arguments that SB3 itself passes on unchecked (or checks with bare assertions), so a bad value fails
in the constructor with a message naming the argument and a fix.
"""

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th

from sb3_hmp.common.buffers import RetraceReplayBuffer
from sb3_hmp.hmp.policies import HMPPolicy


def _fail(name: str, problem: str, fix: str) -> None:
    raise ValueError(f"HMP: {name} {problem}. {fix}")


def _is_integer(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _check_net_arch(name: str, value: Any) -> None:
    if value is None:
        return
    if not isinstance(value, list | tuple) or any(not _is_integer(width) or width < 1 for width in value):
        _fail(name, f"must be a list of positive layer widths, got {value!r}", "Pass e.g. [256, 256].")


def _check_keywords(name: str, given: dict[str, Any] | None, target: Callable[..., Any], internal: set[str]) -> None:
    if not given:
        return
    if not isinstance(given, dict):
        _fail(name, f"must be a dict, got {type(given).__name__}", "Pass e.g. dict(...) or None.")
    accepted = set(inspect.signature(target).parameters) - internal - {"self", "args", "kwargs"}
    unknown = sorted(set(given) - accepted)
    if unknown:
        _fail(name, f"has unknown keys {unknown}", f"Accepted keys: {sorted(accepted)}.")


def check_sb3_arguments(
    policy: Any,
    policy_aliases: dict[str, type],
    learning_rate: Any,
    buffer_size: Any,
    learning_starts: Any,
    gamma: Any,
    train_freq: Any,
    gradient_steps: Any,
    action_penalty: Any,
    device: Any,
    policy_kwargs: dict[str, Any] | None,
    replay_buffer_class: type | None,
    replay_buffer_kwargs: dict[str, Any] | None,
) -> None:
    """
    :raises ValueError: Naming the first bad argument and how to fix it.
    """
    if isinstance(policy, str):
        if policy not in policy_aliases:
            _fail("policy", f"is unknown: {policy!r}", f"Use one of {sorted(policy_aliases)} or an HMPPolicy subclass.")
    elif not (inspect.isclass(policy) and issubclass(policy, HMPPolicy)):
        _fail("policy", f"must be a policy name or an HMPPolicy subclass, got {policy!r}", "Pass 'MlpPolicy'.")
    if not callable(learning_rate) and (
        isinstance(learning_rate, bool)
        or not isinstance(learning_rate, int | float)
        or not np.isfinite(learning_rate)
        or learning_rate <= 0
    ):
        _fail("learning_rate", f"must be a positive number or a schedule, got {learning_rate!r}", "Pass e.g. 2e-4.")
    if not _is_integer(buffer_size) or buffer_size < 1:
        _fail("buffer_size", f"must be a positive integer, got {buffer_size!r}", "Pass e.g. 1_000_000.")
    if not _is_integer(learning_starts) or learning_starts < 0:
        _fail("learning_starts", f"must be an integer >= 0, got {learning_starts!r}", "Pass e.g. 1000.")
    if isinstance(gamma, bool) or not isinstance(gamma, int | float) or not 0.0 < gamma <= 1.0:
        _fail("gamma", f"must be in (0, 1], got {gamma!r}", "Pass e.g. 0.99.")
    frequency, unit = train_freq if isinstance(train_freq, tuple | list) and len(train_freq) == 2 else (train_freq, "step")
    if not _is_integer(frequency) or frequency < 1 or unit not in ("step", "episode"):
        _fail("train_freq", f"must be a positive integer or (n, 'step' | 'episode'), got {train_freq!r}", "Pass e.g. 1.")
    if not _is_integer(gradient_steps) or gradient_steps < -1:
        _fail(
            "gradient_steps",
            f"must be an integer >= -1, got {gradient_steps!r}",
            "Pass e.g. 1 (-1: as many as env steps collected).",
        )
    if not isinstance(action_penalty, bool | np.bool_):
        _fail("action_penalty", f"must be True or False, got {action_penalty!r}", "Pass a bool.")
    try:
        if device != "auto":
            th.device(device)
    except (RuntimeError, TypeError) as error:
        _fail("device", f"is not a torch device: {device!r} ({error})", "Pass 'auto', 'cpu' or e.g. 'cuda:0'.")
    _check_keywords("policy_kwargs", policy_kwargs, HMPPolicy, {"observation_space", "action_space", "lr_schedule"})
    for name in ("selector_net_arch", "critic_net_arch"):
        _check_net_arch(f"policy_kwargs['{name}']", (policy_kwargs or {}).get(name))
    buffer_class = replay_buffer_class or RetraceReplayBuffer
    internal = {"buffer_size", "observation_space", "action_space", "device", "n_envs"}
    _check_keywords("replay_buffer_kwargs", replay_buffer_kwargs, buffer_class, internal)
