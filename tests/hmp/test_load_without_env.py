"""HMP can be loaded for prediction without an env, as SB3's ``load`` allows."""

import numpy as np
import pytest

from sb3_hmp import HMP
from tests.float32 import assert_float32_close


def test_load_without_env_predicts_like_the_saved_model(tmp_path):
    model = HMP("MlpPolicy", "Pendulum-v1", learning_starts=50, policy_kwargs=dict(components="NC2"), seed=0)
    model.learn(100)
    observations = np.random.default_rng(1).uniform(-1.0, 1.0, size=(6, 3)).astype(np.float32)
    expected_actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "hmp")
    loaded = HMP.load(tmp_path / "hmp")
    assert loaded.get_env() is None
    actions, _ = loaded.predict(observations, deterministic=True)
    assert_float32_close(actions, expected_actions)


@pytest.mark.parametrize("policy_kwargs", [None, dict(components="NC2")])
def test_constructor_without_env_defers_the_networks(policy_kwargs):
    model = HMP("MlpPolicy", None, learning_starts=50, policy_kwargs=policy_kwargs, _init_setup_model=False)
    assert model.learning_starts == 50
    assert not hasattr(model, "policy")
