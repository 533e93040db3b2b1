"""Shared maths of the discrete families: sampling and scoring through eq. (9), and the categorical KL."""

from abc import abstractmethod
from typing import ClassVar

import torch as th

from sb3_hmp.common.components.base import ComponentFamily, DistributionParams
from sb3_hmp.common.mixture import categorical_kl_divergence
from sb3_hmp.common.pseudo_density import bin_centres, lookup, sample_in_balls, summed_log_pseudo_density


def normalize_bin_logits(logits: th.Tensor) -> th.Tensor:
    """
    :param logits: Unnormalized log-probabilities of the bins, shape [..., K].
    :return: ``logits.log_softmax(-1)``, through ``logsumexp``: torch's log_softmax over a last dimension of 2-9 bins
        took 2-5x longer here (at [320, 12, 5], one CPU thread).
    """
    return logits - logits.logsumexp(-1, keepdim=True)


class DiscreteFamily(ComponentFamily):
    """
    Independent categorical distributions per action dimension over ``n_bins`` centres evenly spaced on [-1, 1].
    Continuous actions are scored with the pseudo-density of eq. (9) of radius ``ball_radius``, and samples are drawn
    from that same density (a bin, then a uniform point of its ball inside the box), so that the mixture samples
    from the density it scores (``sb3_hmp.common.pseudo_density``).

    :param action_dim: Number of action dimensions D.
    :param n_bins: Number of bins K (>= 2; 2 is bang-bang).
    :param ball_radius: Radius delta of the balls of eq. (9).
    """

    is_discrete: ClassVar[bool] = True

    def __init__(self, action_dim: int, n_bins: int, ball_radius: float) -> None:
        super().__init__(action_dim)
        self.n_bins = n_bins
        self.ball_radius = ball_radius
        self._centres_cpu = bin_centres(n_bins)

    def centres(self, like: th.Tensor) -> th.Tensor:
        """:return: The bin centres on the device and dtype of ``like``."""
        return self._centres_cpu.to(device=like.device, dtype=like.dtype)

    @abstractmethod
    def bin_log_probs(self, params: DistributionParams) -> th.Tensor:
        """:return: Normalized log-probabilities of the bins, shape [G, B, D, K]."""

    def log_prob(self, params: DistributionParams, actions: th.Tensor) -> th.Tensor:
        bin_log_probs = self.bin_log_probs(params).unsqueeze(1)  # [G, 1, B, D, K]
        return summed_log_pseudo_density(bin_log_probs, actions, self.centres(bin_log_probs), self.ball_radius)

    def sample(self, params: DistributionParams, n_samples: int) -> th.Tensor:
        with th.no_grad():
            bin_log_probs = self.bin_log_probs(params)
            # Inverse CDF: the bin is the number of cumulative probabilities below a uniform draw. torch's Categorical
            # samples one row at a time (multinomial), 10x slower at a step's [320 x 12, 5] rows. The last bin takes
            # whatever float rounding leaves above the cumulative sum.
            cumulative = bin_log_probs.exp().cumsum(-1)[..., :-1]  # [G, B, D, K - 1]
            uniforms = th.rand((n_samples, *cumulative.shape[:-1], 1), dtype=cumulative.dtype, device=cumulative.device)
            indices = (uniforms > cumulative).sum(-1)  # [N, G, B, D]
            return sample_in_balls(lookup(self.centres(bin_log_probs), indices), self.ball_radius).transpose(0, 1)

    def point_action(self, params: DistributionParams) -> th.Tensor:
        bin_log_probs = self.bin_log_probs(params)
        return lookup(self.centres(bin_log_probs), bin_log_probs.argmax(-1))

    def kl_divergence(self, params_p: DistributionParams, params_q: DistributionParams) -> th.Tensor:
        return categorical_kl_divergence(self.bin_log_probs(params_p), self.bin_log_probs(params_q))
