"""rl-zoo3 integration: algorithm registration, named HMP variants, hyperparameter checks and the Optuna space."""

from sb3_hmp.zoo.hmp_sampler import convert_hmp_params, sample_hmp_params
from sb3_hmp.zoo.registration import register_zoo_algorithms
from sb3_hmp.zoo.variants import load_variants

__all__ = ["convert_hmp_params", "load_variants", "register_zoo_algorithms", "sample_hmp_params"]
