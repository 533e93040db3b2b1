"""
The training run of the checkpoint tests, importable and runnable as a subprocess that the tests kill:

    python -m tests.common.checkpoint_worker <save_path> <total_timesteps>
"""

import sys

import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_hmp import HMP
from sb3_hmp.common.checkpoints import CrashSafeCheckpoint

EPISODE_STEPS = 50  # checkpoints every episode, so every one is a boundary where resumes are exact
SAVE_FREQ = EPISODE_STEPS
COMPONENTS = [{"type": family, "net_arch": [16]} for family in ("gaussian", "kumaraswamy", "categorical", "discrete_gaussian")]


def make_env(n_envs: int = 1) -> VecEnv:
    return make_vec_env("Pendulum-v1", n_envs=n_envs, env_kwargs=dict(max_episode_steps=EPISODE_STEPS))


def make_model(env: VecEnv, normalize: bool = False) -> HMP:
    return HMP(
        "MlpPolicy",
        VecNormalize(env) if normalize else env,
        learning_starts=30,
        batch_size=4,
        sequence_length=4,
        n_action_samples=4,
        buffer_size=2000,
        seed=0,
        policy_kwargs=dict(components=COMPONENTS, selector_net_arch=[8], critic_net_arch=[16]),
        # The killed worker's learn(100_000) would compile under compile="auto", and the short runs it is compared
        # with would not: compiled kernels round (and draw samples) otherwise, so no exact match could hold.
        compile=False,
    )


if __name__ == "__main__":
    th.set_num_threads(1)
    save_path, total_timesteps = sys.argv[1], int(sys.argv[2])
    make_model(make_env()).learn(total_timesteps, callback=CrashSafeCheckpoint(SAVE_FREQ, save_path, keep_last=3))
