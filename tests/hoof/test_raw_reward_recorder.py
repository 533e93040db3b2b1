import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_hmp.hoof import HOOF_A2C


def test_raw_rewards_skip_normalisation_and_the_timeout_bootstrap():
    env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=0), norm_obs=False, norm_reward=True)
    model = HOOF_A2C("MlpPolicy", env, n_steps=205, n_lr_candidates=2, seed=0)
    model.learn(410)
    buffer = model.rollout_buffer
    # Pendulum's reward lies in [-16.3, 0]; the buffer's own rewards are rescaled by VecNormalize.
    assert np.all((buffer.raw_rewards <= 0) & (buffer.raw_rewards >= -16.3))
    assert not np.allclose(buffer.rewards, buffer.raw_rewards)
    assert sorted(buffer.terminal_observations) == [(199, 0), (199, 1)]
    assert buffer.truncated.sum() == 2 and buffer.truncated[199].all()
    # SB3 adds gamma * V(terminal_obs) to the (normalised) reward of truncated steps only.
    scale = np.sqrt(env.ret_rms.var + env.epsilon)
    for env_index in range(2):
        terminal = th.as_tensor(buffer.terminal_observations[(199, env_index)][None])
        with th.no_grad():
            terminal_value = model.policy.predict_values(terminal).item()
        bootstrap = buffer.rewards[199, env_index] - buffer.raw_rewards[199, env_index] / scale
        assert abs(bootstrap - 0.99 * terminal_value) < 0.05 * max(1.0, abs(terminal_value))
    np.testing.assert_array_equal(buffer.next_episode_starts()[199], [1.0, 1.0])
    segment = buffer.segment_rewards()
    np.testing.assert_allclose(segment[:-1], buffer.raw_rewards[:-1])
    np.testing.assert_allclose(segment[-1], buffer.raw_rewards[-1] + buffer.last_values, rtol=1e-6)
