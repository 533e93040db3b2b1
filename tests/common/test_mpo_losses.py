"""The MPO losses against brute-force references."""

import math

import numpy as np
import pytest
import torch as th

from sb3_hmp.common.mixture import mixture_log_prob
from sb3_hmp.common.mpo_duals import MPODuals
from sb3_hmp.common.mpo_losses import (
    action_penalty_cost,
    component_weight_shares,
    decoupled_mixture_log_probs,
    dual_value,
    kl_trust_region_losses,
    nonparametric_policy_weights,
    posterior_responsibilities,
    temperature_dual_loss,
    weighted_log_likelihood_loss,
)
from tests.inductor import needs_cpp_compiler


def _dual_objective(q_values: np.ndarray, eta: float, epsilon: float) -> float:
    # g(eta) of eq. (5), written directly with numpy and an integral replaced by the sample mean.
    per_state = [eta * np.log(np.mean(np.exp(q_values[:, b] / eta))) for b in range(q_values.shape[1])]
    return eta * epsilon + float(np.mean(per_state))


def test_temperature_dual_matches_brute_force_minimization():
    rng = np.random.default_rng(0)
    q_values = rng.normal(0.0, 3.0, size=(20, 64))
    epsilon = 0.1
    grid = np.exp(np.linspace(np.log(0.05), np.log(50.0), 4000))
    brute_force_eta = grid[np.argmin([_dual_objective(q_values, eta, epsilon) for eta in grid])]

    q_tensor = th.tensor(q_values, dtype=th.float64)
    mask = th.ones(64, dtype=th.float64)
    for eta in (0.3, 2.0, 10.0):
        loss = temperature_dual_loss(q_tensor, th.tensor(eta, dtype=th.float64), epsilon, mask)
        assert loss.item() == pytest.approx(_dual_objective(q_values, eta, epsilon), rel=1e-9)

    duals = MPODuals(10.0, 10.0, [1.0]).double()
    optimizer = th.optim.Adam([duals.log_temperature], lr=0.05)
    for _ in range(3000):
        optimizer.zero_grad()
        temperature_dual_loss(q_tensor, duals.temperature(), epsilon, mask).sum().backward()
        optimizer.step()
        duals.project_()
    assert duals.temperature().item() == pytest.approx(brute_force_eta, rel=0.01)


def test_masked_states_do_not_change_the_dual():
    q_values = th.randn(10, 6)
    mask = th.tensor([1.0, 1.0, 0.0, 1.0, 0.0, 1.0])
    eta = th.tensor(1.5)
    expected = temperature_dual_loss(q_values[:, mask > 0], eta, 0.1, th.ones(4))
    corrupted = q_values.clone()
    corrupted[:, mask == 0] = 1e6
    assert temperature_dual_loss(corrupted, eta, 0.1, mask).item() == pytest.approx(expected.item(), rel=1e-5)


def test_nonparametric_weights_are_a_softmax_over_samples():
    q_values = th.tensor([[1.0, -2.0], [3.0, 0.0], [0.0, 0.0]])
    weights = nonparametric_policy_weights(q_values, th.tensor(2.0))
    column = np.exp(np.array([1.0, 3.0, 0.0]) / 2.0)
    np.testing.assert_allclose(weights[:, 0].numpy(), column / column.sum(), rtol=1e-6)
    assert th.allclose(weights.sum(0), th.ones(2))
    assert not weights.requires_grad


def test_action_penalty_is_the_distance_to_the_box():
    actions = th.tensor([[[0.5, -0.2], [1.3, -1.4], [2.0, 0.0]]])
    np.testing.assert_allclose(action_penalty_cost(actions)[0].numpy(), [0.0, -0.5, -1.0], rtol=1e-6)


def test_weighted_log_likelihood_loss_matches_a_loop():
    weights = th.rand(5, 4)
    log_probs = th.randn(3, 5, 4)
    mask = th.tensor([1.0, 0.0, 1.0, 1.0])
    expected = [-sum(weights[j, b] * log_probs[p, j, b] for j in range(5) for b in (0, 2, 3)) / 3 for p in range(3)]
    np.testing.assert_allclose(weighted_log_likelihood_loss(weights, log_probs, mask).numpy(), expected, rtol=1e-5)


def test_component_weight_shares_are_the_gradient_split_of_the_weighted_likelihood():
    # d/d log pi^L_i(a_j|s) of sum_j w_j log sum_k pi^H_k pi^L_k(a_j|s) is w_j r_i(a_j|s): autograd of the mixture
    # likelihood, written out as a sum over components, gives each component's share without the function's softmax.
    n_components, n_samples, batch = 3, 6, 4
    selector = th.randn(batch, n_components).log_softmax(-1)
    component_log_probs = th.randn(n_components, n_samples, batch, requires_grad=True)
    weights = th.rand(n_samples, batch) * 2.0
    mixture = th.log(sum(selector[:, i].exp() * component_log_probs[i].exp() for i in range(n_components)))
    (weights * mixture).sum().backward()
    expected = component_log_probs.grad.sum(1) / weights.sum(0)
    shares = component_weight_shares(weights, posterior_responsibilities(selector, component_log_probs.detach()))
    assert shares.shape == (n_components, batch)
    np.testing.assert_allclose(shares.numpy(), expected.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(shares.sum(0).numpy(), np.ones(batch), rtol=1e-6)


def test_component_weight_shares_with_flat_weights_are_the_selector_probabilities():
    # E_{a ~ pi}[r_i(a)] = pi^H_i by Bayes' rule: flat weights on the mixture's own samples leave the selector where it is.
    generator = th.Generator().manual_seed(0)
    n_samples, selector_probs = 200_000, th.tensor([0.3, 0.7])
    means, stds = th.tensor([0.0, 1.0]), th.tensor([1.0, 2.0])
    chosen = th.multinomial(selector_probs, n_samples, replacement=True, generator=generator)
    actions = means[chosen] + stds[chosen] * th.randn(n_samples, generator=generator)
    component_log_probs = th.distributions.Normal(means[:, None], stds[:, None]).log_prob(actions).unsqueeze(-1)
    responsibilities = posterior_responsibilities(selector_probs.log()[None], component_log_probs)
    shares = component_weight_shares(th.ones(n_samples, 1), responsibilities)
    np.testing.assert_allclose(shares[:, 0].numpy(), selector_probs.numpy(), atol=0.005)
    # All the weight on the samples above 6, where the wide component dominates: almost all of it is the wide one's.
    far = (actions > 6.0).float().unsqueeze(-1)
    assert component_weight_shares(far, responsibilities)[1, 0] > 0.99


def test_decoupled_mixture_log_probs_replace_one_component_at_a_time():
    n_components, n_samples, batch = 3, 4, 5
    selector = th.randn(batch, n_components).log_softmax(-1)
    target = th.randn(n_components, n_samples, batch)
    decoupled = th.randn(4, n_samples, batch)
    component_index = th.tensor([0, 2, 2, 1])
    result = decoupled_mixture_log_probs(selector, target, decoupled, component_index)
    for p in range(4):
        replaced = target.clone()
        replaced[component_index[p]] = decoupled[p]
        manual = th.log(sum(selector[:, i].exp() * replaced[i].exp() for i in range(n_components)))
        assert th.allclose(result[p], manual, atol=1e-5)
    assert th.allclose(
        mixture_log_prob(selector, target), th.log(sum(selector[:, i].exp() * target[i].exp() for i in range(3)))
    )


def test_kl_trust_region_losses_route_gradients():
    mean_kl = th.tensor([0.02, 0.001], requires_grad=True)
    log_multipliers = th.zeros(2, requires_grad=True)
    multipliers = dual_value(log_multipliers)
    epsilons = th.tensor([0.01, 0.01])
    policy_loss, multiplier_loss = kl_trust_region_losses(mean_kl, multipliers, epsilons)
    policy_loss.backward(retain_graph=True)
    assert th.allclose(mean_kl.grad, multipliers.detach())
    assert log_multipliers.grad is None
    multiplier_loss.backward()
    # Gradient descent raises lambda where KL exceeds epsilon and lowers it elsewhere.
    assert log_multipliers.grad[0] < 0 < log_multipliers.grad[1]


def test_duals_stay_positive_and_finite():
    duals = MPODuals(1e-3, 10.0, [1000.0, 1e-6])
    assert th.isfinite(duals.multipliers()).all()
    assert duals.multipliers()[0].item() == pytest.approx(1000.0, rel=1e-6)
    with th.no_grad():
        duals.log_multipliers.fill_(-1e4)
    duals.project_()
    assert (duals.multipliers() > 0).all()
    assert duals.multipliers().min().item() >= math.log1p(math.exp(-18.0))


@pytest.mark.parametrize("n_components", [1, 3])
@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=needs_cpp_compiler)])
def test_decoupled_mixture_log_probs_is_finite_and_exact_for_any_number_of_components(n_components, compiled):
    # With one component the others' sum is empty (LOG_OF_EMPTY_SUM): the result is the decoupled term alone, eager
    # and compiled, against log-sum-exp written out in float64.
    generator = th.Generator().manual_seed(0)
    selector = th.randn(5, n_components, generator=generator).log_softmax(-1)
    components = th.randn(n_components, 4, 5, generator=generator) * 3.0
    decoupled = th.randn(2, 4, 5, generator=generator) * 3.0
    index = th.tensor([0, n_components - 1])
    function = th.compile(decoupled_mixture_log_probs, dynamic=False) if compiled else decoupled_mixture_log_probs
    result = function(selector, components, decoupled, index)
    terms = (selector.T.unsqueeze(1) + components).double()  # [M, N, B]
    for row, component in enumerate(index.tolist()):
        mixed = terms.clone()
        mixed[component] = selector.T[component].unsqueeze(0).double() + decoupled[row].double()
        np.testing.assert_allclose(result[row].numpy(), th.logsumexp(mixed, 0).numpy(), rtol=1e-6, atol=1e-5)
