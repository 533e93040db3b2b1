import optuna

from sb3_hmp.zoo.hmp_sampler import SEARCHED_COMPONENTS, convert_hmp_params, make_variant_converter, sample_hmp_params

PARAMS = {
    "learning_rate": 3e-4,
    "batch_size_pow": 5,
    "sequence_length": 10,
    "n_action_samples": 20,
    "target_update_interval": 50,
    "target_policy_update_interval": 25,
    "train_freq": 4,
    "gradient_steps": 2,
    "retrace_lambda": 0.9,
    "epsilon": 0.05,
    "one_minus_gamma": 0.01,
    "squash_steps": 2,
    "critic_net_arch": "small",
}


def test_sampled_params_become_hmp_keyword_arguments():
    hyperparams = sample_hmp_params(optuna.trial.FixedTrial({**PARAMS, "components": "NC2"}), 1, 1, {})
    assert hyperparams["batch_size"] == 32 and hyperparams["train_freq"] == 4 and hyperparams["gradient_steps"] == 2
    assert hyperparams["target_update_interval"] == 50 and hyperparams["target_policy_update_interval"] == 25
    assert abs(hyperparams["gamma"] - 0.99) < 1e-12
    assert hyperparams["policy_kwargs"] == {"critic_net_arch": [64, 64], "components": "NC2"}
    assert "one_minus_gamma" not in hyperparams and "batch_size_pow" not in hyperparams


def test_the_converter_rebuilds_a_stored_trial():
    # rl-zoo3 loads --trial-id runs through the converter, from the trial's stored params.
    assert convert_hmp_params({**PARAMS, "components": "MPO"}) == sample_hmp_params(
        optuna.trial.FixedTrial({**PARAMS, "components": "MPO"}), 1, 1, {}
    )
    variant = {"components": "NKCD", "selector": "unconditional"}
    assert make_variant_converter(variant)(dict(PARAMS))["policy_kwargs"] == {**variant, "critic_net_arch": [64, 64]}


def test_a_study_searches_components_unless_a_variant_fixes_them():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    seen = set()
    for _ in range(20):
        trial = study.ask()
        seen.add(sample_hmp_params(trial, 1, 1, {})["policy_kwargs"]["components"])
        study.tell(trial, 0.0)
    assert seen <= set(SEARCHED_COMPONENTS) and len(seen) > 1
    trial = study.ask()
    fixed = sample_hmp_params(trial, 1, 1, {}, {"components": [{"type": "gaussian"}], "selector_net_arch": [8]})
    assert fixed["policy_kwargs"]["components"] == [{"type": "gaussian"}]
    assert fixed["policy_kwargs"]["selector_net_arch"] == [8]
    assert "components" not in trial.params
