"""
rl-zoo3's ``ExperimentManager`` with evaluations that replay the same episodes: every evaluation resets the eval env
from the run's seed, so that an evaluation curve moves with the policy alone, and two learners run at one seed are
scored on the same goals (Metaworld) or initial states (the Control Suite, ANYmal).
"""

from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn


class SeededResets(VecEnvWrapper):
    """
    Seed every explicit ``reset()`` with ``reset_seed`` (env ``i`` gets ``reset_seed + i``, as ``VecEnv.seed`` does).
    SB3's ``evaluate_policy`` calls ``reset()`` once per evaluation and lets the episodes after the first start by
    auto-reset, which continues each env's own RNG: every evaluation then holds the same sequence of episodes.

    :param venv: The environments.
    :param reset_seed: The seed of every reset; None leaves the seeds to the wrapped env (a training env, wrapped only so
        that SB3's ``EvalCallback`` sees both envs of one type).
    """

    def __init__(self, venv: VecEnv, reset_seed: int | None) -> None:
        super().__init__(venv)
        self.reset_seed = reset_seed

    def reset(self) -> VecEnvObs:
        if self.reset_seed is not None:
            self.venv.seed(self.reset_seed)
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()


class FixedEvaluationExperimentManager(ExperimentManager):
    """``ExperimentManager`` whose eval env starts every evaluation from the run's seed (``SeededResets``)."""

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """
        :param n_envs: Number of environments.
        :param eval_env: Whether the envs are for evaluation (then each evaluation replays the same episodes).
        :param no_log: No monitor files (hyperparameter optimization).
        :return: rl-zoo3's vectorized environment, wrapped in ``SeededResets``.
        """
        env = super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        return SeededResets(env, self.seed if eval_env else None)
