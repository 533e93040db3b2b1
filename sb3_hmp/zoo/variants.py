"""
Named HMP variants (the paper's studies): overrides applied on top of a task's entry in ``zoo_configs/hmp.yml``.

A variant ``nc2`` becomes the rl-zoo algorithm ``hmp_nc2``, so its runs land in ``logs/hmp_nc2/<env>_<id>/`` beside
``logs/sac/`` and rl-zoo's plots and ``enjoy`` tell them apart by algorithm name.
"""

import os
import re
from pathlib import Path
from typing import Any

import yaml
from torch import nn

from sb3_hmp.zoo.hyperparams_file import evaluate_kwargs

VARIANTS_ENV_VAR = "SB3_HMP_VARIANTS"
DEFAULT_VARIANTS_FILE = Path("zoo_configs") / "hmp_variants.yml"
VARIANT_PREFIX = "hmp_"
_NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9_.\-]*$")


def variants_file() -> Path:
    """:return: ``$SB3_HMP_VARIANTS`` if set, else ``zoo_configs/hmp_variants.yml`` (relative to the cwd, like ``-conf``)."""
    return Path(os.environ.get(VARIANTS_ENV_VAR, DEFAULT_VARIANTS_FILE))


def load_variants(path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """
    Load and check the variants file.

    :param path: The file (default: ``variants_file()``). A missing default file gives no variants; a missing
        explicit file (argument or environment variable) is an error.
    :return: Overrides by variant name.
    """
    explicit = path is not None or VARIANTS_ENV_VAR in os.environ
    path = Path(path) if path is not None else variants_file()
    if not path.is_file():
        if explicit:
            raise ValueError(f"HMP variants file {str(path)!r} does not exist. Fix ${VARIANTS_ENV_VAR} or the path.")
        return {}
    with path.open() as file:
        content = yaml.safe_load(file) or {}
    if not isinstance(content, dict):
        raise ValueError(f"{path}: a variants file maps names to overrides, got {type(content).__name__}.")
    for name, overrides in content.items():
        if not isinstance(name, str) or not _NAME_PATTERN.match(name):
            raise ValueError(f"{path}: variant name {name!r} must be lower case letters, digits, '.', '_' or '-'.")
        if not isinstance(overrides, dict):
            raise ValueError(f"{path}[{name}] must be a mapping of hyperparameters, got {overrides!r}.")
        if "policy_kwargs" in overrides:
            evaluate_kwargs(overrides["policy_kwargs"], f"{path}[{name}].policy_kwargs")
    return content


def variant_of(algo: str) -> str | None:
    """:return: The variant name of an algorithm name such as ``hmp_nc2``, or None for anything else."""
    return algo[len(VARIANT_PREFIX) :] if algo.startswith(VARIANT_PREFIX) else None


def apply_overrides(entry: dict[str, Any], overrides: dict[str, Any], where: str) -> dict[str, Any]:
    """
    Merge overrides into an entry: top-level keys replace, ``policy_kwargs`` keys replace one by one.

    :param entry: The task's entry.
    :param overrides: A variant, or the ``-params`` of the command line.
    :param where: For error messages.
    :return: A new entry.
    """
    merged = dict(entry)
    for key, value in overrides.items():
        if key == "policy_kwargs":
            base = evaluate_kwargs(entry.get("policy_kwargs", {}), f"{where}.policy_kwargs")
            merged[key] = {**base, **evaluate_kwargs(value, f"{where}.policy_kwargs")}
        else:
            merged[key] = value
    return merged


def to_literal(value: Any) -> str:
    """
    Write a value as a Python expression that rl-zoo3's ``StoreDict`` evaluates back to it (``nn`` is in its namespace).

    :param value: Plain data, possibly holding ``torch.nn`` classes (activations).
    :return: The expression.
    """
    if isinstance(value, dict):
        return "{" + ", ".join(f"{to_literal(key)}: {to_literal(item)}" for key, item in value.items()) + "}"
    if isinstance(value, list | tuple):
        items = ", ".join(to_literal(item) for item in value)
        return f"[{items}]" if isinstance(value, list) else f"({items}{',' if len(value) == 1 else ''})"
    class_name = getattr(value, "__name__", "") if isinstance(value, type) else ""
    if class_name and getattr(nn, class_name, None) is value:
        return f"nn.{class_name}"
    if value is None or isinstance(value, bool | int | float | str):
        return repr(value)
    raise ValueError(f"cannot pass {value!r} through rl-zoo's -params; use plain data or torch.nn classes.")
