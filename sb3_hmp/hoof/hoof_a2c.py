"""HOOF-A2C: A2C whose learning rate (and optionally entropy coefficient) is re-chosen at every update by HOOF."""

import copy
from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import A2C
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import Distribution, kl_divergence
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import obs_as_tensor
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from sb3_hmp.hoof.hoof_rollout_buffer import HOOFRolloutBuffer
from sb3_hmp.hoof.raw_reward_recorder import with_raw_reward_recorder
from sb3_hmp.hoof.weighted_importance_sampling import (
    effective_sample_size,
    min_max_normalize,
    sum_per_trajectory,
    trajectory_ids,
    weighted_importance_sampling,
)

SelfHOOF_A2C = TypeVar("SelfHOOF_A2C", bound="HOOF_A2C")


def summed_kl(old_distribution: Distribution, new_distribution: Distribution) -> th.Tensor:
    """
    ``KL(old || new)`` per state, summed over action dimensions (SB3's ``kl_divergence`` is per dimension for Gaussians).

    :param old_distribution: distribution of the policy that collected the batch
    :param new_distribution: distribution of the candidate policy
    :return: ``[batch]``
    """
    kl = kl_divergence(old_distribution, new_distribution)
    return kl.sum(dim=-1) if kl.dim() > 1 else kl


def clone_optimizer_state(state_dict: dict[str, Any]) -> dict[str, Any]:
    """
    Copy of an optimizer ``state_dict`` that later steps cannot modify.

    ``Optimizer.load_state_dict`` keeps the given tensors when dtype and device match, and ``step()`` updates them in
    place, so a saved state must be cloned before it is loaded; cloning tensors is much cheaper than ``copy.deepcopy``.

    :param state_dict: ``optimizer.state_dict()``
    :return: the same structure with every state tensor cloned
    """
    return {
        "state": {
            index: {
                key: value.clone() if isinstance(value, th.Tensor) else copy.deepcopy(value) for key, value in slot.items()
            }
            for index, slot in state_dict["state"].items()
        },
        "param_groups": copy.deepcopy(state_dict["param_groups"]),
    }


class HOOF_A2C(A2C):
    """
    HOOF-A2C: Hyperparameter Optimisation On the Fly for A2C.

    Paper: Paul, Kurin and Whiteson, "Fast Efficient Hyperparameter Tuning for Policy Gradient Methods", NeurIPS 2019.
    Original implementation (TensorFlow, OpenAI Baselines): https://github.com/supratikp/HOOF

    At every update the optimizer takes one A2C step at learning rate 1 from ``theta_0``; because the step of RMSProp,
    Adam or SGD is linear in the learning rate, ``theta_0 + alpha * (theta_1 - theta_0)`` is the step at rate ``alpha``.
    ``n_lr_candidates`` rates drawn uniformly in ``(0, lr_upper_bound)`` are scored by weighted importance sampling of the
    batch's (undiscounted, min-max normalised, critic-bootstrapped) segment returns; the best candidate whose
    ``KL(pi_old || pi_new) < max_kl`` is kept. The upper bound grows by ``bound_adaptation_factor`` when no candidate
    breaks the KL limit and shrinks by it when more than ``max_rejection_fraction`` do.

    Defaults follow the original's Baselines A2C where SB3's differ: ``ent_coef=0.01`` and TF-style RMSProp
    (``RMSpropTFLike``, alpha 0.99, eps 1e-5). There is no ``learning_rate`` argument: HOOF chooses it.

    :param policy: The policy model to use (MlpPolicy, ...); Gaussian or categorical actions, no gSDE
    :param env: The environment to learn from (if registered in Gym, can be str); None only with
        ``_init_setup_model=False``, as ``load`` does when it is given no env
    :param n_steps: The number of steps to run for each environment per update; each environment's segment is one
        WIS trajectory
    :param gamma: Discount factor
    :param gae_lambda: Factor for trade-off of bias vs variance for Generalized Advantage Estimator
    :param ent_coef: Entropy coefficient (used when ``ent_coef_upper_bound`` is None)
    :param vf_coef: Value function coefficient for the loss calculation
    :param max_grad_norm: The maximum value for the gradient clipping
    :param normalize_advantage: Whether to normalize or not the advantage
    :param lr_upper_bound: initial upper bound of the learning-rate search range
    :param n_lr_candidates: learning rates drawn per update
    :param ent_coef_upper_bound: if set, also draw entropy coefficients uniformly in ``(0, ent_coef_upper_bound)``;
        each costs one extra gradient computation
    :param n_ent_coef_candidates: entropy coefficients drawn per update (when searched)
    :param max_kl: KL limit on ``KL(pi_old || pi_new)`` averaged over the batch states; None disables the constraint
        (and the bound adaptation)
    :param bound_adaptation_factor: factor by which the learning-rate upper bound grows or shrinks
    :param max_rejection_fraction: shrink the upper bound when more than this fraction of candidates break the KL limit
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators (also draws the candidates)
    :param device: Device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    rollout_buffer: HOOFRolloutBuffer

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: GymEnv | str | None,
        n_steps: int = 5,
        gamma: float = 0.99,
        gae_lambda: float = 1.0,
        ent_coef: float = 0.01,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        normalize_advantage: bool = False,
        lr_upper_bound: float = 0.01,
        n_lr_candidates: int = 100,
        ent_coef_upper_bound: float | None = None,
        n_ent_coef_candidates: int = 50,
        max_kl: float | None = 0.03,
        bound_adaptation_factor: float = 1.25,
        max_rejection_fraction: float = 0.8,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        check_hoof_a2c_settings(
            lr_upper_bound=lr_upper_bound,
            n_lr_candidates=n_lr_candidates,
            ent_coef_upper_bound=ent_coef_upper_bound,
            n_ent_coef_candidates=n_ent_coef_candidates,
            max_kl=max_kl,
            bound_adaptation_factor=bound_adaptation_factor,
            max_rejection_fraction=max_rejection_fraction,
        )
        policy_kwargs = dict(policy_kwargs or {})
        if "optimizer_class" not in policy_kwargs:
            # Baselines' TF RMSProp (eps inside the square root, accumulator starting at 1), as in the original.
            policy_kwargs["optimizer_class"] = RMSpropTFLike
            policy_kwargs["optimizer_kwargs"] = dict(alpha=0.99, eps=1e-5, weight_decay=0)
        super().__init__(
            policy,
            # SB3 annotates env without None, although its own load() passes None.
            env,  # type: ignore[arg-type]
            # The optimizer always takes the unit step; HOOF rescales it by the chosen rate.
            learning_rate=1.0,
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=False,
            rollout_buffer_class=HOOFRolloutBuffer,
            normalize_advantage=normalize_advantage,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        check_hoof_env(self, env, _init_setup_model)
        self.lr_upper_bound = lr_upper_bound
        self.n_lr_candidates = n_lr_candidates
        self.ent_coef_upper_bound = ent_coef_upper_bound
        self.n_ent_coef_candidates = n_ent_coef_candidates
        self.max_kl = max_kl
        self.bound_adaptation_factor = bound_adaptation_factor
        self.max_rejection_fraction = max_rejection_fraction
        self.hyperparameter_history: list[dict[str, float]] = []
        if _init_setup_model:
            self._setup_model()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "hyperparameter_history"]

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        return super()._init_callback(with_raw_reward_recorder(callback), progress_bar)

    def _entropy_candidates(self) -> np.ndarray:
        if self.ent_coef_upper_bound is None:
            return np.array([self.ent_coef])
        return self.ent_coef_upper_bound * np.random.random(self.n_ent_coef_candidates)

    def train(self) -> None:
        """
        One HOOF update: a unit A2C step per entropy coefficient, then a WIS-scored line search over the learning rate.
        """
        buffer = self.rollout_buffer
        n_steps, n_envs = buffer.buffer_size, buffer.n_envs
        # Read step-major copies before RolloutBuffer.get() flattens and permutes the buffer in place.
        observations = obs_as_tensor(buffer.observations.reshape(n_steps * n_envs, *buffer.obs_shape).copy(), self.device)
        actions = th.as_tensor(buffer.actions.reshape(n_steps * n_envs, buffer.action_dim).copy(), device=self.device)
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.long().flatten()
        ids, n_trajectories = trajectory_ids(buffer.episode_starts, split_at_episode_starts=False)
        segment_returns = sum_per_trajectory(min_max_normalize(buffer.segment_rewards()), ids, n_trajectories)

        with th.no_grad():
            # The policy returns its one distribution object, updated in place: keep a copy of the old one.
            old_distribution = copy.copy(self.policy.get_distribution(observations))
            old_log_prob = old_distribution.log_prob(actions)
        parameters = list(self.policy.parameters())
        initial_parameters = parameters_to_vector(parameters).detach().clone()
        entropy_coefficients = self._entropy_candidates()
        searching_entropy = len(entropy_coefficients) > 1
        initial_optimizer_state = clone_optimizer_state(self.policy.optimizer.state_dict()) if searching_entropy else None
        user_ent_coef, n_updates = self.ent_coef, self._n_updates

        unit_steps, optimizer_states = [], []
        for index, ent_coef in enumerate(entropy_coefficients):
            if index > 0:
                assert initial_optimizer_state is not None
                vector_to_parameters(initial_parameters.clone(), parameters)
                self.policy.optimizer.load_state_dict(clone_optimizer_state(initial_optimizer_state))
            self.ent_coef = float(ent_coef)
            super().train()
            unit_steps.append(parameters_to_vector(parameters).detach() - initial_parameters)
            if searching_entropy:
                optimizer_states.append(clone_optimizer_state(self.policy.optimizer.state_dict()))
        self.ent_coef, self._n_updates = user_ent_coef, n_updates + 1

        learning_rates = np.sort(self.lr_upper_bound * np.random.random(self.n_lr_candidates))
        log_ratios, kls = [], []
        with th.no_grad():
            for unit_step in unit_steps:
                for learning_rate in learning_rates:
                    vector_to_parameters(initial_parameters + float(learning_rate) * unit_step, parameters)
                    distribution = self.policy.get_distribution(observations)
                    log_ratios.append(distribution.log_prob(actions) - old_log_prob)
                    kls.append(summed_kl(old_distribution, distribution).mean())
        # Step-major samples: reshaping to [n_steps, n_envs] recovers each environment's segment.
        log_ratio = th.stack(log_ratios).cpu().numpy().reshape(-1, n_steps, n_envs)
        kl = th.stack(kls).cpu().numpy()
        log_weights = sum_per_trajectory(log_ratio, ids, n_trajectories)
        estimates = weighted_importance_sampling(log_weights, segment_returns)

        feasible = np.ones_like(kl, dtype=bool) if self.max_kl is None else kl < self.max_kl
        # Fallback when every candidate breaks the limit: the smallest rate of the first entropy coefficient.
        best = int(np.argmax(np.where(feasible, estimates, -np.inf))) if feasible.any() else 0
        best_entropy_index, best_lr_index = divmod(best, self.n_lr_candidates)
        chosen_lr = float(learning_rates[best_lr_index])
        chosen_ent_coef = float(entropy_coefficients[best_entropy_index])
        vector_to_parameters(initial_parameters + chosen_lr * unit_steps[best_entropy_index], parameters)
        if searching_entropy:
            self.policy.optimizer.load_state_dict(optimizer_states[best_entropy_index])

        rejection_fraction = float(1.0 - feasible.mean())
        used_upper_bound = self.lr_upper_bound
        if self.max_kl is not None:
            if rejection_fraction == 0.0:
                self.lr_upper_bound *= self.bound_adaptation_factor
            elif rejection_fraction > self.max_rejection_fraction:
                self.lr_upper_bound /= self.bound_adaptation_factor

        chosen = {
            "timesteps": float(self.num_timesteps),
            "learning_rate": chosen_lr,
            "ent_coef": chosen_ent_coef,
            "kl": float(kl[best]),
            "wis_return": float(estimates[best]),
            "effective_sample_size": float(effective_sample_size(log_weights[best])),
            "kl_rejection_fraction": rejection_fraction,
            "lr_upper_bound": used_upper_bound,
        }
        self.hyperparameter_history.append(chosen)
        for key, value in chosen.items():
            if key != "timesteps":
                self.logger.record(f"hoof/{key}", value)
        self.logger.record("train/learning_rate", chosen_lr)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def learn(
        self: SelfHOOF_A2C,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 100,
        tb_log_name: str = "HOOF_A2C",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfHOOF_A2C:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


def check_hoof_env(model: OnPolicyAlgorithm, env: GymEnv | str | None, init_setup_model: bool) -> None:
    """
    Reject spaces HOOF cannot handle, and a missing env when the networks are to be built now.

    With ``env=None`` (``load`` without an env) SB3 sets no spaces in ``__init__``; ``load`` restores the saved ones,
    which were checked when the model was created, before it calls ``_setup_model``.

    :param model: the HOOF algorithm, after ``OnPolicyAlgorithm.__init__``
    :param env: the ``env`` argument given to the constructor
    :param init_setup_model: the ``_init_setup_model`` argument given to the constructor
    """
    name = type(model).__name__
    if env is None:
        if init_setup_model:
            raise ValueError(
                f"{name}: env is None, so there are no spaces to build the networks from. Pass an env, or pass "
                "_init_setup_model=False and set observation_space and action_space before _setup_model() (as load() does)."
            )
        return
    if isinstance(model.observation_space, spaces.Dict):
        raise ValueError(f"{name} does not support Dict observation spaces: flatten them (gymnasium FlattenObservation).")
    if not isinstance(model.action_space, (spaces.Box, spaces.Discrete)):
        raise ValueError(f"{name} supports Box and Discrete action spaces, got {model.action_space}.")


def check_hoof_a2c_settings(
    lr_upper_bound: float,
    n_lr_candidates: int,
    ent_coef_upper_bound: float | None,
    n_ent_coef_candidates: int,
    max_kl: float | None,
    bound_adaptation_factor: float,
    max_rejection_fraction: float,
) -> None:
    """
    Reject invalid HOOF search settings before any network is built.

    :param lr_upper_bound: must be positive
    :param n_lr_candidates: must be a positive integer
    :param ent_coef_upper_bound: None or positive
    :param n_ent_coef_candidates: must be a positive integer
    :param max_kl: None or positive
    :param bound_adaptation_factor: must be greater than 1
    :param max_rejection_fraction: must lie in [0, 1)
    """
    if not lr_upper_bound > 0:
        raise ValueError(f"lr_upper_bound must be positive, got {lr_upper_bound}.")
    for name, count in (("n_lr_candidates", n_lr_candidates), ("n_ent_coef_candidates", n_ent_coef_candidates)):
        if not isinstance(count, int) or count < 1:
            raise ValueError(f"{name} must be a positive integer, got {count!r}.")
    if ent_coef_upper_bound is not None and not ent_coef_upper_bound > 0:
        raise ValueError(f"ent_coef_upper_bound must be positive or None (no entropy search), got {ent_coef_upper_bound}.")
    if max_kl is not None and not max_kl > 0:
        raise ValueError(f"max_kl must be positive or None (no KL constraint), got {max_kl}.")
    if not bound_adaptation_factor > 1:
        raise ValueError(f"bound_adaptation_factor must be greater than 1, got {bound_adaptation_factor}.")
    if not 0 <= max_rejection_fraction < 1:
        raise ValueError(f"max_rejection_fraction must lie in [0, 1), got {max_rejection_fraction}.")
