"""Diagonal Gaussian controllers with decoupled mean and standard deviation."""

import math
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

    def mode(self, params: DistributionParams, edge_width: float = DEFAULT_BALL_RADIUS) -> th.Tensor:
        """
        Clipping turns a Gaussian into two atoms, P(a <= -1) at -1 and P(a >= 1) at +1, plus a continuous part on
        (-1, 1). An atom is one action; the continuous part is weighed at the pseudo-densities' resolution, by its
        heaviest ball of radius ``edge_width`` inside the box. The mass of a ball of fixed width is unimodal in its
        centre and peaks at the mean (the Gaussian is log-concave and symmetric), so the heaviest one inside the box
        is centred at clamp(mean, -1 + edge_width, 1 - edge_width); it contains the clamped mean, which is the mode
        when it outweighs both atoms.
        """
        mean, std = params["mean"], params["std"]
        radius = min(edge_width, 1.0)
        centre = mean.clamp(-1.0 + radius, 1.0 - radius)
        # Each tail from its own side of ndtr, so that a small atom keeps its precision.
        lower_atom = th.special.ndtr((-1.0 - mean) / std)
        upper_atom = th.special.ndtr((mean - 1.0) / std)
        # The mean lies inside the ball whenever it lies inside the box, so the difference does not cancel there.
        ball_mass = th.special.ndtr((centre + radius - mean) / std) - th.special.ndtr((centre - radius - mean) / std)
        return edge_or_interior_mode(lower_atom, upper_atom, ball_mass, mean)

    def kl_divergence(self, params_p: DistributionParams, params_q: DistributionParams) -> th.Tensor:
        return kl_divergence(self._normal(params_p), self._normal(params_q))
