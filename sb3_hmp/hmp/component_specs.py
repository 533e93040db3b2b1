"""
Component specs of a Hyperparameter Mixture Policy: validation, defaults, presets and random draws.

A spec is a plain dict (so it can be written in rl-zoo YAML), e.g.
``{"type": "gaussian", "init_std": 0.3, "net_arch": [200], "activation": "elu", "learning_rate": 2e-4}``.
"""

import copy
from typing import Any

import numpy as np
from torch import nn

from sb3_hmp.common.components import (
    CategoricalFamily,
    ComponentFamily,
    DiscreteGaussianFamily,
    GaussianFamily,
    KumaraswamyFamily,
)
from sb3_hmp.common.components.kumaraswamy import MIN_CONCENTRATION

ComponentSpec = dict[str, Any]

FAMILY_ALIASES = {
    "gaussian": "gaussian",
    "n": "gaussian",
    "kumaraswamy": "kumaraswamy",
    "k": "kumaraswamy",
    "categorical": "categorical",
    "c": "categorical",
    "discrete_gaussian": "discrete_gaussian",
    "d": "discrete_gaussian",
}

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "elu": nn.ELU,
    "leaky_relu": nn.LeakyReLU,
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
}
# SB3's ``activation_fn`` is a class; components take one of these names instead (a YAML file can hold it).
ACTIVATION_NAMES: dict[type[nn.Module], str] = {activation: name for name, activation in ACTIVATIONS.items()}

# Per-parameter KL bounds epsilon_p. Gaussian values are Acme's MPO defaults (epsilon_mean 2.5e-3, epsilon_stddev
# 1e-6); categorical is Acme's CategoricalPolicyLossConfig (2.5e-3). The Kumaraswamy and discrete-Gaussian values are
# ours: the paper's table is not public.
DEFAULT_KL_BOUNDS: dict[str, dict[str, float]] = {
    "gaussian": {"mean": 2.5e-3, "std": 1e-6},
    "kumaraswamy": {"a": 1e-3, "b": 1e-3},
    "categorical": {"logits": 2.5e-3},
    "discrete_gaussian": {"mean": 2.5e-3, "std": 1e-5},
}

# Initial Lagrange multipliers lambda_p = softplus(log_lambda_p): Acme's init_log_alpha_mean 10 and init_log_alpha_stddev
# 1000; Acme's categorical init_log_alpha 3.
DEFAULT_INITIAL_MULTIPLIERS: dict[str, dict[str, float]] = {
    "gaussian": {"mean": 10.0, "std": 1000.0},
    "kumaraswamy": {"a": 10.0, "b": 10.0},
    "categorical": {"logits": 3.0},
    "discrete_gaussian": {"mean": 10.0, "std": 1000.0},
}

COMMON_DEFAULTS: dict[str, Any] = {
    "net_arch": [200],  # the paper's standard pi_l = [200]
    "activation": "elu",  # the paper's standard activation
    "learning_rate": None,  # None: the algorithm's learning_rate (paper standard 2e-4)
    "kl_bounds": None,
    "distractor": False,
}
FAMILY_DEFAULTS: dict[str, dict[str, Any]] = {
    "gaussian": {"init_std": 1.0},
    "kumaraswamy": {"init_concentration": 1.0},
    "categorical": {"n_bins": 5},
    "discrete_gaussian": {"n_bins": 5, "init_std": 1.0},
}

PRESETS: dict[str, list[ComponentSpec]] = {
    "MPO": [{"type": "gaussian", "init_std": 1.0}],
    "RHPO": [{"type": "gaussian", "init_std": 1.0} for _ in range(4)],
    "NC2": [{"type": "gaussian", "init_std": 0.3}, {"type": "categorical", "n_bins": 2}],
    "NC9": [{"type": "gaussian", "init_std": 0.3}, {"type": "categorical", "n_bins": 9}],
    "NKCD": [
        {"type": "gaussian", "init_std": 1.0},
        {"type": "kumaraswamy", "init_concentration": 1.0},
        {"type": "categorical", "n_bins": 5},
        {"type": "discrete_gaussian", "n_bins": 5},
    ],
    # Single components of the paper's figures 3 and 4.
    "N": [{"type": "gaussian", "init_std": 1.0}],
    "N0.3": [{"type": "gaussian", "init_std": 0.3}],
    "N3.0": [{"type": "gaussian", "init_std": 3.0}],
    "K": [{"type": "kumaraswamy", "init_concentration": 1.0}],
    "C": [{"type": "categorical", "n_bins": 5}],
    "C2": [{"type": "categorical", "n_bins": 2}],
    "C9": [{"type": "categorical", "n_bins": 9}],
    "D": [{"type": "discrete_gaussian", "n_bins": 5}],
}

# Choices for "random:K" (paper section 5.2: random distribution type, initialization, architecture and activation).
RANDOM_CHOICES: dict[str, list[Any]] = {
    "type": ["gaussian", "kumaraswamy", "categorical", "discrete_gaussian"],
    "init_std": [0.3, 1.0, 3.0],
    "init_concentration": [0.5, 1.0, 2.0],
    "n_bins": [2, 5, 9],
    "net_arch": [[20], [200], [200, 200]],
    "activation": ["elu", "leaky_relu", "tanh"],
}


def preset_names() -> list[str]:
    """:return: Names accepted by ``components``, besides ``"random:K"``."""
    return [*PRESETS, "random:K"]


def _fail(field: str, problem: str, fix: str) -> None:
    subject = f"components: {field}" if field else "components:"
    raise ValueError(f"{subject} {problem}. {fix}")


def _validate_positive_number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value) or value <= 0:
        _fail(field, f"must be a positive finite number, got {value!r}", "Pass e.g. 0.3.")
    return float(value)


def _validate_family_values(resolved: ComponentSpec, where: str) -> None:
    if "init_std" in resolved:
        resolved["init_std"] = _validate_positive_number(resolved["init_std"], f"{where}.init_std")
    if "init_concentration" in resolved:
        value = _validate_positive_number(resolved["init_concentration"], f"{where}.init_concentration")
        if value <= MIN_CONCENTRATION:
            _fail(f"{where}.init_concentration", f"must exceed {MIN_CONCENTRATION}, got {value}", "Pass e.g. 1.0 (uniform).")
        resolved["init_concentration"] = value
    if "n_bins" in resolved:
        n_bins = resolved["n_bins"]
        if isinstance(n_bins, bool) or not isinstance(n_bins, int) or n_bins < 2:
            _fail(f"{where}.n_bins", f"must be an integer >= 2, got {n_bins!r}", "Use 2 for bang-bang control, or e.g. 5.")
    if not isinstance(resolved["distractor"], bool):
        _fail(f"{where}.distractor", f"must be True or False, got {resolved['distractor']!r}", "Pass a bool.")


def _validated_kl_bounds(overrides: Any, family: str, where: str) -> dict[str, float]:
    bounds = dict(DEFAULT_KL_BOUNDS[family])
    if overrides is None:
        return bounds
    if not isinstance(overrides, dict):
        _fail(f"{where}.kl_bounds", f"must be a dict, got {overrides!r}", f"Keys: {sorted(bounds)}.")
    for name, value in overrides.items():
        if name not in bounds:
            _fail(f"{where}.kl_bounds.{name}", f"is not a parameter of a {family} component", f"Keys: {sorted(bounds)}.")
        bounds[name] = _validate_positive_number(value, f"{where}.kl_bounds.{name}")
    return bounds


def validate_component_spec(spec: Any, index: int, defaults: dict[str, Any] | None = None) -> ComponentSpec:
    """
    Check one spec and fill in its defaults.

    :param spec: The user's dict.
    :param index: Its position in the list, for error messages.
    :param defaults: Replacements of ``COMMON_DEFAULTS`` for keys the spec does not set (e.g. ``net_arch`` and
        ``activation`` from SB3's ``policy_kwargs``); they are validated like the spec's own values.
    :return: A new dict with every key set.
    """
    where = f"[{index}]"
    if not isinstance(spec, dict):
        _fail(where, f"must be a dict such as {{'type': 'gaussian'}}, got {spec!r}", "Use a preset name or a list of dicts.")
    if "type" not in spec:
        _fail(f"{where}.type", "is missing", f"Set one of {sorted(set(FAMILY_ALIASES.values()))}.")
    family = FAMILY_ALIASES.get(str(spec["type"]).lower())
    if family is None:
        _fail(f"{where}.type", f"is unknown: {spec['type']!r}", f"Use one of {sorted(set(FAMILY_ALIASES.values()))}.")
    assert family is not None
    allowed = {"type", *COMMON_DEFAULTS, *FAMILY_DEFAULTS[family]}
    unknown = sorted(set(spec) - allowed)
    if unknown:
        _fail(f"{where}", f"has keys {unknown} that a {family} component does not take", f"Allowed keys: {sorted(allowed)}.")
    common = {**COMMON_DEFAULTS, **(defaults or {})}
    resolved: ComponentSpec = {"type": family, **copy.deepcopy(common), **FAMILY_DEFAULTS[family]}
    resolved.update({key: copy.deepcopy(value) for key, value in spec.items() if key != "type"})

    net_arch = resolved["net_arch"]
    if not isinstance(net_arch, list | tuple) or any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in net_arch):
        _fail(f"{where}.net_arch", f"must be a list of positive layer widths, got {net_arch!r}", "Pass e.g. [200, 200].")
    resolved["net_arch"] = list(net_arch)
    if str(resolved["activation"]).lower() not in ACTIVATIONS:
        _fail(f"{where}.activation", f"is unknown: {resolved['activation']!r}", f"Use one of {sorted(ACTIVATIONS)}.")
    resolved["activation"] = str(resolved["activation"]).lower()
    if resolved["learning_rate"] is not None:
        resolved["learning_rate"] = _validate_positive_number(resolved["learning_rate"], f"{where}.learning_rate")
    _validate_family_values(resolved, where)
    resolved["kl_bounds"] = _validated_kl_bounds(resolved["kl_bounds"], family, where)
    return resolved


def draw_random_components(n_components: int, seed: int | None) -> list[ComponentSpec]:
    """
    Draw ``n_components`` specs with random family, initialization, architecture and activation.

    :param n_components: K of ``"random:K"``.
    :param seed: Seed of the draw (the model's seed), so the same seed gives the same mixture.
    """
    rng = np.random.default_rng(seed)
    specs = []
    for _ in range(n_components):
        family = str(rng.choice(RANDOM_CHOICES["type"]))
        spec: ComponentSpec = {"type": family}
        for key in FAMILY_DEFAULTS[family]:
            spec[key] = RANDOM_CHOICES[key][rng.integers(len(RANDOM_CHOICES[key]))]
        spec["net_arch"] = list(RANDOM_CHOICES["net_arch"][rng.integers(3)])
        spec["activation"] = RANDOM_CHOICES["activation"][rng.integers(3)]
        specs.append(spec)
    return specs


def resolve_components(
    components: Any, seed: int | None = None, defaults: dict[str, Any] | None = None
) -> list[ComponentSpec]:
    """
    Turn the ``components`` argument (a preset name, ``"random:K"`` or a list of specs) into validated specs.

    :param components: What the user passed.
    :param seed: Seed for ``"random:K"``.
    :param defaults: ``net_arch`` and/or ``activation`` for every component that does not set its own (presets set
        neither; ``"random:K"`` draws set both).
    :return: A non-empty list of complete specs.
    """
    unknown = sorted(set(defaults or {}) - {"net_arch", "activation"})
    if unknown:
        raise ValueError(f"resolve_components: defaults can set 'net_arch' and 'activation', got {unknown}.")
    if isinstance(components, str):
        if components.lower().startswith("random:"):
            count = components.split(":", 1)[1]
            if not count.isdigit() or int(count) < 1:
                _fail("'random:K'", f"needs a positive integer K, got {components!r}", "Pass e.g. 'random:10'.")
            specs: list = draw_random_components(int(count), seed)
        elif components in PRESETS:
            specs = copy.deepcopy(PRESETS[components])
        else:
            _fail(f"{components!r}", "is not a known preset", f"Use one of {preset_names()} or a list of component dicts.")
    elif isinstance(components, list | tuple):
        specs = list(components)
    else:
        _fail("", f"must be a preset name or a list of dicts, got {type(components).__name__}", f"Presets: {preset_names()}.")
    if len(specs) == 0:
        _fail("list", "is empty", "Give at least one component, e.g. [{'type': 'gaussian'}].")
    resolved = [validate_component_spec(spec, index, defaults) for index, spec in enumerate(specs)]
    if all(spec["distractor"] for spec in resolved):
        _fail("list", "holds only distractors", "Add at least one trainable component.")
    return resolved


def make_family(spec: ComponentSpec, action_dim: int, ball_radius: float) -> ComponentFamily:
    """
    :param spec: A validated spec.
    :param action_dim: Number of action dimensions.
    :param ball_radius: Radius delta of eq. (9) for discrete families.
    :return: The family object holding the spec's distribution maths.
    """
    if spec["type"] == "gaussian":
        return GaussianFamily(action_dim)
    if spec["type"] == "kumaraswamy":
        return KumaraswamyFamily(action_dim)
    if spec["type"] == "categorical":
        return CategoricalFamily(action_dim, spec["n_bins"], ball_radius)
    return DiscreteGaussianFamily(action_dim, spec["n_bins"], ball_radius)


def group_key(spec: ComponentSpec) -> tuple:
    """
    Components with the same key share family, head shape and trunk, so their networks run as one batched matmul.
    """
    return (spec["type"], spec.get("n_bins"), tuple(spec["net_arch"]), spec["activation"])
