"""Retrace(lambda) targets Q^ret of eq. (10) (Munos et al., 2016), for the critic of HMP."""

import torch as th


def retrace_targets(
    rewards: th.Tensor,
    discounts: th.Tensor,
    terminations: th.Tensor,
    continues: th.Tensor,
    next_state_values: th.Tensor,
    next_target_q_values: th.Tensor,
    next_log_ratios: th.Tensor,
    retrace_lambda: float,
) -> th.Tensor:
    """
    Backward recursion over a window of T transitions:

    G_t = r_t + gamma_t (1 - term_t) [V(s'_t) + continue_t c_{t+1} (G_{t+1} - Q'(s_{t+1}, a_{t+1}))],

    with c_{t+1} = lambda * min(1, pi'(a_{t+1}|s_{t+1}) / mu(a_{t+1}|s_{t+1})), Q' and pi' the target critic and policy,
    V(s) = E_pi' Q'(s, .), and G_{T-1} = r + gamma (1 - term) V(s'). V is read at the stored next state s'_t, so a
    TimeLimit truncation bootstraps from the true final state.

    :param rewards: r_t (already squashed over n env steps), shape [B, T].
    :param discounts: gamma_t = gamma^n of each transition, shape [B, T].
    :param terminations: 1 where s'_t is terminal (not a truncation), shape [B, T].
    :param continues: 1 where transition t+1 follows t in the same episode and window and its trace is not cut, shape
        [B, T] (last column 0). A 0 cuts the trace: c_{t+1} = 0.
    :param next_state_values: V(s'_t), shape [B, T].
    :param next_target_q_values: Q'(s_{t+1}, a_{t+1}) at column t, shape [B, T] (ignored where ``continues`` is 0).
    :param next_log_ratios: log pi'(a_{t+1}|s_{t+1}) - log mu(a_{t+1}|s_{t+1}) at column t, shape [B, T] (ignored,
        and may be -inf or NaN, where ``continues`` is 0).
    :param retrace_lambda: lambda in [0, 1].
    :return: Targets G_t, shape [B, T], without gradient.
    """
    with th.no_grad():
        followed = continues > 0
        # Where a window is cut (continues 0), the next column's ratio and Q' may be anything (-inf for a missing
        # behaviour density, garbage from another episode): they are selected away before any arithmetic, so that no
        # inf - inf or 0 * inf reaches a compiled kernel, whose handling of them differs from eager's.
        log_ratios = th.where(followed, next_log_ratios, th.zeros_like(next_log_ratios)).clamp(max=0.0)
        traces = th.where(followed, retrace_lambda * log_ratios.exp(), th.zeros_like(log_ratios))
        next_q = th.where(followed, next_target_q_values, th.zeros_like(next_target_q_values))
        bootstrap = discounts * (1.0 - terminations)
        # G_t = offset_t + slope_t G_{t+1}, everything but G_{t+1} formed for the whole window at once, so that the
        # recursion costs one fused multiply-add per step.
        slopes = bootstrap * traces
        offsets = rewards + bootstrap * next_state_values - slopes * next_q
        columns = [offsets[:, -1]]
        for t in reversed(range(rewards.shape[1] - 1)):
            columns.append(th.addcmul(offsets[:, t], slopes[:, t], columns[-1]))
        return th.stack(columns[::-1], dim=1)
