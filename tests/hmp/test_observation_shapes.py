"""Observations reach the networks as [batch, *obs_shape] (per key for Dict spaces) in training as in predict, so
features extractors that use the shape (CNNs, per-key extractors) work with HMP."""

import numpy as np
import pytest

from sb3_hmp import HMP
from tests.hmp.toy_envs import GoalReachEnv, ImageEnv, MatrixObservationEnv, ShapeCheckingExtractor, TinyCNN

TINY = dict(learning_starts=30, batch_size=4, sequence_length=4, n_action_samples=4, buffer_size=1000, seed=0)


@pytest.mark.parametrize(
    "policy, env_class, extractor",
    [
        ("MlpPolicy", MatrixObservationEnv, ShapeCheckingExtractor),
        ("MultiInputPolicy", GoalReachEnv, ShapeCheckingExtractor),
        ("MlpPolicy", ImageEnv, TinyCNN),  # the CnnPolicy route: a CNN features extractor on image observations
    ],
)
def test_a_features_extractor_sees_the_observation_shape_in_learn_and_predict(policy, env_class, extractor):
    policy_kwargs = dict(components="NC2", selector_net_arch=[8], critic_net_arch=[16], features_extractor_class=extractor)
    model = HMP(policy, env_class(), policy_kwargs=policy_kwargs, **TINY)
    model.learn(80)
    # The extractors raise AssertionError on a flattened batch; both the online and target networks ran in training.
    assert model._n_updates > 0
    for network in (model.actor, model.critic):
        assert isinstance(network.features_extractor, extractor)
    observation = env_class().reset(seed=1)[0]
    if env_class is ImageEnv:
        observation = np.transpose(observation, (2, 0, 1))  # the model's env is wrapped in VecTransposeImage
    single, _ = model.predict(observation, deterministic=True)
    stochastic, _ = model.predict(observation, deterministic=False)
    assert single.shape == stochastic.shape == model.action_space.shape
