"""HMP trains for 2000 steps on one task of each environment family without error."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import sb3_hmp.envs  # noqa: F401  (registers the ids)
from sb3_hmp import HMP

torch.set_num_threads(1)


@pytest.mark.parametrize(
    "env_id",
    [
        "sb3_hmp/dmc-cartpole-swingup-v0",
        "sb3_hmp/anymal-walk-v0",
        "sb3_hmp/metaworld-reach-v3",
        "HalfCheetah-v5",  # float64 observations
    ],
)
def test_hmp_trains_for_2000_steps(env_id):
    env = gym.make(env_id)
    model = HMP(
        "MlpPolicy",
        env,
        learning_starts=200,
        batch_size=16,
        train_freq=8,
        gradient_steps=1,
        n_action_samples=8,
        policy_kwargs=dict(components="NC2", critic_net_arch=[64, 64]),
        seed=0,
    )
    model.learn(total_timesteps=2000)
    assert model.num_timesteps == 2000
    observation, _ = env.reset(seed=1)
    action, _ = model.predict(observation, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    parameters = torch.cat([parameter.detach().flatten() for parameter in model.policy.parameters()])
    assert torch.isfinite(parameters).all(), "training must not produce NaN or inf parameters"
