"""
Kumaraswamy controllers on [-1, 1] with decoupled concentrations a and b.

Written by hand because ``torch.distributions.Kumaraswamy`` (torch 2.15) swaps a and b in ``.mode`` (NaN for valid
parameters) and returns -inf or NaN log-probs at the edges of the support; it also has no KL between two Kumaraswamys.
"""

from functools import lru_cache
from typing import ClassVar

import numpy as np
import torch as th
from torch.nn import functional as F

from sb3_hmp.common.components.base import ComponentFamily, DistributionParams
from sb3_hmp.common.utils import inverse_softplus

MIN_CONCENTRATION = 0.2
# Distance kept from the edges of (0, 1) so logs and powers stay finite in float32.
EDGE_EPSILON = 1e-6
N_QUADRATURE_NODES = 64


def kumaraswamy_log_prob(x: th.Tensor, a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """
    log f(x) = log a + log b + (a - 1) log x + (b - 1) log(1 - x^a), stable at the edges of (0, 1).

    :param x: Points in [0, 1] (clamped away from the edges by ``EDGE_EPSILON``).
    :param a: First concentration (> 0), broadcastable with ``x``.
    :param b: Second concentration (> 0), broadcastable with ``x``.
    :return: Element-wise log-density.
    """
    log_x = x.clamp(EDGE_EPSILON, 1.0 - EDGE_EPSILON).log()
    log_one_minus_x_pow_a = th.log1p(-th.exp(a * log_x).clamp(max=1.0 - EDGE_EPSILON))
    return a.log() + b.log() + (a - 1.0) * log_x + (b - 1.0) * log_one_minus_x_pow_a


def kumaraswamy_quantile(u: th.Tensor, a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """
    Inverse CDF, F^-1(u) = (1 - (1 - u)^(1/b))^(1/a), written with log1p/expm1 for stability.

    :param u: Probabilities in (0, 1).
    :return: Points in [0, 1].
    """
    u = u.clamp(EDGE_EPSILON, 1.0 - EDGE_EPSILON)
    return th.exp(th.log(-th.expm1(th.log1p(-u) / b)) / a)


def kumaraswamy_mode(a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """
    ((a - 1) / (ab - 1))^(1/a) when a, b > 1; the edge where the density is unbounded or largest when one of them is
    <= 1; the median when both are <= 1 (uniform or U-shaped, with no single interior mode).
    """
    interior = ((a - 1.0).clamp(min=0.0) / (a * b - 1.0).clamp(min=EDGE_EPSILON)).pow(1.0 / a)
    median = (1.0 - 2.0 ** (-1.0 / b)).pow(1.0 / a)
    mode = th.where((a > 1.0) & (b > 1.0), interior, median)
    mode = th.where((a <= 1.0) & (b > 1.0), th.zeros_like(mode), mode)
    return th.where((a > 1.0) & (b <= 1.0), th.ones_like(mode), mode)


@lru_cache(maxsize=8)
def _gauss_legendre_unit_interval(n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    nodes, weights = np.polynomial.legendre.leggauss(n_nodes)
    return (nodes + 1.0) / 2.0, weights / 2.0


def kumaraswamy_kl_divergence(
    a_p: th.Tensor, b_p: th.Tensor, a_q: th.Tensor, b_q: th.Tensor, n_nodes: int = N_QUADRATURE_NODES
) -> th.Tensor:
    """
    KL(Kuma(a_p, b_p) || Kuma(a_q, b_q)), which has no closed form, by Gauss-Legendre quadrature in the quantile space
    of p: KL = int_0^1 [log p(F_p^-1(u)) - log q(F_p^-1(u))] du. The integrand there has at most logarithmic
    singularities at the ends, where quadrature in x would face the x^(a-1) singularity of the density.

    :return: Element-wise KL, broadcast shape of the parameters.
    """
    nodes_np, weights_np = _gauss_legendre_unit_interval(n_nodes)
    nodes = th.as_tensor(nodes_np, dtype=a_p.dtype, device=a_p.device)
    weights = th.as_tensor(weights_np, dtype=a_p.dtype, device=a_p.device)
    a_p, b_p, a_q, b_q = (t.unsqueeze(-1) for t in (a_p, b_p, a_q, b_q))
    x = kumaraswamy_quantile(nodes, a_p, b_p)
    log_ratio = kumaraswamy_log_prob(x, a_p, b_p) - kumaraswamy_log_prob(x, a_q, b_q)
    return (log_ratio * weights).sum(-1)


class KumaraswamyFamily(ComponentFamily):
    """
    Kumaraswamy(a, b) per dimension on [0, 1], mapped affinely to [-1, 1] (y = 2x - 1, log p_Y = log p_X - log 2).
    a, b = softplus(raw) + MIN_CONCENTRATION, both initialized at ``init_concentration`` (1.0 is uniform).
    """

    parameter_names: ClassVar[tuple[str, ...]] = ("a", "b")

    @property
    def raw_output_dim(self) -> int:
        return 2 * self.action_dim

    def distribution_params(self, raw: th.Tensor) -> DistributionParams:
        raw_a, raw_b = raw.split(self.action_dim, dim=-1)
        return {"a": F.softplus(raw_a) + MIN_CONCENTRATION, "b": F.softplus(raw_b) + MIN_CONCENTRATION}

    def initial_raw_bias(self, spec: dict) -> th.Tensor:
        return th.full((self.raw_output_dim,), inverse_softplus(spec["init_concentration"] - MIN_CONCENTRATION))

    def log_prob(self, params: DistributionParams, actions: th.Tensor) -> th.Tensor:
        x = (actions.unsqueeze(0) + 1.0) / 2.0
        a, b = params["a"].unsqueeze(1), params["b"].unsqueeze(1)
        return (kumaraswamy_log_prob(x, a, b) - np.log(2.0)).sum(-1)

    def sample(self, params: DistributionParams, n_samples: int) -> th.Tensor:
        with th.no_grad():
            a, b = params["a"].unsqueeze(1), params["b"].unsqueeze(1)
            u = th.rand((a.shape[0], n_samples, *a.shape[2:]), dtype=a.dtype, device=a.device)
            return 2.0 * kumaraswamy_quantile(u, a, b) - 1.0

    def mode(self, params: DistributionParams) -> th.Tensor:
        return 2.0 * kumaraswamy_mode(params["a"], params["b"]) - 1.0

    def kl_divergence(self, params_p: DistributionParams, params_q: DistributionParams) -> th.Tensor:
        # KL is invariant under the affine map to [-1, 1].
        return kumaraswamy_kl_divergence(params_p["a"], params_p["b"], params_q["a"], params_q["b"]).mean(-1)
