import pytest

from sb3_hmp.zoo.command_line import prepare_train_arguments
from sb3_hmp.zoo.hyperparams_file import evaluate_cli_hyperparams

VARIANTS = {"nc2": {"batch_size": 8, "policy_kwargs": {"components": "NC2"}}}
BASE = ["--env", "Pendulum-v1", "-conf", "zoo_configs/hmp.yml", "--seed", "3"]


def _params(arguments):
    start = arguments.index("-params") + 1
    return evaluate_cli_hyperparams(arguments[start:])


def test_other_algorithms_and_plain_hmp_pass_through_unchanged():
    arguments = ["--algo", "sac", "--env", "Pendulum-v1", "-params", "anything:1"]
    assert prepare_train_arguments(arguments, VARIANTS) == arguments
    assert prepare_train_arguments(["--algo", "hmp", *BASE], VARIANTS) == ["--algo", "hmp", *BASE]


def test_a_variant_becomes_one_merged_params_option():
    arguments = prepare_train_arguments(["--algo", "hmp_nc2", *BASE, "-params", "learning_rate:5e-4"], VARIANTS)
    assert arguments[:2] == ["--seed", "3"]
    assert arguments.count("-params") == 1
    params = _params(arguments)
    # The Pendulum entry's critic stays; the variant replaces the components; the user's -params stay too.
    assert params["policy_kwargs"] == {"components": "NC2", "critic_net_arch": [64, 64]}
    assert params["batch_size"] == 8
    assert params["learning_rate"] == 5e-4


def test_users_policy_kwargs_merge_over_the_variant():
    arguments = prepare_train_arguments(
        ["--algo", "hmp_nc2", *BASE, "-params", "policy_kwargs:dict(critic_net_arch=[8])"], VARIANTS
    )
    assert _params(arguments)["policy_kwargs"] == {"components": "NC2", "critic_net_arch": [8]}


def test_bad_params_are_checked_with_the_entry():
    with pytest.raises(ValueError, match=r"hmp\.yml\[Pendulum-v1\] with variant 'nc2'.*batch_size must be a number"):
        prepare_train_arguments(["--algo", "hmp_nc2", *BASE, "-params", "batch_size:'8'"], VARIANTS)
    with pytest.raises(ValueError, match="unknown key 'sequence_len'"):
        prepare_train_arguments(["--algo", "hmp", *BASE, "-params", "sequence_len:3"], VARIANTS)


def test_optimize_is_refused_up_front_for_an_algorithm_without_a_sampler():
    with pytest.raises(ValueError, match=r"-optimize: --algo hoof_a2c has no Optuna sampler.*'a2c'"):
        prepare_train_arguments(["--algo", "hoof_a2c", "--env", "Hopper-v5", "-optimize"], VARIANTS)
    arguments = ["--algo", "a2c", "--env", "Hopper-v5", "--optimize-hyperparameters"]
    assert prepare_train_arguments(arguments, VARIANTS) == arguments
