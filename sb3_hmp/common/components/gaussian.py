"""Diagonal Gaussian controllers with decoupled mean and standard deviation."""

import math
from typing import ClassVar

import torch as th
from torch.distributions import Normal

from sb3_hmp.common.components.base import (
    ComponentFamily,
    DistributionParams,
    mean_and_std,
    mean_and_std_initial_bias,
)

MIN_STD = 1e-4
_HALF_LOG_TWO_PI = 0.5 * math.log(2.0 * math.pi)


class GaussianFamily(ComponentFamily):
    """
    Diagonal Gaussian over R^D with an unbounded mean, as in Acme's MPO: samples outside [-1, 1] are clipped by the
    environment and the critic, and can be discouraged by the MO-MPO action penalty.

    std = softplus(raw) + MIN_STD, initialized at ``init_std``.
    """

    parameter_names: ClassVar[tuple[str, ...]] = ("mean", "std")

    @property
    def raw_output_dim(self) -> int:
        return 2 * self.action_dim

    def distribution_params(self, raw: th.Tensor) -> DistributionParams:
        return mean_and_std(raw, self.action_dim, MIN_STD)

    def initial_raw_bias(self, spec: dict) -> th.Tensor:
        return mean_and_std_initial_bias(self.action_dim, spec["init_std"], MIN_STD)

    @staticmethod
    def _normal(params: DistributionParams) -> Normal:
        return Normal(params["mean"], params["std"], validate_args=False)

    def log_prob(self, params: DistributionParams, actions: th.Tensor) -> th.Tensor:
        # [G, 1, B, D] against [N, B, D]. Normal.log_prob is the same formula, but it broadcasts log(std) and the
        # constant over all N samples before the sum over dimensions; summed per state first, the M-step's decoupled
        # log-probs at [3, 20, 320, 12] take half the element-wise work.
        mean, std = params["mean"].unsqueeze(1), params["std"].unsqueeze(1)
        squared_distance = ((actions - mean) / std).square().sum(-1)
        return -0.5 * squared_distance - std.log().sum(-1) - self.action_dim * _HALF_LOG_TWO_PI

    def sample(self, params: DistributionParams, n_samples: int) -> th.Tensor:
        with th.no_grad():
            return self._normal(params).sample((n_samples,)).transpose(0, 1)

    def point_action(self, params: DistributionParams) -> th.Tensor:
        # The clipped mean, also for a wide Gaussian whose clipping atoms outweigh any interior ball: those atoms are
        # exploration, not the controller the mean encodes.
        return params["mean"].clamp(-1.0, 1.0)

    def kl_divergence(self, params_p: DistributionParams, params_q: DistributionParams) -> th.Tensor:
        # torch.distributions.kl_divergence's formula, written out: torch.compile cannot trace its registry lookup
        # (a builtin min over a generator, torch 2.13), which split the compiled step into a dozen graphs.
        variance_ratio = (params_p["std"] / params_q["std"]).square()
        scaled_distance = ((params_p["mean"] - params_q["mean"]) / params_q["std"]).square()
        return 0.5 * (variance_ratio + scaled_distance - 1.0 - variance_ratio.log())
