"""
Every check of HMP's constructor arguments: HMP's own, those SB3 passes on unchecked (or checks with bare assertions),
and the spaces, so that a bad value fails in the constructor with a message naming the argument and a fix.
"""

import inspect
from collections.abc import Callable
from typing import Any, NoReturn

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import CombinedExtractor, FlattenExtractor
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_hmp.common.buffers import RetraceReplayBuffer
from sb3_hmp.hmp.policies import HMPPolicy, activation_name, check_policy_structure, split_net_arch

# HER relabels the goal of stored transitions after the fact. Retrace weighs each stored action by
# pi(a|s, g) / mu(a|s, g), and the behaviour density mu is only known at the goal the action was taken for.
HER_REASON = (
    "HER relabels the goals of stored transitions, and Retrace's importance weights pi(a|s,g)/mu(a|s,g) need the "
    "behaviour density mu at the relabelled goal, which was never computed (the behaviour policy that acted is gone); "
    "HerReplayBuffer also samples single transitions, not the squashed sequences with behaviour log-probs Retrace needs. "
    "Leave replay_buffer_class out (HMP stores Dict observations in a DictRetraceReplayBuffer) and use a dense "
    "reward, e.g. FetchReachDense-v4"
)


def _fail(name: str, problem: str, fix: str) -> NoReturn:
    raise ValueError(f"HMP: {name} {problem}. {fix}")


def _is_integer(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _check_positive(name: str, value: Any, integer: bool = False) -> None:
    kind = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or not np.isfinite(value) or value <= 0:
        raise ValueError(f"HMP: {name} must be a positive {'integer' if integer else 'number'}, got {value!r}.")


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


def _check_policy(policy: Any, policy_aliases: dict[str, type]) -> type:
    """:return: The policy class that ``policy`` names or is."""
    if isinstance(policy, str):
        if policy not in policy_aliases:
            _fail("policy", f"is unknown: {policy!r}", f"Use one of {sorted(policy_aliases)} or an HMPPolicy subclass.")
        return policy_aliases[policy]
    if inspect.isclass(policy) and issubclass(policy, HMPPolicy):
        return policy
    _fail("policy", f"must be a policy name or an HMPPolicy subclass, got {policy!r}", "Pass 'MlpPolicy'.")


def _check_env_and_memory(env: Any, init_setup_model: bool, optimize_memory_usage: Any) -> None:
    if env is None and init_setup_model:
        _fail(
            "env",
            "is None, so there are no spaces to build the networks from",
            "Pass an env (or its id), or _init_setup_model=False and set observation_space and action_space before "
            "_setup_model() (as HMP.load does).",
        )
    if not isinstance(optimize_memory_usage, bool | np.bool_):
        _fail("optimize_memory_usage", f"must be True or False, got {optimize_memory_usage!r}", "Pass False.")
    if optimize_memory_usage:
        _fail(
            "optimize_memory_usage",
            "cannot be True: the replay buffer stores each next observation apart, because a truncated episode's "
            "transition must bootstrap from its final observation, which the next row (the reset observation of the "
            "next episode) would overwrite; Retrace needs handle_timeout_termination=True, which SB3 refuses with "
            "optimize_memory_usage",
            "Pass optimize_memory_usage=False (the default), or a smaller buffer_size to save memory.",
        )


def _check_policy_kwargs(policy_class: type, policy_kwargs: dict[str, Any] | None) -> None:
    _check_keywords("policy_kwargs", policy_kwargs, policy_class, {"observation_space", "action_space", "lr_schedule"})
    given = policy_kwargs or {}
    for name in ("selector_net_arch", "critic_net_arch"):
        _check_net_arch(f"policy_kwargs['{name}']", given.get(name))
    try:
        split_net_arch(given.get("net_arch"))
        if given.get("activation_fn") is not None:
            activation_name(given["activation_fn"])
        check_policy_structure(given.get("n_critics", 1), given.get("share_features_extractor", False))
    except ValueError as error:
        raise ValueError(f"HMP: {error}") from None


def _check_replay_buffer(replay_buffer_class: type | None, replay_buffer_kwargs: dict[str, Any] | None) -> None:
    if replay_buffer_class is not None:
        if inspect.isclass(replay_buffer_class) and issubclass(replay_buffer_class, HerReplayBuffer):
            _fail("replay_buffer_class", "cannot be HerReplayBuffer", HER_REASON + ".")
        if not (inspect.isclass(replay_buffer_class) and issubclass(replay_buffer_class, RetraceReplayBuffer)):
            _fail(
                "replay_buffer_class",
                f"must be RetraceReplayBuffer or a subclass, got {replay_buffer_class}",
                "Retrace needs stored behaviour log-probabilities and sequence sampling; leave it out for the default.",
            )
    if isinstance(replay_buffer_kwargs, dict) and "optimize_memory_usage" in replay_buffer_kwargs:
        _fail(
            "replay_buffer_kwargs['optimize_memory_usage']",
            "is set by the algorithm (as in SB3)",
            "Pass it to HMP(optimize_memory_usage=...) instead.",
        )
    for key in ("gamma", "squash_steps"):
        # The critic discounts with HMP's own values; a buffer squashing with others would make the targets wrong.
        if isinstance(replay_buffer_kwargs, dict) and key in replay_buffer_kwargs:
            _fail(f"replay_buffer_kwargs['{key}']", "is set by the algorithm", f"Pass it to HMP({key}=...) instead.")
    internal = {"buffer_size", "observation_space", "action_space", "device", "n_envs", "optimize_memory_usage"}
    _check_keywords("replay_buffer_kwargs", replay_buffer_kwargs, replay_buffer_class or RetraceReplayBuffer, internal)


def check_sb3_arguments(
    policy: Any,
    policy_aliases: dict[str, type],
    env: Any,
    init_setup_model: bool,
    optimize_memory_usage: Any,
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
    policy_class = _check_policy(policy, policy_aliases)
    _check_env_and_memory(env, init_setup_model, optimize_memory_usage)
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
    _check_policy_kwargs(policy_class, policy_kwargs)
    _check_replay_buffer(replay_buffer_class, replay_buffer_kwargs)


def check_hmp_arguments(
    action_noise: Any,
    tau: Any,
    batch_size: Any,
    retrace_lambda: Any,
    kl_per_action_dim: Any,
    target_policy_update_interval: Any,
    compile: Any,
    **positive: Any,
) -> None:
    """
    The arguments HMP adds to SB3's, and those of SB3's that HMP takes differently (``action_noise``, ``tau``).

    :param positive: Arguments that must be positive: integers for ``sequence_length``, ``n_action_samples``,
        ``squash_steps`` and ``target_update_interval``, numbers for the others.
    :raises ValueError: Naming the first bad argument and how to fix it.
    """
    if action_noise is not None:
        raise ValueError(
            "HMP: action_noise is not supported: the mixture policy explores by sampling, and added noise would make "
            "the stored behaviour density wrong. Remove action_noise (or use a wider init_std component)."
        )
    if tau != 1.0:
        _fail(
            "tau",
            f"must be 1.0, got {tau!r}: HMP's targets are hard copies, not Polyak averages",
            "Set target_update_interval (critic) and target_policy_update_interval (policy) instead, in gradient steps.",
        )
    integers = ("sequence_length", "n_action_samples", "squash_steps", "target_update_interval")
    for name, value in positive.items():
        _check_positive(name, value, integer=name in integers)
    if target_policy_update_interval is not None:
        _check_positive("target_policy_update_interval", target_policy_update_interval, integer=True)
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"HMP: batch_size must be a positive integer, got {batch_size!r}.")
    if not isinstance(kl_per_action_dim, bool):
        raise ValueError(f"HMP: kl_per_action_dim must be True or False, got {kl_per_action_dim!r}.")
    if not (isinstance(compile, bool) or compile == "auto"):
        raise ValueError(
            f"HMP: compile must be True, False or 'auto', got {compile!r}. True compiles the gradient step with "
            "torch.compile; 'auto' (the default) does so for runs long enough to repay the compilation."
        )
    if not (isinstance(retrace_lambda, int | float) and 0.0 <= retrace_lambda <= 1.0):
        raise ValueError(f"HMP: retrace_lambda must be in [0, 1], got {retrace_lambda!r}. Acme uses 0.95.")


def check_spaces(
    observation_space: spaces.Space,
    action_space: spaces.Space,
    policy: str | type[HMPPolicy],
    policy_aliases: dict[str, type],
    policy_kwargs: dict[str, Any] | None,
) -> None:
    """
    SB3's own checks of the spaces are assertions; these run first and say how to fix the env or the policy.

    :raises ValueError: Naming the space and the fix.
    """
    if not isinstance(action_space, spaces.Box):
        raise ValueError(
            f"HMP: the action space must be a gymnasium.spaces.Box, got {type(action_space).__name__}. "
            "HMP acts in a continuous box; wrap discrete-action envs or use DQN/PPO."
        )
    if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
        raise ValueError(
            "HMP: the action space must be bounded (finite low and high), because components act in the normalized "
            "box [-1, 1]. Rescale the env's actions, e.g. with gymnasium.wrappers.RescaleAction."
        )
    policy_class = policy_aliases[policy] if isinstance(policy, str) else policy
    explicit = (policy_kwargs or {}).get("features_extractor_class")
    extractor = explicit or inspect.signature(policy_class).parameters["features_extractor_class"].default
    if isinstance(observation_space, spaces.Dict):
        if extractor is FlattenExtractor:
            raise ValueError(
                "HMP: Dict observations need policy='MultiInputPolicy' (SB3's CombinedExtractor for the actor, the "
                "selector and the critic), or a features_extractor_class that takes a dict."
            )
    elif extractor is CombinedExtractor:
        raise ValueError(
            f"HMP: MultiInputPolicy (CombinedExtractor) needs Dict observations, got {type(observation_space).__name__}. "
            "Use policy='MlpPolicy'."
        )
    elif (
        explicit is None
        and extractor is FlattenExtractor
        and is_image_space(observation_space, check_channels=False, normalized_image=False)
        and len(observation_space.shape or ()) == 3
    ):
        raise ValueError(
            "HMP: image observations need a CNN features extractor: pass policy='CnnPolicy' (SB3's NatureCNN, as for "
            "SAC), or your own BaseFeaturesExtractor as policy_kwargs=dict(features_extractor_class=...). To feed the "
            "raw pixels to an MLP, pass features_extractor_class=FlattenExtractor."
        )
