"""Low-level controller families of a Hyperparameter Mixture Policy."""

from sb3_hmp.common.components.base import ComponentFamily, DistributionParams, with_online_parameter
from sb3_hmp.common.components.categorical import CategoricalFamily
from sb3_hmp.common.components.discrete_gaussian import DiscreteGaussianFamily
from sb3_hmp.common.components.gaussian import GaussianFamily
from sb3_hmp.common.components.kumaraswamy import KumaraswamyFamily

__all__ = [
    "CategoricalFamily",
    "ComponentFamily",
    "DiscreteGaussianFamily",
    "DistributionParams",
    "GaussianFamily",
    "KumaraswamyFamily",
    "with_online_parameter",
]
