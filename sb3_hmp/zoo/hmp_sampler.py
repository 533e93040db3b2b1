"""Optuna search space of HMP for rl-zoo3's ``-optimize``, and the converter that turns a stored trial into hyperparameters."""

from collections.abc import Callable
from typing import Any

import optuna

CRITIC_NET_ARCHS: dict[str, list[int]] = {"small": [64, 64], "medium": [256, 256], "big": [400, 300]}
# Component presets searched by the plain ``hmp`` algorithm; a variant keeps its own policy settings fixed.
SEARCHED_COMPONENTS = ["MPO", "RHPO", "NC2", "NC9", "NKCD"]

Sampler = Callable[[optuna.Trial, int, int, dict], dict[str, Any]]
Converter = Callable[[dict[str, Any]], dict[str, Any]]


def convert_hmp_params(sampled_params: dict[str, Any], fixed_policy_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    Turn Optuna parameters into HMP hyperparameters (also used by rl-zoo3 to load a trial with ``--trial-id``).

    :param sampled_params: The trial's parameters.
    :param fixed_policy_kwargs: Policy settings the trial did not search (a variant's ``policy_kwargs``).
    :return: Keyword arguments of ``HMP``.
    """
    hyperparams = dict(sampled_params)
    hyperparams["gamma"] = 1.0 - hyperparams.pop("one_minus_gamma")
    hyperparams["batch_size"] = 2 ** hyperparams.pop("batch_size_pow")
    policy_kwargs: dict[str, Any] = dict(fixed_policy_kwargs or {})
    policy_kwargs["critic_net_arch"] = CRITIC_NET_ARCHS[hyperparams.pop("critic_net_arch")]
    if "components" in hyperparams:
        policy_kwargs["components"] = hyperparams.pop("components")
    hyperparams["policy_kwargs"] = policy_kwargs
    return hyperparams


def sample_hmp_params(
    trial: optuna.Trial,
    n_actions: int,
    n_envs: int,
    additional_args: dict,
    fixed_policy_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """
    Sample HMP hyperparameters: the learning rate, batch size, Retrace window and lambda, E-step samples and KL bound,
    the critic's and the policy's target periods, update cadence, discount, squashing, critic size and (unless a
    variant fixes them) the component preset.

    :param trial: The Optuna trial.
    :param n_actions: Action dimension (unused: HMP needs no action noise).
    :param n_envs: Number of envs (unused).
    :param additional_args: rl-zoo3's extra arguments (unused: HMP takes no HER buffer).
    :param fixed_policy_kwargs: A variant's ``policy_kwargs``, kept as they are; without ``components`` in them,
        ``SEARCHED_COMPONENTS`` are searched.
    :return: Keyword arguments of ``HMP``.
    """
    params: dict[str, Any] = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 4, 7),
        "sequence_length": trial.suggest_categorical("sequence_length", [5, 10, 20]),
        "n_action_samples": trial.suggest_categorical("n_action_samples", [10, 20, 40]),
        "target_update_interval": trial.suggest_categorical("target_update_interval", [25, 50, 100, 200]),
        "target_policy_update_interval": trial.suggest_categorical("target_policy_update_interval", [10, 25, 50, 100]),
        # Env steps per update and gradient steps per update: Acme's MPO learner takes a step per 8 env steps, SAC one
        # per env step, zoo_configs/hmp.yml two per env step (measured: docs/results.md).
        "train_freq": trial.suggest_categorical("train_freq", [1, 2, 4, 8]),
        "gradient_steps": trial.suggest_categorical("gradient_steps", [1, 2, 4]),
        "retrace_lambda": trial.suggest_categorical("retrace_lambda", [0.8, 0.9, 0.95, 1.0]),
        "epsilon": trial.suggest_float("epsilon", 0.01, 0.3, log=True),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 1e-3, 0.03, log=True),
        "squash_steps": trial.suggest_categorical("squash_steps", [1, 2]),
        "critic_net_arch": trial.suggest_categorical("critic_net_arch", list(CRITIC_NET_ARCHS)),
    }
    if "components" not in (fixed_policy_kwargs or {}):
        params["components"] = trial.suggest_categorical("components", SEARCHED_COMPONENTS)
    return convert_hmp_params(params, fixed_policy_kwargs)


def make_variant_sampler(fixed_policy_kwargs: dict[str, Any]) -> Sampler:
    """:return: ``sample_hmp_params`` with the ``policy_kwargs`` of a variant held fixed."""

    def sample_variant_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        return sample_hmp_params(trial, n_actions, n_envs, additional_args, fixed_policy_kwargs)

    return sample_variant_params


def make_variant_converter(fixed_policy_kwargs: dict[str, Any]) -> Converter:
    """:return: ``convert_hmp_params`` with the ``policy_kwargs`` of a variant held fixed."""

    def convert_variant_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
        return convert_hmp_params(sampled_params, fixed_policy_kwargs)

    return convert_variant_params
