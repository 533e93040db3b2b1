import pytest

from sb3_hmp.zoo.hyperparams_file import (
    evaluate_cli_hyperparams,
    evaluate_kwargs,
    find_entry,
    load_hyperparams_file,
    validate_hmp_entry,
)
from sb3_hmp.zoo.variants import apply_overrides, load_variants

GOOD = {"n_timesteps": 1000, "policy": "MlpPolicy", "learning_rate": "lin_1e-3", "policy_kwargs": "dict(components='NC2')"}


@pytest.mark.parametrize("config", ["hmp", "sac", "td3", "ddpg"])
def test_shipped_configs_cover_the_paper_tasks(config):
    entries = load_hyperparams_file(f"zoo_configs/{config}.yml")
    for task in (
        "cartpole-swingup",
        "cheetah-run",
        "finger-spin",
        "quadruped-run",
        "humanoid-run",
        "reacher-hard",
        "walker-walk",
    ):
        assert f"sb3_hmp/dmc-{task}-v0" in entries
    for env_id in ("sb3_hmp/anymal-walk-v0", "sb3_hmp/anymal-run-v0", "HalfCheetah-v5", "Pendulum-v1"):
        assert env_id in entries
    assert sum(env_id.startswith("sb3_hmp/metaworld-") for env_id in entries) >= 5
    assert all("n_timesteps" in entry for entry in entries.values())


def test_every_hmp_entry_is_valid_alone_and_with_every_variant():
    entries = load_hyperparams_file("zoo_configs/hmp.yml")
    variants = load_variants("zoo_configs/hmp_variants.yml")
    for env_id, entry in entries.items():
        validate_hmp_entry(entry, env_id)
        for name, overrides in variants.items():
            validate_hmp_entry(apply_overrides(entry, overrides, name), f"{env_id} with {name}")


def test_entry_lookup_falls_back_to_default_and_suggests_close_ids():
    assert find_entry({"default": {"n_timesteps": 5}}, "Hopper-v5", "f.yml") == {"n_timesteps": 5}
    with pytest.raises(ValueError, match=r"no entry for --env 'Pendulum-v2'.*Did you mean \['Pendulum-v1'\]"):
        find_entry({"Pendulum-v1": {}}, "Pendulum-v2", "f.yml")


def test_missing_config_file_names_the_flag(tmp_path):
    with pytest.raises(ValueError, match=r"-conf .*no such file"):
        load_hyperparams_file(tmp_path / "missing.yml")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"batch_size": "32"}, r"where\.batch_size must be a number"),
        ({"action_penalty": 1}, r"where\.action_penalty must be true or false"),
        ({"learning_rate": "cos_1e-3"}, "not a schedule rl-zoo3 knows"),
        ({"n_timesteps": -1}, "n_timesteps must be a positive number"),
        ({"n_envs": 0}, "n_envs must be a positive integer"),
        ({"policy": "SacPolicy"}, "MlpPolicy"),
        ({"policy_kwargs": "dict(critic_arch=[64])"}, "unknown key 'critic_arch'. Did you mean 'critic_net_arch'"),
        ({"policy_kwargs": "dict(components='NC3')"}, r"policy_kwargs\.components: 'NC3' is not a known preset"),
        ({"policy_kwargs": "dict(components=[{'type': 'gaussian', 'std': 1}])"}, "does not take"),
        ({"policy_kwargs": "[1, 2]"}, "must be a dict"),
        ({"policy_kwargs": "dict(components="}, "cannot evaluate"),
    ],
)
def test_bad_hmp_entries_name_the_field(change, message):
    with pytest.raises(ValueError, match=message):
        validate_hmp_entry({**GOOD, **change}, "where")


def test_policy_kwargs_are_checked_against_the_entrys_own_policy_class():
    # CnnPolicy takes ortho_init on top of HMPPolicy's arguments; MlpPolicy does not, and the error names it.
    validate_hmp_entry({**GOOD, "policy": "CnnPolicy", "policy_kwargs": "dict(ortho_init=False)"}, "where")
    with pytest.raises(ValueError, match=r"unknown key 'ortho_init'\. MlpPolicy takes"):
        validate_hmp_entry({**GOOD, "policy": "MlpPolicy", "policy_kwargs": "dict(ortho_init=False)"}, "where")


def test_a_missing_n_timesteps_is_reported():
    entry = {key: value for key, value in GOOD.items() if key != "n_timesteps"}
    with pytest.raises(ValueError, match="n_timesteps is missing"):
        validate_hmp_entry(entry, "where")


def test_strings_are_evaluated_in_rl_zoos_namespaces():
    from torch import nn

    assert evaluate_kwargs("dict(critic_activation_fn=nn.ELU)", "f") == {"critic_activation_fn": nn.ELU}
    assert evaluate_cli_hyperparams(["learning_rate:1e-3", "policy_kwargs:dict(a=[1, 2])"]) == {
        "learning_rate": 1e-3,
        "policy_kwargs": {"a": [1, 2]},
    }
    with pytest.raises(ValueError, match="-params 'batch_size:3a'"):
        evaluate_cli_hyperparams(["batch_size:3a"])


def test_hmp_entries_use_the_measured_cadence_and_batch():
    # docs/results.md ("Cadence"): two gradient steps per env step of 32 windows of 10 learned far faster per env step
    # than one, and than two of half the batch. Pendulum-v1 keeps the one step its solve time was measured with.
    import inspect

    from sb3_hmp import HMP

    defaults = {name: p.default for name, p in inspect.signature(HMP.__init__).parameters.items()}
    assert defaults["train_freq"] == 1 and defaults["gradient_steps"] == 2 and defaults["batch_size"] == 32
    for env_id, entry in load_hyperparams_file("zoo_configs/hmp.yml").items():
        assert entry.get("train_freq", 1) == 1, env_id
        assert entry.get("gradient_steps", 2) == (1 if env_id == "Pendulum-v1" else 2), env_id
        assert entry.get("batch_size", 32) == 32, env_id
