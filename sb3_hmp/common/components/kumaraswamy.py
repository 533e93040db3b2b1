"""
Kumaraswamy controllers on [-1, 1] with decoupled concentrations a and b.

Written by hand because ``torch.distributions.Kumaraswamy`` (torch 2.15) swaps a and b in ``.mode`` (NaN for valid
parameters) and returns -inf or NaN log-probs at the edges of the support; it also has no KL between two Kumaraswamys.
"""

import math
from typing import ClassVar

import numpy as np
import torch as th
from torch.nn import functional as F

from sb3_hmp.common.components.base import ComponentFamily, DistributionParams
from sb3_hmp.common.pseudo_density import LOG_DENSITY_FLOOR
from sb3_hmp.common.utils import inverse_softplus

MIN_CONCENTRATION = 0.2
# Below this log x^a, log(1 - (1 - x^a)^b) is log b + log x^a to float precision (the next terms are of relative order
# x^a and b x^a), while the exact formula fails once x^a underflows.
_LOG_POWER_ASYMPTOTIC = -30.0
# Tanh-sinh quadrature of the KL: step and half-width in t. The rule converges double-exponentially even with the
# logarithmic end singularities of the integrand; 57 nodes keep the error below 1e-4 relative over a, b in [0.2, 5].
QUADRATURE_STEP = 1.0 / 8.0
QUADRATURE_HALF_WIDTH = 3.5
# The shared-b KL integrates a difference of log-tails that vanishes at a_q = a_p: 34 nodes keep it within 1e-6
# relative of a 1/32-step rule over a_p, b in [0.2, 5] and a_q / a_p in [0.04, 25] (57 nodes: 1e-8).
SHARED_B_QUADRATURE_STEP = 1.0 / 5.0
SHARED_B_QUADRATURE_HALF_WIDTH = 3.3
_LOG_HALF = -math.log(2.0)
_EULER_GAMMA = 0.5772156649015329


def expm1(z: th.Tensor) -> th.Tensor:
    """
    exp(z) - 1 for z <= 0, to full relative precision also in compiled code: inductor's CPU kernels (torch 2.13) form
    ``th.expm1`` as exp(z) - 1, which returns 0 in float32 for |z| < 6e-8 and so puts -inf and NaN into the
    Kumaraswamy's log-densities. There 2 tanh(z/2) / (1 - tanh(z/2)) is used instead: the same value, with no
    cancellation, since tanh keeps its relative precision near 0 and 1 - tanh(z/2) lies in [1, 2] for z <= 0.
    """
    if th.compiler.is_compiling():
        half_tanh = th.tanh(0.5 * z)
        return 2.0 * half_tanh / (1.0 - half_tanh)
    return th.expm1(z)


def log1mexp(z: th.Tensor) -> th.Tensor:
    """:return: log(1 - exp(z)) for z < 0, accurate at both ends (Maechler's two branches)."""
    # Each branch sees only inputs of its own side, so the branch th.where drops cannot put an inf into the gradient.
    far, near = z.clamp(max=_LOG_HALF), z.clamp(min=_LOG_HALF)
    return th.where(z < _LOG_HALF, th.log1p(-th.exp(far)), th.log(-expm1(near)))


def kumaraswamy_log_prob_from_logs(log_x: th.Tensor, a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """
    log f(x) = log a + log b + (a - 1) log x + (b - 1) log(1 - x^a), from log x, so that no point near an edge loses
    precision to ``1 - x``.

    :param log_x: log x for points x in (0, 1).
    :param a: First concentration (> 0), broadcastable with ``log_x``.
    :param b: Second concentration (> 0), broadcastable with ``log_x``.
    :return: Element-wise log-density.
    """
    return a.log() + b.log() + (a - 1.0) * log_x + (b - 1.0) * log1mexp(a * log_x)


def kumaraswamy_log_quantile(u: th.Tensor, a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """
    log F^-1(u) = log(1 - (1 - u)^(1/b)) / a, through log(1 - x^a) = log(1 - u) / b, so that x keeps its relative
    precision near 0 and 1 - x near 1 (``-expm1`` of the result).

    :param u: Probabilities in [0, 1]; u = 0 gives log x = -inf (x = 0), u = 1 gives 0 (x = 1).
    :param a: First concentration (> 0), broadcastable with ``u``.
    :param b: Second concentration (> 0), broadcastable with ``u``.
    :return: log x, in [-inf, 0].
    """
    return log1mexp(th.log1p(-u) / b) / a


def action_from_log_x(log_x: th.Tensor) -> th.Tensor:
    """
    :param log_x: log x for points x in [0, 1].
    :return: y = 2x - 1 in [-1, 1], with one rounding from the side that holds the precision (2x - 1 below 1/2,
        1 - 2(1 - x) above), so that the edge cells are those ``log_prob`` scores.
    """
    return th.where(log_x < _LOG_HALF, 2.0 * log_x.exp() - 1.0, 1.0 + 2.0 * expm1(log_x))


def _log_lower_tail(log_x: float, a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """:return: log F(x) = log(1 - (1 - x^a)^b) for a fixed x, finite with a finite gradient for all a, b > 0."""
    log_power = a * log_x
    # Each branch sees only inputs of its own side (as in log1mexp), so that the discarded one stays finite.
    exact = log1mexp(b * log1mexp(log_power.clamp(min=_LOG_POWER_ASYMPTOTIC)))
    asymptotic = b.log() + log_power.clamp(max=_LOG_POWER_ASYMPTOTIC)
    return th.where(log_power > _LOG_POWER_ASYMPTOTIC, exact, asymptotic)


def _log_upper_tail(log1p_minus_x: float, a: th.Tensor, b: th.Tensor) -> th.Tensor:
    """:return: log(1 - F(1 - x)) = b log(1 - (1 - x)^a) for a fixed x, from log(1 - x)."""
    return b * log1mexp(a * log1p_minus_x)


def _tanh_sinh_unit_interval(step: float, half_width: float) -> tuple[th.Tensor, th.Tensor]:
    """
    :return: log(1 - u) at the nodes u of the tanh-sinh rule on (0, 1), and the weights, in float64.
    """
    t = np.arange(-half_width, half_width + step / 2, step)
    s = np.pi / 2 * np.sinh(t)
    # u = 1 / (1 + exp(-2s)); both logs are formed without computing 1 - u.
    log_u, log_one_minus_u = -np.logaddexp(0.0, -2.0 * s), -np.logaddexp(0.0, 2.0 * s)
    weights = step * (np.pi / 2) * np.cosh(t) * 2.0 * np.exp(log_u + log_one_minus_u)
    return th.from_numpy(log_one_minus_u), th.from_numpy(weights)


# Module constants rather than a cached function, which torch.compile cannot trace through.
_GENERAL_NODES = _tanh_sinh_unit_interval(QUADRATURE_STEP, QUADRATURE_HALF_WIDTH)
_SHARED_B_NODES = _tanh_sinh_unit_interval(SHARED_B_QUADRATURE_STEP, SHARED_B_QUADRATURE_HALF_WIDTH)


def kumaraswamy_kl_divergence(a_p: th.Tensor, b_p: th.Tensor, a_q: th.Tensor, b_q: th.Tensor) -> th.Tensor:
    """
    KL(Kuma(a_p, b_p) || Kuma(a_q, b_q)), which has no closed form, as an integral over the quantiles u of p:
    KL = int_0^1 [log p(x(u)) - log q(x(u))] du, with x(u) = F_p^-1(u). Along u, log(1 - x^a_p) = log(1 - u) / b_p
    exactly and log x follows from it, so the integrand is evaluated in log space, in float64, with no clamping; its
    end singularities are logarithmic, which tanh-sinh quadrature integrates to near machine precision.

    :return: Element-wise KL, broadcast shape of the parameters, in their dtype.
    """
    log_one_minus_u, weights = (nodes.to(a_p.device) for nodes in _GENERAL_NODES)
    a_p64, b_p64, a_q64, b_q64 = (t.to(th.float64).unsqueeze(-1) for t in (a_p, b_p, a_q, b_q))
    log_one_minus_x_pow_a = log_one_minus_u / b_p64
    log_x = log1mexp(log_one_minus_x_pow_a) / a_p64
    log_p = a_p64.log() + b_p64.log() + (a_p64 - 1.0) * log_x + (b_p64 - 1.0) * log_one_minus_x_pow_a
    log_q = kumaraswamy_log_prob_from_logs(log_x, a_q64, b_q64)
    return ((log_p - log_q) * weights).sum(-1).to(a_p.dtype)


def kumaraswamy_kl_divergence_with_shared_a(a: th.Tensor, b_p: th.Tensor, b_q: th.Tensor) -> th.Tensor:
    """
    KL(Kuma(a, b_p) || Kuma(a, b_q)) in closed form: x^a maps both to Beta(1, b), so the KL is that of Beta(1, b_p) and
    Beta(1, b_q), log(b_p / b_q) + b_q / b_p - 1 (with E_p[log(1 - x^a)] = -1 / b_p). The decoupled M-step's b variant
    (a at its target value) needs no quadrature.

    :return: Element-wise KL, broadcast shape of the parameters.
    """
    ratio = b_q / b_p
    return ratio - 1.0 - ratio.log()


def kumaraswamy_kl_divergence_with_shared_b(a_p: th.Tensor, a_q: th.Tensor, b: th.Tensor) -> th.Tensor:
    """
    KL(Kuma(a_p, b) || Kuma(a_q, b)), the decoupled M-step's a variant (b at its target value):
    log(a_p / a_q) + (a_p - a_q) E_p[log x] + (b - 1) E_p[log(1 - x^a_p) - log(1 - x^a_q)], with E_p[log x] =
    -(digamma(b + 1) + gamma_Euler) / a_p in closed form. Only the last expectation is a quadrature, over the same
    quantiles as ``kumaraswamy_kl_divergence``; its integrand vanishes when a_q = a_p, so a small KL keeps its
    relative precision, and the nodes depend on the target's a_p and b alone, so only one term per node carries a
    gradient (a_q).

    :return: Element-wise KL, broadcast shape of the parameters, in their dtype.
    """
    log_one_minus_u, weights = (nodes.to(a_p.device) for nodes in _SHARED_B_NODES)
    a_p64, a_q64, b64 = (t.to(th.float64) for t in (a_p, a_q, b))
    with th.no_grad():
        # Along u, log(1 - x^a_p) = log(1 - u) / b exactly, and a_p log x = log(1 - (1 - u)^(1/b)).
        log_one_minus_x_pow_a_p = log_one_minus_u / b64.detach().unsqueeze(-1)
        a_p_log_x = log1mexp(log_one_minus_x_pow_a_p)
    ratio = (a_q64 / a_p64).unsqueeze(-1)
    # One branch of log1mexp where the gradient flows: in float64 its absolute error at x^a_q << 1 is far below the
    # quadrature's, and it halves the work of the step's costliest Kumaraswamy term.
    log_ratio_of_tails = ((log_one_minus_x_pow_a_p - th.log(-expm1(ratio * a_p_log_x))) * weights).sum(-1)
    mean_log_x = -(th.special.digamma(b64 + 1.0) + _EULER_GAMMA) / a_p64
    kl = (a_p64 / a_q64).log() + (a_p64 - a_q64) * mean_log_x + (b64 - 1.0) * log_ratio_of_tails
    return kl.to(a_p.dtype)


class KumaraswamyFamily(ComponentFamily):
    """
    Kumaraswamy(a, b) per dimension on [0, 1], mapped affinely to [-1, 1] (y = 2x - 1, log p_Y = log p_X - log 2).
    a, b = softplus(raw) + MIN_CONCENTRATION, both initialized at ``init_concentration`` (1.0 is uniform). Outside
    [-1, 1] a dimension scores ``LOG_DENSITY_FLOOR`` (the mixture's common measure, see ``sb3_hmp.common.pseudo_density``).

    Why exact edges are scored apart: a sample is the float nearest to 2x - 1, and at small a (b) a few percent of the
    mass rounds onto exactly -1 (+1) in float32 (2.7% at a = 0.2, b = 1), where the density is infinite or zero and its
    score is not the score of the samples that round there. Inside the box the density at a float stands for the mass
    of its rounding cell, as for any continuous family; an exact edge is scored by the mean density over its own cell,
    P(cell) / |cell|, whose score (the gradient of log P(cell)) is the mean score of the samples in that cell, so the
    expected score stays zero (``scripts/score_drift.py --grid``). This depends on the action alone, so actions
    replayed from a buffer score as they were sampled, and no concentration has to be ruled out. Cells of -1 and +1:
    x and 1 - x in [0, eps / 8], ``eps`` of the actions' dtype (the dtype that sampled them): floats just inside +-1
    are eps / 2 apart, and ``sample`` rounds once, 2x - 1 from x below 1/2 and 1 - 2(1 - x) from 1 - x above. What
    remains is the density's error within the cells next to an edge: over a, b in [0.2, 5] at most 6e-3 on the mean
    score of a, at a = 0.2, b = 5 in float32 (summed exactly over the cells), 6e-4 of its per-sample standard deviation.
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
        # Everything that depends on the action alone is formed once per sample ([N, B, D]), not per component.
        interior = actions.abs() < 1.0
        # Edges and points outside the box are scored apart: a harmless interior point keeps inf out of the gradient.
        safe = th.where(interior, actions, th.zeros_like(actions))
        # log x from whichever of 1 + y and 1 - y is exact in floating point.
        log_x = th.where(safe < 0.0, ((1.0 + safe) / 2.0).log(), th.log1p(-(1.0 - safe) / 2.0))
        inside = interior.to(actions.dtype)
        a, b = params["a"], params["b"]  # [G, B, D]
        cell = th.finfo(actions.dtype).eps / 8.0  # the width in x of each edge's rounding cell (class docstring)
        log_mean_density = _LOG_HALF - math.log(cell)
        lower_edge = _log_lower_tail(math.log(cell), a, b) + log_mean_density
        upper_edge = _log_upper_tail(math.log1p(-cell), a, b) + log_mean_density
        # The terms that are linear in a function of the action, summed over dimensions as one batched matmul: the
        # constant log a + log b - log 2 and (a - 1) log x inside the box, and each edge's score on its own action.
        features = th.stack(
            [inside, inside * log_x, (actions == -1.0).to(actions.dtype), (actions == 1.0).to(actions.dtype)], -1
        )
        coefficients = th.stack([a.log() + b.log() + _LOG_HALF, a - 1.0, lower_edge, upper_edge], -1)
        linear_terms = th.einsum("nbdk,gbdk->gnb", features, coefficients)
        # (b - 1) log(1 - x^a), the one term that needs every component at every sample. One branch of log1mexp: its
        # error at x^a << 1 is absolute, below the float resolution of a log-density summed with the terms above.
        log_one_minus_power = th.log(-expm1(a.unsqueeze(1) * log_x))
        tail_terms = ((b - 1.0).unsqueeze(1) * log_one_minus_power * inside).sum(-1)
        outside_box = (~(interior | (actions.abs() == 1.0))).sum(-1).to(actions.dtype) * LOG_DENSITY_FLOOR
        return linear_terms + tail_terms + outside_box

    def sample(self, params: DistributionParams, n_samples: int) -> th.Tensor:
        with th.no_grad():
            a, b = params["a"].unsqueeze(1), params["b"].unsqueeze(1)
            u = th.rand((a.shape[0], n_samples, *a.shape[2:]), dtype=a.dtype, device=a.device)
            return action_from_log_x(kumaraswamy_log_quantile(u, a, b))

    def point_action(self, params: DistributionParams) -> th.Tensor:
        # The median, continuous in (a, b): the density's argmax jumps from one edge to the other across a = b = 1,
        # which is where a fresh head starts.
        return action_from_log_x(kumaraswamy_log_quantile(th.full_like(params["a"], 0.5), params["a"], params["b"]))

    def kl_divergence(self, params_p: DistributionParams, params_q: DistributionParams) -> th.Tensor:
        # KL is invariant under the affine map to [-1, 1].
        return kumaraswamy_kl_divergence(params_p["a"], params_p["b"], params_q["a"], params_q["b"])

    def decoupled_kl_divergence(self, target: DistributionParams, online: DistributionParams, name: str) -> th.Tensor:
        if name == "a":
            return kumaraswamy_kl_divergence_with_shared_b(target["a"], online["a"], target["b"])
        return kumaraswamy_kl_divergence_with_shared_a(target["a"], target["b"], online["b"])
