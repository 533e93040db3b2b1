"""
The MPO losses of HMP as pure functions, one per equation of the paper (Seyde et al., CoRL 2021, section 4.1).

Shapes: N action samples per state, B states, M components, P decoupled parameter groups. ``mask`` [B] marks the
states that take part (1) or are padding (0).
"""

import math

import torch as th
from torch.nn import functional as F

from sb3_hmp.common.utils import LOG_OF_EMPTY_SUM, inverse_softplus

# Acme keeps every dual variable as softplus(log_dual) + 1e-8, with log_dual clipped at -18, so no dual can collapse to 0.
MIN_LOG_DUAL = -18.0
DUAL_OFFSET = 1e-8


def dual_value(log_dual: th.Tensor) -> th.Tensor:
    """:return: The positive dual variable (temperature or Lagrange multiplier) of a log-parameterized one."""
    return F.softplus(log_dual) + DUAL_OFFSET


def inverse_dual_value(value: float) -> float:
    """:return: The log-parameter whose ``dual_value`` is ``value``."""
    return inverse_softplus(value - DUAL_OFFSET)


def masked_mean(values: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """
    :param values: Shape [..., B].
    :param mask: Shape [B].
    :return: Mean over the B axis of the states in the mask, shape [...].
    """
    return (values * mask).sum(-1) / mask.sum().clamp(min=1.0)


def nonparametric_policy_weights(q_values: th.Tensor, temperature: th.Tensor) -> th.Tensor:
    """
    Eq. (4): q(a|s) proportional to pi_k(a|s) exp(Q(s, a) / eta). With the N actions sampled from pi_k, each sample's weight
    is softmax_N(Q / eta).

    :param q_values: Q(s, a_j) of N sampled actions, shape [N, B].
    :param temperature: eta, a positive scalar tensor.
    :return: Weights that sum to 1 over N for every state, shape [N, B], without gradient.
    """
    return th.softmax(q_values.detach() / temperature.detach(), dim=0)


def temperature_dual_loss(q_values: th.Tensor, temperature: th.Tensor, epsilon: float, mask: th.Tensor) -> th.Tensor:
    """
    Eq. (5): g(eta) = eta * epsilon + eta * E_s[log (1/N) sum_j exp(Q(s, a_j) / eta)], the dual of the E-step (eqs. 2-3),
    whose minimum gives the temperature of eq. (4). Only eta receives gradient.

    :param q_values: Q(s, a_j) of N actions sampled from pi_k, shape [N, B].
    :param temperature: eta, a positive scalar tensor with gradient.
    :param epsilon: KL bound epsilon of eq. (3).
    :param mask: States that take part, shape [B].
    :return: g(eta), a scalar.
    """
    n_samples = q_values.shape[0]
    log_mean_exp = th.logsumexp(q_values.detach() / temperature, dim=0) - math.log(n_samples)
    return temperature * (epsilon + masked_mean(log_mean_exp, mask))


def action_penalty_cost(actions: th.Tensor) -> th.Tensor:
    """
    MO-MPO action penalty: minus the distance of each action to the box [-1, 1]^D (0 inside the box).

    :param actions: Shape [N, B, D].
    :return: Shape [N, B].
    """
    return -th.linalg.vector_norm(actions - actions.clamp(-1.0, 1.0), dim=-1)


def weighted_log_likelihood_loss(weights: th.Tensor, log_probs: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """
    The first term of eq. (8), negated for minimization: -E_s[sum_j w_j log pi_theta(a_j|s)], the weighted maximum
    likelihood fit of the parametric policy to the non-parametric one (eqs. 6-7).

    :param weights: E-step weights, shape [N, B].
    :param log_probs: log pi_theta(a_j|s), shape [..., N, B] (one slice per decoupled parameter group).
    :param mask: States that take part, shape [B].
    :return: Shape [...].
    """
    return -masked_mean((weights * log_probs).sum(-2), mask)


def posterior_responsibilities(selector_log_probs: th.Tensor, component_log_probs: th.Tensor) -> th.Tensor:
    """
    r_i(a_j|s) = pi^H(i|s) pi^L_i(a_j|s) / pi(a_j|s), the posterior probability that component i drew a_j.

    :param selector_log_probs: log pi^H(i|s), shape [B, M].
    :param component_log_probs: log pi^L_i(a_j|s), shape [M, N, B].
    :return: Shape [M, N, B], summing to 1 over M, without gradient.
    """
    with th.no_grad():
        return (selector_log_probs.T.unsqueeze(1) + component_log_probs).softmax(0)


def component_weight_shares(weights: th.Tensor, responsibilities: th.Tensor) -> th.Tensor:
    """
    How eq. (8)'s weighted mixture likelihood splits the E-step's weight among the components at each state:
    sum_j w_j r_i(a_j|s) / sum_j w_j. The gradient of log pi(a_j|s) reaches component i scaled by r_i(a_j|s), so a
    share is the weight that component i is fitted to, and the selector's fit moves pi^H(i|s) towards it.

    :param weights: E-step weights, shape [N, B] (they need not sum to 1: the action penalty's add another 1).
    :param responsibilities: ``posterior_responsibilities``, shape [M, N, B].
    :return: Shares that sum to 1 over M at every state, shape [M, B], without gradient.
    """
    with th.no_grad():
        return (weights * responsibilities).sum(1) / weights.sum(0)


def decoupled_mixture_log_probs(
    selector_log_probs: th.Tensor,
    component_log_probs: th.Tensor,
    decoupled_component_log_probs: th.Tensor,
    component_index: th.Tensor,
) -> th.Tensor:
    """
    Mixture log-densities in which exactly one parameter group is online (eq. 8's decoupling): for group p of
    component c_p, component c_p uses ``decoupled_component_log_probs[p]`` and every other component and the selector
    use their target values.

    :param selector_log_probs: Target log pi^H(i|s), shape [B, M].
    :param component_log_probs: Target log pi^L_i(a_j|s), shape [M, N, B].
    :param decoupled_component_log_probs: Shape [P, N, B].
    :param component_index: c_p, shape [P].
    :return: Shape [P, N, B].
    """
    log_weights = selector_log_probs.detach().transpose(0, 1).unsqueeze(1)  # [M, 1, B]
    weighted = log_weights + component_log_probs.detach()  # [M, N, B], all at target values
    rest = _log_sum_of_others(weighted)
    own = log_weights[component_index] + decoupled_component_log_probs  # [P, N, B]
    return th.logaddexp(rest[component_index], own)


def _log_sum_of_others(log_terms: th.Tensor) -> th.Tensor:
    """
    log sum_{j != i} exp(log_terms[j]) for every i, from running log-sums before and after i: 3M element-wise ops on
    [N, B] slices, where the masked M x M log-sum-exp would cost M times more (and torch's logcumsumexp over a leading
    axis is slow on CPU). Runs without gradient: it only ever sees target values.

    :param log_terms: Shape [M, ...].
    :return: Shape [M, ...]; ``LOG_OF_EMPTY_SUM`` when M == 1.
    """
    with th.no_grad():
        n_terms = log_terms.shape[0]
        empty = th.full_like(log_terms[0], LOG_OF_EMPTY_SUM)
        before = [empty]
        for i in range(1, n_terms):
            before.append(th.logaddexp(before[-1], log_terms[i - 1]))
        after = [empty]
        for i in range(n_terms - 2, -1, -1):
            after.append(th.logaddexp(after[-1], log_terms[i + 1]))
        return th.logaddexp(th.stack(before), th.stack(after[::-1]))


def kl_trust_region_losses(mean_kl: th.Tensor, multipliers: th.Tensor, epsilons: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """
    The second term of eq. (8) and the multiplier update of Algorithm 1, one constraint per distribution parameter p:
    the policy pays lambda_p * KL_p (lambda_p fixed), and each lambda_p minimizes lambda_p * (epsilon_p - KL_p) (KL_p
    fixed), so lambda_p grows while KL_p exceeds epsilon_p and shrinks otherwise.

    :param mean_kl: E_s[KL(pi_k || pi_theta)] per constraint, shape [P], with gradient to the policy.
    :param multipliers: lambda_p, shape [P], with gradient to the duals.
    :param epsilons: epsilon_p, shape [P].
    :return: (policy loss, multiplier loss), two scalars.
    """
    policy_loss = (multipliers.detach() * mean_kl).sum()
    multiplier_loss = (multipliers * (epsilons - mean_kl.detach())).sum()
    return policy_loss, multiplier_loss
