"""CnnPolicy: HMP on pixel observations with SB3's NatureCNN, uint8 replay storage and image normalization."""

from collections.abc import Callable

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.torch_layers import NatureCNN
from torch import nn

from sb3_hmp import HMP
from sb3_hmp.hmp import CnnPolicy
from tests.hmp.image_envs import PixelReachEnv
from tests.hmp.toy_envs import ImageEnv, TinyCNN

LEARNING_SEEDS = (0, 1, 2, 3, 4)
LEARNING_STEPS = 3000
LEARNED_MEDIAN_RETURN = -6.0
MEAN_MARGIN_OVER_DOING_NOTHING = 5.0
TINY = dict(learning_starts=50, batch_size=4, sequence_length=4, n_action_samples=4, gradient_steps=1, buffer_size=1000)
POLICY = dict(components="NC2", net_arch=[32], selector_net_arch=[16], critic_net_arch=[32])


def _images(n: int = 8, seed: int = 100) -> np.ndarray:
    """:return: ``n`` channel-last images of fresh episodes, shape [n, 36, 36, 3]."""
    env = PixelReachEnv()
    return np.stack([env.reset(seed=seed + index)[0] for index in range(n)])


def _images_at_offsets(offsets: np.ndarray) -> np.ndarray:
    """:return: Images of the point at 0 with the target at each offset, shape [n, 36, 36, 3]."""
    env = PixelReachEnv()
    env.reset(seed=0)
    images = []
    for offset in offsets:
        env.position, env.target = 0.0, float(offset)
        images.append(env._image())
    return np.stack(images)


def _mean_q_of_staying(model: HMP, images: np.ndarray) -> float:
    observations, _ = model.policy.obs_to_tensor(images)
    with th.no_grad():
        return float(model.critic.q_values_at_actions(observations, th.zeros(1, len(images), 1)).mean())


def test_cnn_policy_learns_stores_uint8_and_predicts_the_same_after_load(tmp_path):
    model = HMP("CnnPolicy", make_vec_env(PixelReachEnv, seed=0), policy_kwargs=POLICY, seed=0, **TINY)
    # The reward is minus the distance to the target, which the image shows only as the width of a green band: the
    # critic must read it from the pixels to rate a near target above a far one.
    near, far = _images_at_offsets(np.linspace(-0.1, 0.1, 8)), _images_at_offsets(np.r_[-1.9:-1.5:4j, 1.5:1.9:4j])
    assert abs(_mean_q_of_staying(model, near) - _mean_q_of_staying(model, far)) < 0.1
    model.learn(300)
    assert isinstance(model.policy, CnnPolicy)
    # Measured for seeds 0-3 after 300 steps: Q(near) - Q(far) = 6.6, 10.6, 13.1, 7.1 (before: below 0.02).
    assert _mean_q_of_staying(model, near) - _mean_q_of_staying(model, far) > 3.0
    for network in (model.actor, model.actor_target, model.critic, model.critic_target):
        assert isinstance(network.features_extractor, NatureCNN)
    assert model.actor.features_extractor is not model.critic.features_extractor

    # SB3 wraps the channel-last env in VecTransposeImage; the buffer keeps the images as the env made them, in uint8.
    buffer = model.replay_buffer
    assert buffer.observations.dtype == buffer.next_observations.dtype == np.uint8
    assert buffer.observations.shape == (1000, 1, 3, 36, 36)
    first_image = PixelReachEnv().reset(seed=0)[0]
    np.testing.assert_array_equal(buffer.observations[0, 0], np.transpose(first_image, (2, 0, 1)))
    assert set(np.unique(buffer.next_observations[: buffer.pos])) == {0, 255}

    images = _images()
    expected, _ = model.predict(images, deterministic=True)
    assert expected.shape == (8, 1) and np.all(np.abs(expected) <= 1.0)
    channel_first, _ = model.predict(np.transpose(images, (0, 3, 1, 2)), deterministic=True)
    np.testing.assert_allclose(channel_first, expected, rtol=1e-5, atol=1e-6)

    model.save(tmp_path / "model")
    without_env = HMP.load(tmp_path / "model")
    assert isinstance(without_env.policy, CnnPolicy)
    np.testing.assert_allclose(without_env.predict(images, deterministic=True)[0], expected, rtol=1e-5, atol=1e-6)
    with_env = HMP.load(tmp_path / "model", env=make_vec_env(PixelReachEnv, seed=1))
    np.testing.assert_allclose(with_env.predict(images, deterministic=True)[0], expected, rtol=1e-5, atol=1e-6)
    with_env.learn(60, reset_num_timesteps=False)
    assert with_env._n_updates > model._n_updates
    assert with_env.replay_buffer.observations.dtype == np.uint8


def test_actor_and_critic_see_images_divided_by_255():
    model = HMP("CnnPolicy", PixelReachEnv(), policy_kwargs=POLICY, seed=0, **TINY)
    images = th.as_tensor(np.transpose(_images(4), (0, 3, 1, 2)))
    scaled = images.float() / 255.0
    actions = th.linspace(-1.0, 1.0, 4).reshape(4, 1)
    with th.no_grad():
        selector = model.actor.selector_net(model.actor.features_extractor(scaled)).log_softmax(-1)
        q_value = model.critic.q_networks[0](th.cat([model.critic.features_extractor(scaled), actions], dim=1))
        th.testing.assert_close(model.actor(images).selector_log_probs, selector)
        th.testing.assert_close(model.critic(images, actions)[0], q_value)
        # Unscaled pixels give other outputs, so the comparison above tells the scaling apart.
        unscaled = model.actor.selector_net(model.actor.features_extractor(images.float())).log_softmax(-1)
        assert not th.allclose(unscaled, selector)


@pytest.mark.parametrize("ortho_init", [True, False])
def test_ortho_init_spreads_the_features_of_different_states_and_is_saved(tmp_path, ortho_init):
    model = HMP("CnnPolicy", PixelReachEnv(), policy_kwargs=dict(POLICY, ortho_init=ortho_init), seed=0, **TINY)
    images = th.as_tensor(np.transpose(_images(32), (0, 3, 1, 2))).float() / 255.0
    for network in (model.actor, model.critic):
        layers = [module for module in network.features_extractor.modules() if isinstance(module, nn.Conv2d | nn.Linear)]
        assert all(th.all(layer.bias == 0) for layer in layers) == ortho_init
        with th.no_grad():
            features = network.features_extractor(images)
        # The spread over states relative to the mean: about 1 orthogonally initialized, about 0.1 at PyTorch's default.
        spread = float(features.std(0).mean() / features.mean())
        assert spread > 0.5 if ortho_init else spread < 0.3, spread
    model.save(tmp_path / "model")
    assert HMP.load(tmp_path / "model").policy.ortho_init is ortho_init


def test_mlp_policy_on_images_points_to_cnn_policy():
    with pytest.raises(ValueError, match=r"^HMP: image observations need a CNN features extractor: pass policy='CnnPolicy'"):
        HMP("MlpPolicy", PixelReachEnv())


def test_cnn_policy_with_its_own_extractor_takes_images_nature_cnn_cannot():
    # 12 x 12 images are too small for NatureCNN; another extractor given to CnnPolicy is not held to its limits.
    model = HMP("CnnPolicy", ImageEnv(), policy_kwargs=dict(POLICY, features_extractor_class=TinyCNN), seed=0, **TINY)
    assert isinstance(model.actor.features_extractor, TinyCNN) and isinstance(model.critic.features_extractor, TinyCNN)
    action, _ = model.predict(ImageEnv().reset(seed=0)[0], deterministic=True)
    assert action.shape == (1,)


def _mean_return(act: Callable[[np.ndarray], np.ndarray], n_episodes: int = 10, seed: int = 1000) -> float:
    """:return: The mean return of ``act`` (observation to action) over ``n_episodes`` fixed episodes."""
    env = PixelReachEnv()
    total = 0.0
    for episode in range(n_episodes):
        observation, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            observation, reward, terminated, truncated, _ = env.step(act(observation))
            total += float(reward)
            done = terminated or truncated
    return total / n_episodes


def _deterministic_policy(model: HMP) -> Callable[[np.ndarray], np.ndarray]:
    return lambda observation: model.predict(observation, deterministic=True)[0]


@pytest.mark.slow
def test_cnn_policy_learns_to_reach_the_target_from_pixels():
    # Mean deterministic returns on the evaluation episodes: doing nothing -14.7, uniform random actions -15.1, moving
    # straight to the target -1.4. Some seeds settle on one constant action into a wall before the critic tells
    # actions apart and stay there (measured: seed 2 until 5000 steps), so the median over five seeds is checked, and
    # the mean must beat doing nothing by a margin, so that failing seeds cannot hide behind the median.
    # Measured after 3000 steps, seeds 0-4, under the former deterministic rule: -2.70, -2.00, -13.45, -18.81, -2.03
    # (median -2.70, mean -7.80; 11 minutes on a busy 2-core CPU, about 2.5 minutes of CPU time a seed). Under the
    # point actions (2026-12-22): -2.04, -1.87, -18.81, -18.81, -14.95, so this test fails (median -14.95): seeds 2-4
    # act into a wall. Diagnosed 2026-12-23 (another CPU, where seed 4 also ends at -18.81): the deterministic rule is
    # not the cause. On seeds 2 and 4 the stochastic policy is as bad (-18.57, -18.74): the selector puts all its mass
    # on the bang-bang head at its bin +1, the Gaussian's clipped mean (0.2-0.3) points the same way, and the critic
    # rates the two alike. The policy collapsed before the critic told actions apart, and the E-step's samples of a
    # collapsed policy cannot undo it. Neither 6000 steps (seed 2: -19.29) nor 20 action samples instead of 4 (seed 2:
    # -19.29, seed 4: -18.81 at 3000) cures it, and one Gaussian (MPO) fails seeds 0 and 1 (-19.23, -18.81). Nor
    # (2026-12-24) does a less greedy E-step, epsilon 0.01 (seeds 2-4: -13.05, -12.91, -15.24), or the learning rate
    # 3e-4 (seeds 0-4: -18.81, -14.90, -18.81, -3.19, -2.04). So the test fails, and it should, until HMP learns this
    # task on every seed.
    do_nothing = _mean_return(lambda observation: np.zeros(1, np.float32))
    returns = []
    for seed in LEARNING_SEEDS:
        model = HMP(
            "CnnPolicy",
            make_vec_env(PixelReachEnv, seed=seed),
            learning_rate=1e-3,
            learning_starts=500,
            batch_size=16,
            sequence_length=5,
            n_action_samples=4,
            gradient_steps=1,
            gamma=0.9,
            target_update_interval=25,
            buffer_size=20_000,
            seed=seed,
            policy_kwargs=dict(components="NC2", net_arch=[64], selector_net_arch=[32], critic_net_arch=[64, 64]),
        )
        before = _mean_return(_deterministic_policy(model))
        model.learn(LEARNING_STEPS)
        returns.append(_mean_return(_deterministic_policy(model)))
        print(f"PixelReachEnv seed {seed}: deterministic return {before:.2f} -> {returns[-1]:.2f} in {LEARNING_STEPS} steps")
    message = f"returns {np.round(returns, 2)} after {LEARNING_STEPS} steps, doing nothing {do_nothing:.2f}"
    assert float(np.median(returns)) >= LEARNED_MEDIAN_RETURN, message
    assert float(np.mean(returns)) >= do_nothing + MEAN_MARGIN_OVER_DOING_NOTHING, message
