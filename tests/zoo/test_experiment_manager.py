"""Every evaluation of a zoo run replays the same episodes: the eval env is reset from the run's seed each time."""

import argparse
import warnings

import numpy as np
import rl_zoo3.train
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_hmp import train
from sb3_hmp.zoo.experiment_manager import FixedEvaluationExperimentManager, SeededResets


def _first_two_episode_starts(env: SeededResets) -> np.ndarray:
    # Pendulum ends by truncation after 200 steps; the observation returned then starts the auto-reset episode.
    first = env.reset()
    for _ in range(200):
        observation = env.step(np.zeros((env.num_envs, 1), np.float32))[0]
    return np.stack([first, observation])


def test_seeded_resets_start_every_reset_on_the_same_episodes():
    env = SeededResets(make_vec_env("Pendulum-v1", n_envs=2, seed=0), reset_seed=7)
    starts = _first_two_episode_starts(env)
    assert not np.array_equal(starts[0, 0], starts[0, 1])  # env i gets seed 7 + i
    assert not np.array_equal(starts[0], starts[1])  # the auto-reset continues each env's RNG
    np.testing.assert_array_equal(_first_two_episode_starts(env), starts)
    unseeded = SeededResets(make_vec_env("Pendulum-v1", n_envs=1, seed=0), reset_seed=None)
    assert not np.array_equal(_first_two_episode_starts(unseeded), _first_two_episode_starts(unseeded))


def test_the_zoo_eval_callback_scores_every_evaluation_on_the_same_episodes(tmp_path):
    manager = FixedEvaluationExperimentManager(
        argparse.Namespace(), "sac", "Pendulum-v1", str(tmp_path), seed=5, n_timesteps=100, eval_freq=50, n_eval_episodes=3
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # EvalCallback warns when the two envs differ in type
        model = manager.setup_experiment()[0]
        (callback,) = [callback for callback in manager.callbacks if isinstance(callback, EvalCallback)]
        callback.init_callback(model)
    eval_env = callback.eval_env
    assert isinstance(eval_env, SeededResets) and eval_env.reset_seed == 5
    # A fixed deterministic policy on Pendulum: its returns differ only through the episodes' initial states.
    returns = [evaluate_policy(model, eval_env, 3, return_episode_rewards=True)[0] for _ in range(2)]
    assert returns[0] == returns[1]
    unseeded = [evaluate_policy(model, eval_env.venv, 3, return_episode_rewards=True)[0] for _ in range(2)]
    assert unseeded[0] != unseeded[1]


def test_sb3_hmp_train_runs_rl_zoo_with_the_fixed_evaluation_manager(monkeypatch):
    seen = []
    monkeypatch.setattr(rl_zoo3.train, "train", lambda: seen.append(rl_zoo3.train.ExperimentManager))
    monkeypatch.setattr(rl_zoo3.train, "ExperimentManager", rl_zoo3.train.ExperimentManager)
    train.main(["--algo", "sac", "--env", "Pendulum-v1"])
    assert seen == [FixedEvaluationExperimentManager]
