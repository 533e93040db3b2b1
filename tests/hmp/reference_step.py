"""
A plain HMP loss, written from the paper's equations with loops, for the equivalence tests of the fused step.

It shares with the package only what other tests check on their own: each family's ``log_prob`` and
``decoupled_kl_divergence`` (tests/common/test_components.py), the networks, and the sampler (whose random draws it
must repeat). Everything the fused step batches is done here one component, one parameter and one time step at a
time: the mixture as a sum of densities, the decoupled mixtures, Retrace as a loop per window, the E-step and duals.
"""

import math

import torch as th

from sb3_hmp import HMP
from sb3_hmp.common.buffers import RetraceSequenceSamples
from sb3_hmp.common.components.base import with_online_parameter


def _component_params(mixture, group: int, member: int) -> dict[str, th.Tensor]:
    return {key: value[member : member + 1] for key, value in mixture.group_params[group].items()}


def _component_log_probs(model: HMP, mixture, actions: th.Tensor) -> list[th.Tensor]:
    """:return: log pi_i(a|s) of every component, each [N, B]."""
    values = []
    for group, (family, size) in enumerate(zip(model.actor.families, model.actor.group_sizes, strict=True)):
        for member in range(size):
            values.append(family.log_prob(_component_params(mixture, group, member), actions)[0])
    return values


def _log_of_sum(terms: list[th.Tensor]) -> th.Tensor:
    stacked = th.stack(terms)
    peak = stacked.detach().amax(0)
    return peak + (stacked - peak).exp().sum(0).log()


def _masked_mean(values: th.Tensor, mask: th.Tensor) -> th.Tensor:
    return (values * mask).sum(-1) / mask.sum()


def _critic_mean(critic, observations: th.Tensor, actions: th.Tensor) -> th.Tensor:
    return th.stack([q.squeeze(-1) for q in critic(observations, actions)]).mean(0)


def reference_losses(model: HMP, sequences: RetraceSequenceSamples, seed: int) -> dict[str, th.Tensor]:
    """
    :param model: An HMP model with an ``MlpPolicy`` and Box observations.
    :param sequences: The windows of the step.
    :param seed: Seed set before the target policy's samples are drawn (the fused step is called after the same).
    :return: ``total_loss`` and the critic, policy, temperature and multiplier losses.
    """
    batch, length = sequences.mask.shape
    mask = sequences.mask.reshape(-1)
    observations = sequences.observations.flatten(0, 1)
    next_observations = sequences.next_observations.flatten(0, 1)
    actions = sequences.actions.flatten(0, 1)
    n_samples = model.n_action_samples

    with th.no_grad():
        # The sampler draws from the target policy at the next states; its draws depend only on the shapes.
        target_next = model.actor_target(next_observations)
        th.manual_seed(seed)
        sampled, _ = model.actor.sample(target_next, n_samples)  # [N, B*T, D]
        target_here = model.actor_target(observations)
        selector_here = target_here.selector_log_probs.T  # [M, B*T]
        behaviour_terms = _component_log_probs(model, target_here, actions.unsqueeze(0))
        target_log_probs = _log_of_sum([selector_here[i] + term[0] for i, term in enumerate(behaviour_terms)])
        q_here = _critic_mean(model.critic_target, observations, actions.clamp(-1, 1))
        repeated = next_observations.repeat(n_samples, 1)
        sampled_q = _critic_mean(model.critic_target, repeated, sampled.clamp(-1, 1).flatten(0, 1)).view(n_samples, -1)
        values = sampled_q.mean(0)

        # Retrace (eq. 10), one window and one step at a time.
        targets = th.zeros(batch, length, dtype=values.dtype)
        behaviour = sequences.behaviour_log_probs
        for b in range(batch):
            following = 0.0
            for t in reversed(range(length)):
                row = b * length + t
                bootstrap = values[row]
                if t + 1 < length and sequences.continues[b, t] > 0 and not math.isnan(float(behaviour[b, t + 1])):
                    ratio = math.exp(float(target_log_probs[row + 1] - behaviour[b, t + 1]))
                    trace = model.retrace_lambda * min(1.0, ratio)
                    bootstrap = bootstrap + trace * (following - q_here[row + 1])
                not_terminal = 1.0 - sequences.terminations[b, t]
                targets[b, t] = sequences.rewards[b, t] + sequences.discounts[b, t] * not_terminal * bootstrap
                following = targets[b, t]
        targets = targets.reshape(-1)

    every_q = [q.squeeze(-1) for q in model.critic(observations, actions.clamp(-1, 1))]
    critic_loss = sum(_masked_mean((q - targets) ** 2, mask) for q in every_q)

    # E-step (eqs. 4-5) and the MO-MPO action penalty.
    temperature = model.duals.temperature()
    weights = th.softmax(sampled_q / temperature.detach(), dim=0)
    temperature_loss = temperature * (
        model.epsilon + _masked_mean(th.logsumexp(sampled_q / temperature, 0) - math.log(n_samples), mask)
    )
    if model.action_penalty:
        cost = -(sampled - sampled.clamp(-1, 1)).norm(dim=-1)
        penalty_temperature = model.duals.penalty_temperature()
        weights = weights + th.softmax(cost / penalty_temperature.detach(), dim=0)
        temperature_loss = temperature_loss + penalty_temperature * (
            model.epsilon_penalty + _masked_mean(th.logsumexp(cost / penalty_temperature, 0) - math.log(n_samples), mask)
        )

    # M-step (eq. 8): the selector's fit, then every parameter of every trainable component alone.
    online_next = model.actor(next_observations)
    target_terms = [term.detach() for term in _component_log_probs(model, target_next, sampled)]
    selector_target, selector_online = target_next.selector_log_probs.T, online_next.selector_log_probs.T
    selector_mixture = _log_of_sum([selector_online[i] + term for i, term in enumerate(target_terms)])
    log_likelihood = [-_masked_mean((weights * selector_mixture).sum(0), mask)]
    selector_kl = (selector_target.exp() * (selector_target - selector_online)).sum(0)
    kls = [_masked_mean(selector_kl, mask).unsqueeze(0)]
    index = 0
    for group, (family, size) in enumerate(zip(model.actor.families, model.actor.group_sizes, strict=True)):
        for name in family.parameter_names:
            for member in range(size):
                component = index + member
                if model.actor.component_specs[component]["distractor"]:
                    continue
                target_params = _component_params(target_next, group, member)
                online_params = _component_params(online_next, group, member)
                decoupled = family.log_prob(with_online_parameter(target_params, online_params, name), sampled)[0]
                others = [selector_target[i] + term for i, term in enumerate(target_terms) if i != component]
                mixture = _log_of_sum([*others, selector_target[component] + decoupled])
                log_likelihood.append(-_masked_mean((weights * mixture).sum(0), mask))
                kl = family.decoupled_kl_divergence(target_params, online_params, name)[0]  # [B*T, D]
                per_dim = _masked_mean(kl.T, mask)
                kls.append(per_dim if model.kl_per_action_dim else per_dim.mean().unsqueeze(0))
        index += size
    mean_kl = th.cat(kls)
    multipliers = model.duals.multipliers()
    policy_loss = sum(log_likelihood) + (multipliers.detach() * mean_kl).sum()
    multiplier_loss = (multipliers * (model.constraint_epsilons - mean_kl.detach())).sum()
    temperature_loss = temperature_loss.sum()
    return {
        "total_loss": critic_loss + policy_loss + temperature_loss + multiplier_loss,
        "critic_loss": critic_loss,
        "policy_loss": policy_loss,
        "temperature_loss": temperature_loss,
        "multiplier_loss": multiplier_loss,
    }
