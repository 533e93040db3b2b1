"""SB3's policy_kwargs conventions on HMP: net_arch, activation_fn, n_critics, share_features_extractor, and the
off-policy arguments SB3 passes (optimize_memory_usage, replay_buffer_kwargs)."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

from sb3_hmp import HMP
from sb3_hmp.hmp.policies import ComponentGroupNetwork, HMPPolicy

TINY = dict(learning_starts=50, batch_size=4, sequence_length=4, n_action_samples=4, buffer_size=2000, seed=0)
OBS_DIM, ACTION_DIM = 3, 1  # Pendulum-v1


def _hmp(**policy_kwargs) -> HMP:
    return HMP("MlpPolicy", "Pendulum-v1", policy_kwargs={"selector_net_arch": [8], **policy_kwargs}, **TINY)


def _linear_widths(module: nn.Module) -> list[tuple[int, int]]:
    return [(layer.in_features, layer.out_features) for layer in module.modules() if isinstance(layer, nn.Linear)]


def _component_hidden_widths(model: HMP) -> dict[str, list[int]]:
    """The hidden widths of each component's network, read from its linear layers, by component name."""
    widths = {}
    names = iter(model.actor.component_names())
    for network in model.actor.group_networks:
        assert isinstance(network, ComponentGroupNetwork)
        for member in network.members:
            widths[next(names)] = [layer.out_features for layer in member][:-1]
    return widths


def _critic_hidden_widths(model: HMP) -> list[list[int]]:
    return [[layer.out_features for layer in q if isinstance(layer, nn.Linear)][:-1] for q in model.critic.q_networks]


def _activation_types(module: nn.Module) -> set[type[nn.Module]]:
    return {type(child) for child in module.modules() if isinstance(child, nn.ELU | nn.ReLU | nn.Tanh | nn.LeakyReLU)}


def test_net_arch_list_sets_every_component_without_its_own_and_the_critic():
    components = [{"type": "gaussian"}, {"type": "categorical", "n_bins": 2, "net_arch": [7]}, {"type": "kumaraswamy"}]
    model = _hmp(net_arch=[32, 16], components=components)
    assert _component_hidden_widths(model) == {"0_gaussian": [32, 16], "1_categorical": [7], "2_kumaraswamy": [32, 16]}
    assert _critic_hidden_widths(model) == [[32, 16]]
    assert _linear_widths(model.critic)[0] == (OBS_DIM + ACTION_DIM, 32)
    # The selector is not a component: it keeps selector_net_arch.
    assert [width for _, width in _linear_widths(model.actor.selector_net)] == [8, 3]


@pytest.mark.parametrize(
    "net_arch, critic_net_arch, expected_components, expected_critic",
    [
        (dict(pi=[24], qf=[40, 40]), None, [24], [40, 40]),
        (dict(qf=[40]), None, [200], [40]),  # a missing key keeps that side's default
        (dict(pi=[24]), None, [24], [256, 256]),
        ([64], [12], [64], [12]),  # critic_net_arch wins for the critic
        ([], None, [], []),  # linear heads and a linear critic, as SB3 builds for an empty list
    ],
)
def test_net_arch_dict_sets_each_side(net_arch, critic_net_arch, expected_components, expected_critic):
    model = _hmp(net_arch=net_arch, critic_net_arch=critic_net_arch, components="NC2")
    assert set(map(tuple, _component_hidden_widths(model).values())) == {tuple(expected_components)}
    assert _critic_hidden_widths(model) == [expected_critic]


def test_activation_fn_sets_components_without_their_own_and_the_critic():
    components = [{"type": "gaussian"}, {"type": "gaussian", "activation": "elu", "init_std": 0.3}]
    model = _hmp(activation_fn=nn.Tanh, components=components)
    specs, networks = model.actor.component_specs, model.actor.group_networks
    by_std = {spec["init_std"]: network for spec, network in zip(specs, networks, strict=True)}
    assert isinstance(by_std[1.0].activation, nn.Tanh) and isinstance(by_std[0.3].activation, nn.ELU)
    assert _activation_types(model.critic) == {nn.Tanh}
    overridden = _hmp(activation_fn=nn.LeakyReLU, critic_activation_fn=nn.ReLU, components="N")
    assert isinstance(overridden.actor.group_networks[0].activation, nn.LeakyReLU)
    assert _activation_types(overridden.critic) == {nn.ReLU}
    default = _hmp(components="N")  # the paper's ELU components, SB3's ReLU critic
    assert isinstance(default.actor.group_networks[0].activation, nn.ELU) and _activation_types(default.critic) == {nn.ReLU}


def test_random_components_keep_their_drawn_architecture():
    drawn = _hmp(components="random:5").actor.component_specs
    with_defaults = _hmp(components="random:5", net_arch=[3], activation_fn=nn.ReLU).actor.component_specs
    assert [(spec["net_arch"], spec["activation"]) for spec in with_defaults] == [
        (spec["net_arch"], spec["activation"]) for spec in drawn
    ]


def test_mapped_architecture_survives_save_load_and_policy_save(tmp_path):
    model = _hmp(net_arch=dict(pi=[24], qf=[40]), activation_fn=nn.Tanh, n_critics=2, components="NC2")
    model.learn(60)
    model.save(tmp_path / "model")
    model.policy.save(tmp_path / "policy.pth")
    observations = np.random.default_rng(0).uniform(-1, 1, (5, OBS_DIM)).astype(np.float32)
    expected, _ = model.predict(observations, deterministic=True)
    for loaded in (HMP.load(tmp_path / "model").policy, HMPPolicy.load(tmp_path / "policy.pth")):
        assert [spec["net_arch"] for spec in loaded.actor.component_specs] == [[24], [24]]
        assert len(loaded.critic.q_networks) == 2 and _activation_types(loaded.critic) == {nn.Tanh}
        np.testing.assert_allclose(loaded.predict(observations, deterministic=True)[0], expected, rtol=1e-6)


def test_several_critics_are_all_fitted_and_their_mean_is_the_q_value():
    model = _hmp(n_critics=2, components="NC2")
    model.learn(60)
    assert len(model.critic.q_networks) == 2
    before = [[parameter.clone() for parameter in q.parameters()] for q in model.critic.q_networks]
    model.train(gradient_steps=1, batch_size=4)
    for old, q in zip(before, model.critic.q_networks, strict=True):
        assert any(not th.equal(a, b) for a, b in zip(old, q.parameters(), strict=True))

    observations = th.rand(6, OBS_DIM) * 2 - 1
    actions = th.rand(6, ACTION_DIM) * 2 - 1
    *_, q_at_actions = model._target_evaluations(observations, actions, observations)
    inputs = th.cat([observations, actions], dim=1)  # FlattenExtractor: the features are the observations
    by_hand = [q(inputs).squeeze(-1) for q in model.critic_target.q_networks]
    assert not th.allclose(by_hand[0], by_hand[1])
    th.testing.assert_close(q_at_actions, (by_hand[0] + by_hand[1]) / 2)


def test_optimize_memory_usage_false_and_sb3_replay_buffer_kwargs_are_accepted():
    model = HMP(
        "MlpPolicy",
        make_vec_env("Pendulum-v1", n_envs=2),
        optimize_memory_usage=False,
        replay_buffer_kwargs=dict(handle_timeout_termination=True),
        policy_kwargs=dict(components="N", selector_net_arch=[8], critic_net_arch=[16]),
        **TINY,
    )
    assert model.optimize_memory_usage is False and model.replay_buffer.optimize_memory_usage is False
    model.learn(100)
    assert model._n_updates > 0 and model.replay_buffer.n_stored() > 0
