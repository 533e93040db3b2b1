"""Eq. (1) of the HMP paper: pi(a|s) = sum_i pi^H(i|s) pi^L(a|s, i), in log space."""

import torch as th


def mixture_log_prob(selector_log_probs: th.Tensor, component_log_probs: th.Tensor) -> th.Tensor:
    """
    log pi(a|s) = logsumexp_i [log pi^H(i|s) + log pi^L_i(a|s)].

    :param selector_log_probs: log pi^H(i|s), shape [B, M].
    :param component_log_probs: log pi^L_i(a|s) for N actions per state, shape [M, N, B].
    :return: Mixture log-densities, shape [N, B].
    """
    return th.logsumexp(selector_log_probs.transpose(0, 1).unsqueeze(1) + component_log_probs, dim=0)


def categorical_kl_divergence(log_p: th.Tensor, log_q: th.Tensor) -> th.Tensor:
    """
    :param log_p: Normalized log-probabilities, shape [..., M].
    :param log_q: Normalized log-probabilities, shape [..., M].
    :return: KL(p || q), shape [...].
    """
    # By hand rather than torch's kl_divergence(Categorical, Categorical), which measured 2.5-4x slower forward and
    # backward on CPU for bins of shape [1, 320, 12, 2..21] and 15-25x for a [320, 3] selector: it builds both
    # distributions and masks zero probabilities, which the finite log-softmax outputs passed here never have.
    return (log_p.exp() * (log_p - log_q)).sum(-1)
