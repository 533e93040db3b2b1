"""Diagonal Gaussian controllers with decoupled mean and standard deviation."""

from typing import ClassVar

import torch as th
from torch.distributions import Normal, kl_divergence

from sb3_hmp.common.components.base import (
    ComponentFamily,
    DistributionParams,
    edge_or_interior_mode,
    mean_and_std,
    mean_and_std_initial_bias,
)
from sb3_hmp.common.pseudo_density import DEFAULT_BALL_RADIUS

MIN_STD = 1e-4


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
        # [G, 1, B, D] against [N, B, D]
        mean, std = params["mean"].unsqueeze(1), params["std"].unsqueeze(1)
        return Normal(mean, std, validate_args=False).log_prob(actions.unsqueeze(0)).sum(-1)

    def sample(self, params: DistributionParams, n_samples: int) -> th.Tensor:
        with th.no_grad():
            return self._normal(params).sample((n_samples,)).transpose(0, 1)

    def mode(self, params: DistributionParams, edge_width: float = DEFAULT_BALL_RADIUS) -> th.Tensor:
        # A wide Gaussian acts mostly at the edges once clipped: its mean is then not an action it takes.
        normal = self._normal(params)
        lower_mass = normal.cdf(th.full_like(params["mean"], -1.0 + edge_width))
        upper_mass = 1.0 - normal.cdf(th.full_like(params["mean"], 1.0 - edge_width))
        return edge_or_interior_mode(lower_mass, upper_mass, params["mean"])

    def kl_divergence(self, params_p: DistributionParams, params_q: DistributionParams) -> th.Tensor:
        return kl_divergence(self._normal(params_p), self._normal(params_q))
