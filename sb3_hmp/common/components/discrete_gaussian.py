"""Discrete Gaussian controllers: a categorical over the bins whose probabilities follow a Gaussian (mu, sigma)."""

from typing import ClassVar

import torch as th

from sb3_hmp.common.components.base import DistributionParams, mean_and_std, mean_and_std_initial_bias
from sb3_hmp.common.components.discrete import DiscreteFamily, normalize_bin_logits

MIN_STD = 1e-3


class DiscreteGaussianFamily(DiscreteFamily):
    """
    P(c_k) proportional to exp(-(c_k - mu)^2 / (2 sigma^2)) per dimension, which embeds the order of the bins.
    mu is unbounded, sigma = softplus(raw) + MIN_STD initialized at ``init_std``; mu and sigma are decoupled.
    """

    parameter_names: ClassVar[tuple[str, ...]] = ("mean", "std")

    @property
    def raw_output_dim(self) -> int:
        return 2 * self.action_dim

    def distribution_params(self, raw: th.Tensor) -> DistributionParams:
        return mean_and_std(raw, self.action_dim, MIN_STD)

    def initial_raw_bias(self, spec: dict) -> th.Tensor:
        return mean_and_std_initial_bias(self.action_dim, spec["init_std"], MIN_STD)

    def bin_log_probs(self, params: DistributionParams) -> th.Tensor:
        mean, std = params["mean"].unsqueeze(-1), params["std"].unsqueeze(-1)
        logits = -0.5 * ((self.centres(mean) - mean) / std) ** 2
        return normalize_bin_logits(logits)
