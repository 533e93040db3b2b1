"""HOOF-TNPG on sb3-contrib's TRPO: natural-gradient steps whose (gamma, lambda, KL step size) HOOF picks every update."""

import copy
from functools import partial
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import TRPO
from sb3_contrib.common.utils import conjugate_gradient_solver
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import explained_variance, obs_as_tensor
from torch.nn import functional as F
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from sb3_hmp.hoof.gamma_lambda_advantages import gamma_lambda_advantages
from sb3_hmp.hoof.gamma_lambda_policy import GammaLambdaActorCriticPolicy
from sb3_hmp.hoof.hoof_a2c import check_hoof_env, summed_kl
from sb3_hmp.hoof.hoof_rollout_buffer import HOOFRolloutBuffer
from sb3_hmp.hoof.raw_reward_recorder import with_raw_reward_recorder
from sb3_hmp.hoof.weighted_importance_sampling import (
    effective_sample_size,
    min_max_normalize,
    sum_per_trajectory,
    trajectory_ids,
    weighted_importance_sampling,
)

SelfHOOF_TRPO = TypeVar("SelfHOOF_TRPO", bound="HOOF_TRPO")


class HOOF_TRPO(TRPO):
    """
    HOOF-TNPG: Hyperparameter Optimisation On the Fly for the truncated natural policy gradient.

    Paper: Paul, Kurin and Whiteson, "Fast Efficient Hyperparameter Tuning for Policy Gradient Methods", NeurIPS 2019.
    Original implementation (TensorFlow, OpenAI Baselines): https://github.com/supratikp/HOOF

    At every update, ``n_gamma_lambda_candidates`` pairs (gamma, lambda) are drawn uniformly from ``gamma_range`` and
    ``lambda_range``. Each gives GAE advantages from the (gamma, lambda)-conditioned critic and a natural-gradient
    direction ``s = F^-1 g`` (conjugate gradient, sb3-contrib's solver and Fisher-vector product); each of
    ``n_target_kl_candidates`` step sizes delta drawn from ``target_kl_range`` gives the full step
    ``theta + sqrt(2 delta / s^T F s) s``, without line search. The candidate with the highest weighted-importance-sampling
    estimate of the batch's (undiscounted, min-max normalised) episode-piece returns is kept. The critic is then
    regressed on the TD(lambda) targets of all candidate pairs.

    The KL here is summed over action dimensions (as in Baselines), while sb3-contrib's TRPO averages it over them, so
    delta is comparable with the paper's range, and TRPO's ``target_kl`` equals ``delta / action_dim``.

    :param policy: The policy model to use (MlpPolicy, or a subclass of ``GammaLambdaActorCriticPolicy``)
    :param env: The environment to learn from (if registered in Gym, can be str); None only with
        ``_init_setup_model=False``, as ``load`` does when it is given no env
    :param learning_rate: The learning rate of the critic's optimizer (Adam)
    :param n_steps: The number of steps to run for each environment per update
    :param batch_size: critic minibatch size per (gamma, lambda) candidate (the minibatch holds that many samples for
        each candidate)
    :param cg_max_steps: maximum number of conjugate-gradient iterations
    :param cg_damping: damping of the Fisher-vector product
    :param n_critic_updates: critic epochs per update
    :param gamma: discount the critic is conditioned on before the first update (SB3's rollout bookkeeping only)
    :param gae_lambda: GAE parameter the critic is conditioned on before the first update
    :param normalize_advantage: Whether to standardise each candidate's advantages
    :param sub_sampling_factor: compute Fisher-vector products on every ``sub_sampling_factor``-th sample
    :param gamma_range: (low, high) of the uniform discount candidates
    :param lambda_range: (low, high) of the uniform GAE-parameter candidates
    :param target_kl_range: (low, high) of the uniform KL step-size candidates
    :param n_gamma_lambda_candidates: (gamma, lambda) pairs per update; each costs a gradient and a CG solve
    :param n_target_kl_candidates: step sizes per pair; each costs one policy forward pass over the batch
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators (also draws the candidates)
    :param device: Device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": GammaLambdaActorCriticPolicy}
    policy: GammaLambdaActorCriticPolicy
    rollout_buffer: HOOFRolloutBuffer

    def __init__(
        self,
        policy: str | type[GammaLambdaActorCriticPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-3,
        n_steps: int = 1024,
        batch_size: int = 64,
        cg_max_steps: int = 10,
        cg_damping: float = 0.1,
        n_critic_updates: int = 5,
        gamma: float = 0.99,
        gae_lambda: float = 0.98,
        normalize_advantage: bool = True,
        sub_sampling_factor: int = 5,
        gamma_range: tuple[float, float] = (0.85, 1.0),
        lambda_range: tuple[float, float] = (0.85, 1.0),
        target_kl_range: tuple[float, float] = (0.001, 0.1),
        n_gamma_lambda_candidates: int = 50,
        n_target_kl_candidates: int = 50,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        check_hoof_trpo_settings(
            gamma_range=gamma_range,
            lambda_range=lambda_range,
            target_kl_range=target_kl_range,
            n_gamma_lambda_candidates=n_gamma_lambda_candidates,
            n_target_kl_candidates=n_target_kl_candidates,
            sub_sampling_factor=sub_sampling_factor,
        )
        if isinstance(policy, type) and not issubclass(policy, GammaLambdaActorCriticPolicy):
            raise ValueError(f"HOOF_TRPO needs a GammaLambdaActorCriticPolicy (or 'MlpPolicy'), got {policy.__name__}.")
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("gamma_lambda", (gamma, gae_lambda))
        super().__init__(
            policy,
            # SB3 annotates env without None, although its own load() passes None.
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            gamma=gamma,
            cg_max_steps=cg_max_steps,
            cg_damping=cg_damping,
            n_critic_updates=n_critic_updates,
            gae_lambda=gae_lambda,
            use_sde=False,
            rollout_buffer_class=HOOFRolloutBuffer,
            normalize_advantage=normalize_advantage,
            sub_sampling_factor=sub_sampling_factor,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        check_hoof_env(self, env, _init_setup_model)
        self.gamma_range = (float(gamma_range[0]), float(gamma_range[1]))
        self.lambda_range = (float(lambda_range[0]), float(lambda_range[1]))
        self.target_kl_range = (float(target_kl_range[0]), float(target_kl_range[1]))
        self.n_gamma_lambda_candidates = n_gamma_lambda_candidates
        self.n_target_kl_candidates = n_target_kl_candidates
        self.hyperparameter_history: list[dict[str, float]] = []
        if _init_setup_model:
            self._setup_model()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "hyperparameter_history"]

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        return super()._init_callback(with_raw_reward_recorder(callback), progress_bar)

    def _candidate_advantages(
        self, observations: th.Tensor, gammas: np.ndarray, gae_lambdas: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """
        :return: advantages and critic values, both ``[K, n_steps, n_envs]``
        """
        buffer = self.rollout_buffer
        n_steps, n_envs = buffer.buffer_size, buffer.n_envs
        last_observations = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
        truncation_keys = sorted(buffer.terminal_observations)
        terminal_observations = (
            obs_as_tensor(np.stack([buffer.terminal_observations[key] for key in truncation_keys]), self.device)
            if truncation_keys
            else None
        )
        rewards = np.repeat(buffer.raw_rewards[None], len(gammas), axis=0)
        values = np.zeros_like(rewards)
        last_values = np.zeros((len(gammas), n_envs))
        with th.no_grad():
            value_features = self.policy._value_features(observations)
            last_features = self.policy._value_features(last_observations)
            terminal_features = None if terminal_observations is None else self.policy._value_features(terminal_observations)
            for index, (gamma, gae_lambda) in enumerate(zip(gammas, gae_lambdas, strict=True)):
                pair = th.tensor([gamma, gae_lambda], dtype=th.float32)
                values[index] = self.policy.conditioned_values(value_features, pair).cpu().numpy().reshape(n_steps, n_envs)
                last_values[index] = self.policy.conditioned_values(last_features, pair).cpu().numpy().flatten()
                if terminal_features is not None:
                    terminal_values = self.policy.conditioned_values(terminal_features, pair).cpu().numpy().flatten()
                    for (step, env_index), terminal_value in zip(truncation_keys, terminal_values, strict=True):
                        rewards[index, step, env_index] += gamma * terminal_value
        advantages = gamma_lambda_advantages(rewards, values, last_values, buffer.next_episode_starts(), gammas, gae_lambdas)
        return advantages, values

    def train(self) -> None:
        """
        One HOOF-TNPG update: natural-gradient candidates over (gamma, lambda, delta), WIS selection, critic regression.
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        buffer = self.rollout_buffer
        n_steps, n_envs = buffer.buffer_size, buffer.n_envs
        n_samples = n_steps * n_envs
        observations = th.as_tensor(buffer.observations.reshape(n_samples, *buffer.obs_shape), device=self.device)
        actions = th.as_tensor(buffer.actions.reshape(n_samples, buffer.action_dim), device=self.device)
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.long().flatten()
        ids, n_trajectories = trajectory_ids(buffer.episode_starts, split_at_episode_starts=True)
        piece_returns = sum_per_trajectory(min_max_normalize(buffer.raw_rewards), ids, n_trajectories)

        gammas = np.random.uniform(*self.gamma_range, size=self.n_gamma_lambda_candidates)
        gae_lambdas = np.random.uniform(*self.lambda_range, size=self.n_gamma_lambda_candidates)
        target_kls = np.random.uniform(*self.target_kl_range, size=self.n_target_kl_candidates)
        advantages, values = self._candidate_advantages(observations, gammas, gae_lambdas)
        returns = advantages + values

        fisher_observations = observations[:: self.sub_sampling_factor]
        with th.no_grad():
            old_distribution = copy.copy(self.policy.get_distribution(observations))
            old_log_prob = old_distribution.log_prob(actions)
            old_fisher_distribution = copy.copy(self.policy.get_distribution(fisher_observations))
        log_prob = self.policy.get_distribution(observations).log_prob(actions)
        kl_div = summed_kl(old_fisher_distribution, self.policy.get_distribution(fisher_observations)).mean()

        self.policy.optimizer.zero_grad()
        candidate_advantages = th.as_tensor(advantages.reshape(len(gammas), n_samples), dtype=th.float32, device=self.device)
        if self.normalize_advantage:
            candidate_advantages = (candidate_advantages - candidate_advantages.mean(dim=1, keepdim=True)) / (
                candidate_advantages.std(dim=1, keepdim=True) + 1e-8
            )
        ratio = th.exp(log_prob - old_log_prob)
        actor_params, first_gradient, grad_kl, _ = self._compute_actor_grad(kl_div, (candidate_advantages[0] * ratio).mean())
        hessian_vector_product = partial(self.hessian_vector_product, actor_params, grad_kl)
        initial_actor = parameters_to_vector(actor_params).detach().clone()

        log_weights, kls, steps = [], [], []
        for index in range(len(gammas)):
            if index == 0:
                gradient = first_gradient
            else:
                objective = (candidate_advantages[index] * ratio).mean()
                gradient = th.cat([grad.reshape(-1) for grad in th.autograd.grad(objective, actor_params, retain_graph=True)])
            direction = conjugate_gradient_solver(hessian_vector_product, gradient, max_iter=self.cg_max_steps)
            curvature = float(th.dot(direction, hessian_vector_product(direction)))
            with th.no_grad():
                for target_kl in target_kls:
                    step = float(np.sqrt(2.0 * target_kl / max(curvature, 1e-12))) * direction
                    vector_to_parameters(initial_actor + step, actor_params)
                    distribution = self.policy.get_distribution(observations)
                    log_ratio = (distribution.log_prob(actions) - old_log_prob).cpu().numpy().reshape(n_steps, n_envs)
                    log_weights.append(sum_per_trajectory(log_ratio, ids, n_trajectories))
                    kls.append(float(summed_kl(old_distribution, distribution).mean()))
                    steps.append(step)
        all_log_weights = np.stack(log_weights)
        estimates = weighted_importance_sampling(all_log_weights, piece_returns)
        best = int(np.argmax(estimates))
        best_pair, best_kl_index = divmod(best, len(target_kls))
        with th.no_grad():
            vector_to_parameters((initial_actor + steps[best]).clone(), actor_params)

        value_losses = self._fit_critic(observations, returns, gammas, gae_lambdas, actor_params)
        chosen_pair = (float(gammas[best_pair]), float(gae_lambdas[best_pair]))
        self.policy.gamma_lambda.copy_(th.tensor(chosen_pair))
        self._n_updates += 1

        chosen = {
            "timesteps": float(self.num_timesteps),
            "gamma": chosen_pair[0],
            "gae_lambda": chosen_pair[1],
            "target_kl": float(target_kls[best_kl_index]),
            "kl": kls[best],
            "wis_return": float(estimates[best]),
            "effective_sample_size": float(effective_sample_size(all_log_weights[best])),
        }
        self.hyperparameter_history.append(chosen)
        for key, value in chosen.items():
            if key != "timesteps":
                self.logger.record(f"hoof/{key}", value)
        self.logger.record("train/value_loss", float(np.mean(value_losses)))
        self.logger.record("train/kl_divergence_loss", kls[best])
        self.logger.record(
            "train/explained_variance", explained_variance(values[best_pair].flatten(), returns[best_pair].flatten())
        )
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def _fit_critic(
        self,
        observations: th.Tensor,
        returns: np.ndarray,
        gammas: np.ndarray,
        gae_lambdas: np.ndarray,
        actor_params: list[th.nn.Parameter],
    ) -> list[float]:
        """
        Regress ``V(s; gamma_k, lambda_k)`` on every candidate's TD(lambda) targets at once.

        :return: minibatch losses
        """
        n_candidates, n_samples = len(gammas), observations.shape[0]
        with th.no_grad():
            value_features = self.policy._value_features(observations)
        features = value_features.repeat(n_candidates, 1)
        pairs = th.as_tensor(np.repeat(np.stack([gammas, gae_lambdas], axis=1), n_samples, axis=0), dtype=th.float32)
        targets = th.as_tensor(returns.reshape(-1), dtype=th.float32, device=self.device)
        minibatch_size = self.batch_size * n_candidates
        losses = []
        for _ in range(self.n_critic_updates):
            order = th.randperm(len(targets))
            for start in range(0, len(targets), minibatch_size):
                indices = order[start : start + minibatch_size]
                predictions = self.policy.conditioned_values(features[indices], pairs[indices].to(self.device)).flatten()
                value_loss = F.mse_loss(predictions, targets[indices])
                losses.append(value_loss.item())
                self.policy.optimizer.zero_grad()
                value_loss.backward()
                # The actor moved by the natural step only.
                for param in actor_params:
                    param.grad = None
                self.policy.optimizer.step()
        return losses

    def learn(
        self: SelfHOOF_TRPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "HOOF_TRPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfHOOF_TRPO:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


def _check_range(name: str, value: tuple[float, float], low: float, high: float) -> None:
    if len(value) != 2 or not low <= value[0] <= value[1] <= high:
        raise ValueError(f"{name} must be (low, high) with {low} <= low <= high <= {high}, got {value!r}.")


def check_hoof_trpo_settings(
    gamma_range: tuple[float, float],
    lambda_range: tuple[float, float],
    target_kl_range: tuple[float, float],
    n_gamma_lambda_candidates: int,
    n_target_kl_candidates: int,
    sub_sampling_factor: int,
) -> None:
    """
    Reject invalid HOOF-TNPG search settings before any network is built.

    :param gamma_range: within [0, 1]
    :param lambda_range: within [0, 1]
    :param target_kl_range: positive
    :param n_gamma_lambda_candidates: positive integer
    :param n_target_kl_candidates: positive integer
    :param sub_sampling_factor: positive integer
    """
    _check_range("gamma_range", gamma_range, 0.0, 1.0)
    _check_range("lambda_range", lambda_range, 0.0, 1.0)
    _check_range("target_kl_range", target_kl_range, 1e-12, float("inf"))
    for name, count in (
        ("n_gamma_lambda_candidates", n_gamma_lambda_candidates),
        ("n_target_kl_candidates", n_target_kl_candidates),
        ("sub_sampling_factor", sub_sampling_factor),
    ):
        if not isinstance(count, int) or count < 1:
            raise ValueError(f"{name} must be a positive integer, got {count!r}.")
