import rl_zoo3
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

from sb3_hmp import HMP
from sb3_hmp.zoo import register_zoo_algorithms


def test_hmp_variants_and_hoof_land_in_rl_zoos_tables():
    names = register_zoo_algorithms({"nc2": {"policy_kwargs": {"components": "NC2"}}})
    assert names[:2] == ["hmp", "hmp_nc2"]
    assert rl_zoo3.ALGOS["hmp"] is HMP and rl_zoo3.ALGOS["hmp_nc2"] is HMP
    for name in ("hmp", "hmp_nc2"):
        assert name in HYPERPARAMS_SAMPLER and name in HYPERPARAMS_CONVERTER
    assert {"hoof_a2c", "hoof_trpo"} <= set(rl_zoo3.ALGOS)
    params = {
        "learning_rate": 1e-3,
        "batch_size_pow": 4,
        "sequence_length": 5,
        "n_action_samples": 10,
        "target_update_interval": 25,
        "train_freq": 4,
        "retrace_lambda": 1.0,
        "epsilon": 0.1,
        "one_minus_gamma": 0.01,
        "squash_steps": 1,
        "critic_net_arch": "medium",
    }
    assert HYPERPARAMS_CONVERTER["hmp_nc2"](params)["policy_kwargs"]["components"] == "NC2"
