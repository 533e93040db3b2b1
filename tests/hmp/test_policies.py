"""The mixture actor against brute-force mixture maths, and the decoupling of its M-step."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scipy.stats import kstest, norm, uniform
from stable_baselines3.common.torch_layers import FlattenExtractor

from sb3_hmp.common.mpo_losses import decoupled_mixture_log_probs, weighted_log_likelihood_loss
from sb3_hmp.hmp.component_specs import make_family, resolve_components
from sb3_hmp.hmp.policies import ComponentGroupNetwork, HMPPolicy, MixtureActor

OBS_SPACE = spaces.Box(-1, 1, (3,), np.float32)


def make_actor(components="NKCD", action_dim=2, selector="conditional"):
    actor = MixtureActor(FlattenExtractor(OBS_SPACE), 3, action_dim, resolve_components(components), selector, [16])
    with th.no_grad():  # make the selector and components state-dependent and far from their initialization
        for parameter in actor.parameters():
            parameter.add_(0.3 * th.randn_like(parameter))
    return actor


class _QuadraticCritic(th.nn.Module):
    """Q(s, a) = -(a - peak)^2: a critic whose preferred action the test sets."""

    def __init__(self, peak: float) -> None:
        super().__init__()
        self.peak = peak

    def forward(self, observations: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor]:
        return (-((actions - self.peak) ** 2).sum(-1, keepdim=True),)

    def q_values_at_actions(self, observations: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return -((actions - self.peak) ** 2).sum(-1)


def _nc2_policy(gaussian_mean: float, gaussian_probability: float, peak: float, threshold: float = 0.1) -> HMPPolicy:
    """NC2 on a 1-D action whose Gaussian has mean ``gaussian_mean`` (std 0.3), whose bang-bang head favours +1, and
    whose selector gives the Gaussian ``gaussian_probability`` in every state."""
    policy = HMPPolicy(
        OBS_SPACE,
        spaces.Box(-1, 1, (1,), np.float32),
        lambda _: 1e-3,
        components="NC2",
        deterministic_selector_threshold=threshold,
    )
    actor = policy.actor
    gaussian, categorical = (actor.group_networks[i].members[0][-1] for i in range(2))
    selector_output = actor.selector_net[-1]
    with th.no_grad():
        for layer in (gaussian, categorical, selector_output):
            layer.weight.zero_()
        gaussian.bias[0] = gaussian_mean
        categorical.bias.copy_(th.tensor([0.0, 1.5]))  # P(+1) = 0.82
        logit = float(np.log(gaussian_probability / (1 - gaussian_probability)))
        order = [name.split("_", 1)[1] for name in actor.component_names()]
        selector_output.bias.copy_(th.tensor([logit if kind == "gaussian" else 0.0 for kind in order]))
    policy.critic = _QuadraticCritic(peak)
    return policy


# The hand-set NC2 of ``_nc2_policy``: Gaussian N(0.2, 0.3) with selector probability 0.7, and a bang-bang head with
# P(+1) = sigmoid(1.5) whose bins are scored uniform on their balls inside the box, [0.9, 1] and [-1, -0.9] (density
# 1/delta = 10 on each, delta = 0.1); outside every ball the head's density is the floor 1e-8.
NC2_GAUSSIAN_MEAN, NC2_GAUSSIAN_STD, NC2_GAUSSIAN_PROBABILITY = 0.2, 0.3, 0.7
NC2_PLUS_ONE = 1 / (1 + np.exp(-1.5))


def _nc2_reference_density(actions: np.ndarray) -> np.ndarray:
    gaussian = norm.pdf(actions, NC2_GAUSSIAN_MEAN, NC2_GAUSSIAN_STD)
    bang_bang = np.where(actions >= 0.9, 10 * NC2_PLUS_ONE, 0.0) * (actions <= 1.0)
    bang_bang += np.where(actions <= -0.9, 10 * (1 - NC2_PLUS_ONE), 0.0) * (actions >= -1.0)
    bang_bang = np.where(bang_bang > 0, bang_bang, 1e-8)
    return NC2_GAUSSIAN_PROBABILITY * gaussian + (1 - NC2_GAUSSIAN_PROBABILITY) * bang_bang


def test_mixture_log_prob_is_the_log_of_the_weighted_sum_of_the_component_densities():
    actor = _nc2_policy(NC2_GAUSSIAN_MEAN, NC2_GAUSSIAN_PROBABILITY, peak=0.0).actor
    actions = np.array([-1.3, -0.97, -0.93, -0.5, 0.0, 0.2, 0.5, 0.91, 0.99, 1.0, 1.4])
    with th.no_grad():
        mixture = actor(th.zeros(1, 3))
        log_probs = actor.log_prob(mixture, th.as_tensor(actions, dtype=th.float32).view(-1, 1, 1))  # [N, B=1]
    np.testing.assert_allclose(log_probs[:, 0].numpy(), np.log(_nc2_reference_density(actions)), rtol=1e-5, atol=1e-5)


def test_sampling_picks_components_by_the_selector_and_each_samples_its_own_density():
    actor = _nc2_policy(NC2_GAUSSIAN_MEAN, NC2_GAUSSIAN_PROBABILITY, peak=0.0).actor
    names = [name.split("_", 1)[1] for name in actor.component_names()]
    gaussian, categorical = names.index("gaussian"), names.index("categorical")
    with th.no_grad():
        actions, chosen = actor.sample(actor(th.zeros(1, 3)), 20_000)
    actions, chosen = actions.reshape(-1).numpy(), chosen.reshape(-1).numpy()
    assert np.mean(chosen == gaussian) == pytest.approx(NC2_GAUSSIAN_PROBABILITY, abs=0.015)
    # The Gaussian's samples follow N(0.2, 0.3) (Kolmogorov-Smirnov against scipy), unclipped.
    assert kstest(actions[chosen == gaussian], norm(NC2_GAUSSIAN_MEAN, NC2_GAUSSIAN_STD).cdf).pvalue > 1e-3
    # The bang-bang head's samples lie in its two balls inside the box, uniform there, +1 with P = sigmoid(1.5).
    bang_bang = actions[chosen == categorical]
    assert np.all((np.abs(bang_bang) >= 0.9) & (np.abs(bang_bang) <= 1.0))
    assert np.mean(bang_bang > 0) == pytest.approx(NC2_PLUS_ONE, abs=0.02)
    assert kstest(np.abs(bang_bang), uniform(0.9, 0.1).cdf).pvalue > 1e-3


@pytest.mark.parametrize(
    "gaussian_mean, gaussian_probability, peak, threshold, expected",
    [
        (0.2, 0.7, 0.9, 0.1, 1.0),  # the critic prefers the bang-bang head's +1 to the favourite's 0.2
        (0.2, 0.7, 0.1, 0.1, 0.2),  # and the Gaussian's mean when Q peaks near it
        (0.2, 0.3, 0.1, 0.1, 0.2),  # a component that is not the favourite still counts above the threshold
        (0.2, 0.7, 0.9, 0.5, 0.2),  # above 0.5 only the favourite is a candidate
        (0.2, 0.95, 0.9, 0.1, 0.2),  # the bang-bang head (0.05) is below the threshold
    ],
)
def test_deterministic_action_is_the_best_rated_point_action_of_the_likely_components(
    gaussian_mean, gaussian_probability, peak, threshold, expected
):
    policy = _nc2_policy(gaussian_mean, gaussian_probability, peak, threshold)
    actions, _ = policy.deterministic_action(th.rand(4, 3) * 2 - 1)
    assert actions.flatten().tolist() == pytest.approx([expected] * 4, abs=1e-6)
    assert policy._predict(th.zeros(2, 3), deterministic=True).flatten().tolist() == pytest.approx([expected] * 2, abs=1e-6)


@pytest.mark.parametrize("components", ["RHPO", "MPO"])
def test_batched_group_network_equals_each_member_run_alone(components):
    specs = resolve_components(components)
    family = make_family(specs[0], 2, 0.1)
    network = ComponentGroupNetwork(3, specs, family)
    features = th.randn(5, 3)
    with th.no_grad():
        batched = network(features).numpy()

    def elu(x: np.ndarray) -> np.ndarray:
        return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))

    def numpy_member(layers) -> np.ndarray:  # the member's own weights in float64 numpy: x W0' + b0, ELU, W1' + b1
        (w0, b0), (w1, b1) = (
            (layer.weight.detach().double().numpy(), layer.bias.detach().double().numpy()) for layer in layers
        )
        return elu(features.double().numpy() @ w0.T + b0) @ w1.T + b1

    np.testing.assert_allclose(batched, np.stack([numpy_member(layers) for layers in network.members]), atol=1e-5)


def test_components_are_grouped_but_names_keep_the_users_order():
    actor = make_actor([{"type": "gaussian"}, {"type": "categorical"}, {"type": "gaussian"}])
    assert actor.group_sizes == [2, 1]
    assert actor.component_names() == ["0_gaussian", "2_gaussian", "1_categorical"]


@pytest.mark.parametrize("components", ["NKCD", "RHPO"])
def test_each_decoupled_loss_reaches_only_its_parameter_group(components):
    actor = make_actor(components)
    target = make_actor(components)
    obs = th.rand(8, 3)
    online_mixture, target_mixture = actor(obs), target(obs)
    target_mixture.selector_log_probs = target_mixture.selector_log_probs.detach()
    target_mixture.group_params = [{k: v.detach() for k, v in p.items()} for p in target_mixture.group_params]
    leaves = [{k: v.detach().requires_grad_(True) for k, v in p.items()} for p in online_mixture.group_params]
    online_mixture.group_params = leaves
    actions, _ = target.sample(target_mixture, 6)
    decoupled = actor.decoupled_terms(online_mixture, target_mixture, actions)
    target_log_probs = target.component_log_probs(target_mixture, actions)
    assert th.allclose(decoupled.target_log_probs, target_log_probs)
    log_probs = decoupled_mixture_log_probs(
        target_mixture.selector_log_probs, target_log_probs, decoupled.log_probs, decoupled.component_index
    )
    losses = weighted_log_likelihood_loss(th.rand(6, 8), log_probs, th.ones(8)) + decoupled.kl.mean((-2, -1))
    names = [name for name, *_ in actor.constraints()]
    assert len(names) == losses.shape[0]
    all_leaves = [(g, k, v) for g, p in enumerate(leaves) for k, v in p.items()]
    for p, name in enumerate(names):
        grads = th.autograd.grad(losses[p], [v for *_, v in all_leaves], retain_graph=True, allow_unused=True)
        component_index = int(decoupled.component_index[p])
        parameter = name.split("/")[1]
        group, row = _group_and_row(actor, component_index)
        for (g, key, _), grad in zip(all_leaves, grads, strict=True):
            if grad is None:
                continue
            touched = grad.abs().sum(dim=tuple(range(1, grad.dim())))  # per component row of the group
            for r in range(touched.shape[0]):
                if (g, key, r) == (group, parameter, row):
                    assert touched[r] > 0, f"{name} gets no gradient"
                else:
                    assert touched[r] == 0, f"{name} leaks into group {g} {key} row {r}"


def _group_and_row(actor, component_index):
    offset = 0
    for group, size in enumerate(actor.group_sizes):
        if component_index < offset + size:
            return group, component_index - offset
        offset += size
    raise AssertionError


def test_unconditional_selector_ignores_the_state():
    actor = make_actor("NC2", selector="unconditional")
    mixture = actor(th.rand(4, 3))
    assert th.allclose(mixture.selector_log_probs, mixture.selector_log_probs[:1].expand(4, -1))


def test_distractors_are_frozen_and_unconstrained():
    actor = make_actor([{"type": "gaussian"}, {"type": "categorical", "n_bins": 2, "distractor": True}])
    frozen = actor.group_networks[1]
    assert not any(p.requires_grad for p in frozen.parameters())
    assert [name for name, *_ in actor.constraints()] == ["0_gaussian/mean", "0_gaussian/std"]
    components = [{"type": "gaussian"}, {"type": "C", "distractor": True}]
    policy = HMPPolicy(OBS_SPACE, spaces.Box(-1, 1, (2,)), lambda _: 1e-3, components=components)
    optimized = {id(p) for group in policy.actor.optimizer.param_groups for p in group["params"]}
    assert not any(id(p) in optimized for p in policy.actor.group_networks[1].parameters())


def test_components_keep_their_own_learning_rates():
    policy = HMPPolicy(
        OBS_SPACE,
        spaces.Box(-1, 1, (2,)),
        lambda _: 2e-4,
        components=[{"type": "gaussian", "learning_rate": 2e-5}, {"type": "gaussian"}, {"type": "C", "learning_rate": 2e-3}],
    )
    rates = sorted(group["lr"] for group in policy.actor.optimizer.param_groups)
    assert rates == pytest.approx([2e-5, 2e-4, 2e-4, 2e-3])  # two components, the selector, one fast component


def test_spreads_at_initialization_match_the_configured_spreads():
    actor = MixtureActor(FlattenExtractor(OBS_SPACE), 3, 2, resolve_components("NKCD"), "conditional", [16])
    spreads = dict(zip(actor.spread_names(), actor.spreads(actor(th.rand(5, 3))).tolist(), strict=True))
    # The discrete Gaussian's bins at -1, -0.5, 0, 0.5, 1 under N(0, 1), normalized: its entropy by hand.
    weights = np.exp(-0.5 * np.linspace(-1, 1, 5) ** 2)
    weights /= weights.sum()
    expected = {
        "0_gaussian/std": 1.0,
        "1_kumaraswamy/a": 1.0,
        "1_kumaraswamy/b": 1.0,
        "2_categorical/entropy": np.log(5),
        "3_discrete_gaussian/std": 1.0,
        "3_discrete_gaussian/entropy": -(weights * np.log(weights)).sum(),
    }
    assert spreads.keys() == expected.keys()
    for name, value in expected.items():
        assert spreads[name] == pytest.approx(value, abs=0.03), name
