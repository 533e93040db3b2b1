"""The mixture actor against brute-force mixture maths, and the decoupling of its M-step."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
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


def test_mixture_log_prob_is_the_log_of_the_weighted_sum():
    actor = make_actor()
    obs = th.rand(5, 3) * 2 - 1
    mixture = actor(obs)
    actions = th.rand(7, 5, 2) * 2.4 - 1.2
    component = actor.component_log_probs(mixture, actions).exp()  # [M, N, B]
    weights = mixture.selector_log_probs.exp()  # [B, M]
    manual = th.log(sum(weights[:, i] * component[i] for i in range(actor.n_components)))
    assert th.allclose(actor.log_prob(mixture, actions), manual, atol=1e-5)


def test_sampling_picks_components_by_the_selector():
    actor = make_actor("NC2", action_dim=1)
    obs = th.zeros(1, 3)
    mixture = actor(obs)
    _, chosen = actor.sample(mixture, 20_000)
    frequencies = np.bincount(chosen.reshape(-1).numpy(), minlength=2) / 20_000
    np.testing.assert_allclose(frequencies, mixture.selector_log_probs.exp()[0].detach().numpy(), atol=0.015)


class _QuadraticCritic(th.nn.Module):
    """Q(s, a) = -(a - peak)^2: a critic whose preferred action the test sets."""

    def __init__(self, peak: float) -> None:
        super().__init__()
        self.peak = peak

    def forward(self, observations: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor]:
        return (-((actions - self.peak) ** 2).sum(-1, keepdim=True),)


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
def test_deterministic_action_is_the_best_rated_mode_of_the_likely_components(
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
    batched = network(features)
    alone = th.stack([layers[1](network.activation(layers[0](features))) for layers in network.members])
    assert th.allclose(batched, alone, atol=1e-6)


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
