"""
Reading rl-zoo hyperparameter files the way rl-zoo3 does, and checking HMP entries before any work starts.

rl-zoo3 only finds a wrong key when the algorithm's constructor raises a ``TypeError``, after the environments are
built; these checks name the file, the entry, the field and the fix first.
"""

import difflib
import inspect
from pathlib import Path
from typing import Any

import rl_zoo3.exp_manager
import rl_zoo3.utils
import yaml

from sb3_hmp.hmp import HMP
from sb3_hmp.hmp.component_specs import resolve_components

# Keys that rl-zoo3's ExperimentManager consumes itself instead of passing them to the algorithm.
ZOO_KEYS = frozenset(
    {
        "n_timesteps",
        "n_envs",
        "policy",
        "normalize",
        "env_wrapper",
        "vec_env_wrapper",
        "frame_stack",
        "callback",
        "monitor_kwargs",
        "env_kwargs",
    }
)
# Constructor arguments that rl-zoo3 sets from the command line (-tb, --seed, --verbose, --device).
ZOO_SET_ARGUMENTS = frozenset({"self", "policy", "env", "tensorboard_log", "seed", "verbose", "device", "_init_setup_model"})
# Keys rl-zoo3 turns from "lin_<value>" strings into schedules.
SCHEDULE_KEYS = frozenset({"learning_rate"})


def _hmp_defaults() -> dict[str, Any]:
    parameters = inspect.signature(HMP.__init__).parameters
    return {name: parameter.default for name, parameter in parameters.items() if name not in ZOO_SET_ARGUMENTS}


def _policy_kwargs_names(policy_class: type) -> set[str]:
    """:return: The keyword arguments of the entry's policy class (CnnPolicy adds ``ortho_init`` to HMPPolicy's)."""
    parameters = inspect.signature(policy_class).parameters
    return {name for name in parameters if name not in {"self", "observation_space", "action_space", "lr_schedule"}}


def load_hyperparams_file(path: str | Path) -> dict[str, Any]:
    """
    Load a YAML hyperparameter file (rl-zoo3 reads it with ``yaml.safe_load`` too).

    :param path: The ``-conf`` file.
    :return: Entries by environment id.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(
            f"-conf {str(path)!r}: no such file. Pass e.g. -conf zoo_configs/hmp.yml (paths are relative to the cwd)."
        )
    with path.open() as file:
        content = yaml.safe_load(file)
    if not isinstance(content, dict):
        raise ValueError(f"{path}: a hyperparameter file maps environment ids to entries, got {type(content).__name__}.")
    return content


def find_entry(hyperparams_by_env: dict[str, Any], env_id: str, source: str) -> dict[str, Any]:
    """
    The entry rl-zoo3 would use for ``env_id``: its own, else ``default``.

    :param hyperparams_by_env: A loaded hyperparameter file.
    :param env_id: The ``--env`` id.
    :param source: The file name, for error messages.
    :return: A copy of the entry.
    """
    if env_id in hyperparams_by_env:
        entry = hyperparams_by_env[env_id]
    elif "default" in hyperparams_by_env:
        entry = hyperparams_by_env["default"]
    else:
        close = difflib.get_close_matches(env_id, list(hyperparams_by_env), n=3)
        hint = f" Did you mean {close}?" if close else ""
        raise ValueError(f"{source}: no entry for --env {env_id!r} and no 'default' entry.{hint} Add an entry for it.")
    if not isinstance(entry, dict):
        raise ValueError(f"{source}: the entry {env_id!r} must be a mapping of hyperparameters, got {entry!r}.")
    return dict(entry)


def evaluate_kwargs(value: Any, field: str) -> dict[str, Any]:
    """
    Turn a ``policy_kwargs``-like value into a dict, evaluating strings in rl-zoo3's own namespace (``nn``, ``th``...).

    :param value: A dict or a string such as ``"dict(components='NC2')"``.
    :param field: Where it comes from, for error messages.
    :return: The dict.
    """
    if isinstance(value, str):
        try:
            value = eval(value, vars(rl_zoo3.exp_manager))
        except Exception as error:
            raise ValueError(
                f"{field}: cannot evaluate {value!r} ({error}). Write a dict literal, e.g. \"dict(components='NC2')\"."
            ) from None
    if not isinstance(value, dict):
        raise ValueError(f"{field} must be a dict (or a string that evaluates to one), got {value!r}.")
    return value


def evaluate_cli_hyperparams(items: list[str]) -> dict[str, Any]:
    """
    Parse ``-params key:value`` items exactly as rl-zoo3's ``StoreDict`` does (values are Python expressions).

    :param items: The raw items.
    :return: Values by key.
    """
    parsed = {}
    for item in items:
        key, _, text = item.partition(":")
        try:
            parsed[key] = eval(text, vars(rl_zoo3.utils))
        except Exception as error:
            raise ValueError(
                f"-params {item!r}: cannot evaluate {text!r} ({error}). Use key:value, e.g. learning_rate:1e-3."
            ) from None
    return parsed


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_value(key: str, value: Any, default: Any, where: str) -> None:
    if key in SCHEDULE_KEYS and isinstance(value, str):
        kind, _, initial = value.partition("_")
        try:
            float(initial)
        except ValueError:
            initial = ""
        if kind != "lin" or not initial:
            raise ValueError(f"{where}.{key}: {value!r} is not a schedule rl-zoo3 knows. Use a number or 'lin_<initial>'.")
        return
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{where}.{key} must be true or false, got {value!r}.")
    elif _is_number(default) and not _is_number(value):
        raise ValueError(f"{where}.{key} must be a number, got {value!r}. Write e.g. {default!r} (use !!float 1e-3 in YAML).")


def validate_hmp_entry(entry: dict[str, Any], where: str) -> None:
    """
    Check an HMP entry: known keys, value types, ``policy_kwargs`` keys and components.

    :param entry: The merged entry (file, variant and ``-params``).
    :param where: E.g. ``"zoo_configs/hmp.yml[Pendulum-v1]"``, for error messages.
    """
    defaults = _hmp_defaults()
    allowed = set(defaults) | ZOO_KEYS
    for key in entry:
        if key not in allowed:
            close = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f"Did you mean {close[0]!r}?" if close else "See the HMP class docstring for its hyperparameters."
            raise ValueError(f"{where}: unknown key {key!r} for HMP. {hint}")
    if "n_timesteps" not in entry:
        raise ValueError(f"{where}: n_timesteps is missing (rl-zoo3 requires it). Add e.g. n_timesteps: !!float 1e6.")
    if not _is_number(entry["n_timesteps"]) or entry["n_timesteps"] <= 0:
        raise ValueError(f"{where}.n_timesteps must be a positive number, got {entry['n_timesteps']!r}.")
    n_envs = entry.get("n_envs", 1)
    if not isinstance(n_envs, int) or isinstance(n_envs, bool) or n_envs < 1:
        raise ValueError(f"{where}.n_envs must be a positive integer, got {n_envs!r}.")
    if "policy" in entry and entry["policy"] not in HMP.policy_aliases:
        raise ValueError(f"{where}.policy must be one of {sorted(HMP.policy_aliases)}, got {entry['policy']!r}.")
    for key, value in entry.items():
        if key in defaults and key != "policy_kwargs":
            _check_value(key, value, defaults[key], where)
    if "policy_kwargs" in entry:
        policy_kwargs = evaluate_kwargs(entry["policy_kwargs"], f"{where}.policy_kwargs")
        policy_name = entry.get("policy", "MlpPolicy")
        policy_class = HMP.policy_aliases[policy_name]
        names = _policy_kwargs_names(policy_class)
        for key in policy_kwargs:
            if key not in names:
                close = difflib.get_close_matches(key, sorted(names), n=1)
                hint = f"Did you mean {close[0]!r}?" if close else f"{policy_name} takes {sorted(names)}."
                raise ValueError(f"{where}.policy_kwargs: unknown key {key!r}. {hint}")
        if "components" in policy_kwargs:
            try:
                resolve_components(policy_kwargs["components"], seed=0)
            except ValueError as error:
                raise ValueError(f"{where}.policy_kwargs.{error}") from None
