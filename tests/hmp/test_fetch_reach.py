"""HMP learns a goal-conditioned gymnasium-robotics task from Dict observations (MultiInputPolicy)."""

import time

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_hmp import HMP

gymnasium_robotics = pytest.importorskip("gymnasium_robotics")

ENV_ID = "FetchReachDense-v4"
STEPS = 6000
SEED = 0
N_EVAL_EPISODES = 20


def success_rate(model: HMP, normalization: VecNormalize, seed: int = 1000) -> float:
    """Deterministic success rate (``info["is_success"]`` at the end of each 50-step episode) on fixed goals."""
    env = gym.make(ENV_ID)
    successes = 0
    for episode in range(N_EVAL_EPISODES):
        observation, _ = env.reset(seed=seed + episode)
        done, info = False, {}
        while not done:
            action, _ = model.predict(normalization.normalize_obs(observation), deterministic=True)
            observation, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes += bool(info["is_success"])
    env.close()
    return successes / N_EVAL_EPISODES


@pytest.mark.slow
def test_success_rate_rises_on_fetch_reach_dense():
    # 6000 env steps (120 episodes), one gradient step each: 0.0 -> 0.45 with seed 0, about 8 minutes on a busy 2-core
    # CPU. The positions are in metres around 1 m, so observations are normalized (as HER baselines do for Fetch).
    gym.register_envs(gymnasium_robotics)
    env = VecNormalize(make_vec_env(ENV_ID, seed=SEED), norm_obs_keys=["observation", "achieved_goal", "desired_goal"])
    model = HMP(
        "MultiInputPolicy",
        env,
        learning_starts=500,
        batch_size=16,
        sequence_length=5,
        n_action_samples=10,
        # The cadence the README's figures were measured at (the class default is 2).
        gradient_steps=1,
        buffer_size=50_000,
        seed=SEED,
        policy_kwargs=dict(net_arch=[64, 64]),
    )
    before = success_rate(model, env)
    start = time.perf_counter()
    model.learn(STEPS)
    seconds = time.perf_counter() - start
    after = success_rate(model, env)
    print(f"{ENV_ID}: success {before:.2f} -> {after:.2f} in {STEPS} steps ({seconds:.0f} s), seed {SEED}")
    assert before <= 0.1
    assert after >= 0.3, f"success rate {after} after {STEPS} steps"
    assert np.isfinite(model.replay_buffer.behaviour_log_probs[: model.replay_buffer.pos]).all()
