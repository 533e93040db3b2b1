"""HMP: Hyperparameter Mixture Policies trained with MPO and a Retrace critic, as an SB3 off-policy algorithm."""

import io
import os
import pathlib
from collections import defaultdict
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import HumanOutputFormat
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, Schedule
from stable_baselines3.common.utils import get_parameters_by_name, polyak_update

from sb3_hmp.common.buffers import DictRetraceReplayBuffer, RetraceReplayBuffer, RetraceSequenceSamples
from sb3_hmp.common.mixture import mixture_log_prob
from sb3_hmp.common.model_files import check_model_file
from sb3_hmp.common.mpo_duals import MPODuals
from sb3_hmp.common.mpo_losses import (
    action_penalty_cost,
    component_weight_shares,
    decoupled_mixture_log_probs,
    kl_trust_region_losses,
    masked_mean,
    nonparametric_policy_weights,
    posterior_responsibilities,
    temperature_dual_loss,
    weighted_log_likelihood_loss,
)
from sb3_hmp.common.numerical_guards import all_finite, check_duals, check_finite_tensor, duals_are_valid
from sb3_hmp.common.optimizers import fused_adam_kwargs
from sb3_hmp.common.retrace import retrace_targets
from sb3_hmp.hmp.argument_checks import check_hmp_arguments, check_sb3_arguments, check_spaces
from sb3_hmp.hmp.compiled_losses import StepLosses, compile_pays_off
from sb3_hmp.hmp.component_specs import DEFAULT_INITIAL_MULTIPLIERS
from sb3_hmp.hmp.critic import ActionSetCritic, mean_over_critics
from sb3_hmp.hmp.policies import CnnPolicy, HMPPolicy, MixtureActor, MixtureDistribution, MlpPolicy, MultiInputPolicy

SelfHMP = TypeVar("SelfHMP", bound="HMP")


def _map_observations(function: Any, *observations: PyTorchObs) -> PyTorchObs:
    """Apply ``function`` to observation tensors, or key by key to dicts of them (Dict observation spaces)."""
    if isinstance(observations[0], dict):
        return {key: function(*(part[key] for part in observations)) for key in observations[0]}  # type: ignore[index]
    return function(*observations)


class HMP(OffPolicyAlgorithm):
    """
    Hyperparameter Mixture Policies (HMP).

    Paper: "Strength Through Diversity: Robust Behavior Learning via Mixture Policies", Seyde, Schwarting,
    Gilitschenski, Wulfmeier, Rus, CoRL 2021. No code was published; this implementation follows the paper's
    Algorithm 1 with MPO details from Acme (google-deepmind/acme, ``losses/mpo.py``).

    A state-conditioned selector pi^H(i|s) mixes diverse low-level controllers (Gaussian, Kumaraswamy, Categorical and
    Discrete-Gaussian heads differing in spread, architecture, activation and learning rate). Each gradient step fits
    the critic to Retrace targets over sequences of squashed transitions, runs the sample-based E-step with a
    temperature dual, and a weighted maximum-likelihood M-step with one KL trust region per distribution parameter of
    each component and of the selector.

    Defaults and their sources ("Acme" is Acme's MPO agent and loss, "paper" is the HMP paper, "CPU" marks deviations
    measured on a 2-core laptop-class CPU, see ``docs/performance.md``):

    :param policy: The policy model: ``"MlpPolicy"`` (Box observations), ``"CnnPolicy"`` (image observations, SB3's
        ``NatureCNN``) or ``"MultiInputPolicy"`` (Dict observations, SB3's ``CombinedExtractor``), or an ``HMPPolicy``
        subclass.
    :param env: The environment (a bounded Box action space is required); None only with ``_init_setup_model=False``
        (as ``load`` does).
    :param learning_rate: Policy learning rate, default of components without their own: 2e-4 (paper, alpha_LR^s).
        Can be a schedule; per-component rates follow it proportionally.
    :param buffer_size: Replay size in stored (squashed) transitions: 1e6 (Acme).
    :param learning_starts: Env steps of uniform random actions before learning: 1000 (Acme's min_replay_size).
    :param batch_size: Sequences per gradient step: 32 (CPU; Acme uses 256 transitions, and each sequence here holds
        ``sequence_length`` states).
    :param sequence_length: Length of the Retrace windows: 10 (paper).
    :param n_action_samples: Actions sampled per state for the E-step and V(s): 20 (Acme).
    :param tau: Must stay 1.0: the targets are hard copies every ``target_update_interval`` (critic) and
        ``target_policy_update_interval`` (policy) gradient steps, as in Acme's MPO; kept for the SB3 signature.
    :param gamma: Discount factor: 0.99 (Acme).
    :param train_freq: Update the model every ``train_freq`` steps: 1.
    :param gradient_steps: Gradient steps per rollout: 2, so two per env step (-1: as many as env steps collected).
        Measured on cartpole-swingup: NC2's mean return at 30k env steps over seeds 0-2 is 556, against 294 with one
        step; two steps of half the batch reached 368-383 (docs/results.md, "Cadence").
    :param action_noise: Not supported (the mixture is stochastic, and noise would invalidate the behaviour density).
    :param replay_buffer_class: Replay buffer class: None picks ``RetraceReplayBuffer``, or
        ``DictRetraceReplayBuffer`` for Dict observations (a subclass of either may be given). ``HerReplayBuffer`` is
        refused: its relabelled goals have no behaviour density for Retrace.
    :param replay_buffer_kwargs: Keyword arguments of the buffer.
    :param optimize_memory_usage: Must be False (SB3's argument; the buffer stores next observations apart, because
        a truncated episode's last transition bootstraps from its final observation, which the next episode's reset
        observation would overwrite in the next row).
    :param squash_steps: Env steps squashed into one stored transition: 2 (paper); 1 disables squashing.
    :param target_update_interval: Gradient steps between hard copies of the target critic (and of the target policy,
        unless ``target_policy_update_interval`` is given): 100 (Acme).
    :param target_policy_update_interval: Gradient steps between hard copies of the target policy, which anchors the
        M-step's trust regions, samples the E-step's actions and plays pi in Retrace: None (the critic's period).
        A shorter period lets the policy move further per critic period (Acme's control-suite launcher uses 25).
    :param retrace_lambda: Trace coefficient lambda of Retrace: 0.95 (Acme JAX).
    :param epsilon: KL bound of the E-step (eq. 3): 0.1 (Acme).
    :param epsilon_selector: KL bound of the selector: 5e-3 (ours; the paper's value is not public).
    :param kl_per_action_dim: One trust region (and Lagrange multiplier) per action dimension of every component
        parameter, so that no dimension can take the whole budget: True (Acme's ``per_dim_constraining``). False
        bounds the KL averaged over action dimensions.
    :param epsilon_penalty: KL bound of the action penalty: 1e-3 (Acme).
    :param action_penalty: Penalize continuous samples outside [-1, 1] in the MO-MPO style: True (Acme).
    :param initial_temperature: Initial eta: 10 (Acme).
    :param initial_selector_multiplier: Initial lambda of the selector: 3 (Acme's categorical init_log_alpha).
    :param dual_learning_rate: Adam learning rate of all dual variables: 1e-2 (Acme).
    :param max_grad_norm: Global gradient-norm clip of the policy and critic: 40 (Acme).
    :param stats_window_size: Window size for rollout logging.
    :param tensorboard_log: Log folder for tensorboard.
    :param policy_kwargs: Keyword arguments of ``HMPPolicy``, e.g. ``components``, ``selector``, SB3's ``net_arch``
        and ``activation_fn`` (the components' and the critic's defaults), ``n_critics``.
    :param verbose: Verbosity level: 0 none, 1 training information, 2 debug.
    :param seed: Seed of the pseudo random generators (also draws ``"random:K"`` components).
    :param device: Device (cpu, cuda, ...).
    :param compile: Compile the loss computation of the gradient step, forward and backward, with ``torch.compile``
        (inductor): ``"auto"`` (CPU, measured), ``True`` or ``False``. ``"auto"`` compiles when a ``learn()`` call on a
        CPU runs at least ``AUTO_COMPILE_MIN_TIMESTEPS`` (20k) env steps, long enough for the saved time to repay
        the compilation; shorter runs, and other devices, run eagerly. Where it cannot compile (no C++ compiler for
        inductor's CPU kernels, an unsupported operation), one warning says so and training goes on eagerly, with the
        same results. Measured in docs/performance.md ("Compiled gradient step").
    :param _init_setup_model: Whether or not to build the network at the creation of the instance.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: HMPPolicy
    actor: MixtureActor
    actor_target: MixtureActor
    critic: ActionSetCritic
    critic_target: ActionSetCritic
    replay_buffer: RetraceReplayBuffer

    def __init__(
        self,
        policy: str | type[HMPPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 2e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        batch_size: int = 32,
        sequence_length: int = 10,
        n_action_samples: int = 20,
        tau: float = 1.0,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 2,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        squash_steps: int = 2,
        target_update_interval: int = 100,
        target_policy_update_interval: int | None = None,
        retrace_lambda: float = 0.95,
        epsilon: float = 0.1,
        epsilon_selector: float = 5e-3,
        kl_per_action_dim: bool = True,
        epsilon_penalty: float = 1e-3,
        action_penalty: bool = True,
        initial_temperature: float = 10.0,
        initial_selector_multiplier: float = 3.0,
        dual_learning_rate: float = 1e-2,
        max_grad_norm: float = 40.0,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        compile: bool | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_hmp_arguments(
            action_noise=action_noise,
            compile=compile,
            tau=tau,
            batch_size=batch_size,
            sequence_length=sequence_length,
            n_action_samples=n_action_samples,
            squash_steps=squash_steps,
            target_update_interval=target_update_interval,
            target_policy_update_interval=target_policy_update_interval,
            retrace_lambda=retrace_lambda,
            epsilon=epsilon,
            epsilon_selector=epsilon_selector,
            epsilon_penalty=epsilon_penalty,
            kl_per_action_dim=kl_per_action_dim,
            initial_temperature=initial_temperature,
            initial_selector_multiplier=initial_selector_multiplier,
            dual_learning_rate=dual_learning_rate,
            max_grad_norm=max_grad_norm,
        )
        check_sb3_arguments(
            policy,
            self.policy_aliases,
            env,
            _init_setup_model,
            optimize_memory_usage,
            learning_rate,
            buffer_size,
            learning_starts,
            gamma,
            train_freq,
            gradient_steps,
            action_penalty,
            device,
            policy_kwargs,
            replay_buffer_class,
            replay_buffer_kwargs,
        )
        if env is not None:
            env = maybe_make_env(env, verbose)
            # SB3's own checks are assertions; ours run first and say how to fix the env.
            check_spaces(env.observation_space, env.action_space, policy, self.policy_aliases, policy_kwargs)
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=None,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=None,
            support_multi_env=True,
        )
        self.sequence_length = sequence_length
        self.n_action_samples = n_action_samples
        self.squash_steps = squash_steps
        self.target_update_interval = target_update_interval
        self.target_policy_update_interval = target_policy_update_interval
        self.retrace_lambda = float(retrace_lambda)
        self.epsilon = float(epsilon)
        self.epsilon_selector = float(epsilon_selector)
        self.kl_per_action_dim = kl_per_action_dim
        self.epsilon_penalty = float(epsilon_penalty)
        self.action_penalty = action_penalty
        self.initial_temperature = float(initial_temperature)
        self.initial_selector_multiplier = float(initial_selector_multiplier)
        self.dual_learning_rate = float(dual_learning_rate)
        self.max_grad_norm = float(max_grad_norm)
        self.compile = compile
        self._rollout_selection_counts: np.ndarray | None = None

        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.replay_buffer_class is None:
            dict_observations = isinstance(self.observation_space, spaces.Dict)
            self.replay_buffer_class = DictRetraceReplayBuffer if dict_observations else RetraceReplayBuffer
        if not issubclass(self.replay_buffer_class, RetraceReplayBuffer):
            raise ValueError(
                f"HMP: replay_buffer_class must be RetraceReplayBuffer or a subclass, got {self.replay_buffer_class}. "
                "Retrace needs stored behaviour log-probabilities and sequence sampling."
            )
        self.replay_buffer_kwargs = {"squash_steps": self.squash_steps, "gamma": self.gamma, **self.replay_buffer_kwargs}
        # A copy, so the caller's dict is not changed.
        self.policy_kwargs = {"random_components_seed": self.seed, **self.policy_kwargs}
        super()._setup_model()
        self._create_aliases()
        constraints = self.actor.constraints()
        self.constraint_names = ["selector"] + [name for name, *_ in constraints]
        # Component constraints come in blocks of one multiplier per action dimension (or one, for the mean KL).
        self._dims_per_constraint = self.actor.action_dim if self.kl_per_action_dim else 1
        dims = range(self._dims_per_constraint)
        self.multiplier_names = ["selector"] + [
            name if self._dims_per_constraint == 1 else f"{name}[{dim}]" for name, *_ in constraints for dim in dims
        ]
        initial_multipliers = [self.initial_selector_multiplier] + [
            DEFAULT_INITIAL_MULTIPLIERS[family][parameter] for _, family, parameter, _ in constraints for _ in dims
        ]
        self.constraint_epsilons = th.tensor(
            [self.epsilon_selector] + [epsilon for *_, epsilon in constraints for _ in dims], device=self.device
        )
        self.duals = MPODuals(self.initial_temperature, self.initial_temperature, initial_multipliers).to(self.device)
        self.dual_optimizer = th.optim.Adam(
            self.duals.parameters(), lr=self.dual_learning_rate, **fused_adam_kwargs(th.optim.Adam, None)
        )
        self._rollout_selection_counts = np.zeros(self.actor.n_components)
        # "auto" waits for learn(), which knows how long the run is.
        self._losses_of_step = StepLosses(self._step_losses, self.compile is True)
        components = self.actor.component_names()
        self._log_keys = {
            "lambda": [f"train/lambda/{name}" for name in self.constraint_names],
            "kl_over_epsilon": [f"train/kl_over_epsilon/{name}" for name in self.constraint_names],
            "selector_activation": [f"train/selector_activation/{name}" for name in components],
            "estep_share": [f"train/estep_share/{name}" for name in components],
            "spread": [f"train/spread/{name}" for name in self.actor.spread_names()],
            "selected": [f"rollout/selected_{name}" for name in components],
        }

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.actor_target = self.policy.actor_target
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        # SB3 would give every parameter group the same rate; components keep their own rates, scaled by the schedule.
        current = self.lr_schedule(self._current_progress_remaining)
        self.logger.record("train/learning_rate", current)
        initial = self.lr_schedule(1.0)
        factor = current / initial if initial > 0 else 1.0
        for optimizer in optimizers if isinstance(optimizers, list) else [optimizers]:
            for group in optimizer.param_groups:
                group["lr"] = group.get("base_lr", initial) * factor

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        action_dim = int(np.prod(self.action_space.shape))  # type: ignore[arg-type]
        if self.num_timesteps < learning_starts:
            unscaled = np.array([self.action_space.sample() for _ in range(n_envs)])
            buffer_actions = self.policy.scale_action(unscaled).astype(np.float32)
            # Uniform on [-1, 1]^D in the normalized space where all densities are computed.
            log_probs = np.full(n_envs, -action_dim * np.log(2.0), dtype=np.float32)
        else:
            obs_tensor, _ = self.policy.obs_to_tensor(self._last_obs)  # type: ignore[arg-type]
            actions, log_prob_tensor, chosen = self.policy.act_with_log_prob(obs_tensor)
            buffer_actions = actions.cpu().numpy().reshape(n_envs, action_dim)
            log_probs = log_prob_tensor.cpu().numpy()
            assert self._rollout_selection_counts is not None
            self._rollout_selection_counts += np.bincount(chosen.cpu().numpy(), minlength=self.actor.n_components)
        self.replay_buffer.pending_behaviour_log_probs = log_probs
        # The mixture acts on flat [n_envs, D] actions; the env (and the box bounds) take the action space's shape.
        action_shape: tuple[int, ...] = self.action_space.shape  # type: ignore[assignment]
        buffer_actions = buffer_actions.reshape((n_envs, *action_shape))
        # The buffer keeps the raw sample (its density is log_probs); env and critic see it clipped to the box.
        env_actions = self.policy.unscale_action(np.clip(buffer_actions, -1.0, 1.0))
        return env_actions, buffer_actions

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, Any]:
        if (reset_num_timesteps or self._last_obs is None) and self.replay_buffer is not None:
            # The envs restart, so half-squashed transitions from before would be glued to a new episode.
            self.replay_buffer.drop_unfinished_transitions()
        setup = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        self._widen_stdout_keys()
        remaining = self._total_timesteps - self.num_timesteps
        if self.compile == "auto" and not self._losses_of_step.tried_compiling and compile_pays_off(remaining, self.device):
            self._losses_of_step = StepLosses(self._step_losses, compile=True)
            if self.verbose >= 1:
                print(
                    f"HMP: compile='auto' compiles the gradient step for this run of {remaining} env steps; the first "
                    "step takes about a minute on a CPU (seconds once inductor's cache holds it). compile=False skips it."
                )
        return setup

    def _widen_stdout_keys(self) -> None:
        # SB3's stdout table truncates keys to 36 characters and refuses two that agree once truncated, as
        # train/kl_over_epsilon/3_discrete_gaussian/mean and .../std do; its error advises a larger max_length.
        # The table indents a key by three spaces in place of its "train/" or "rollout/" tag.
        longest = max(3 + len(key) - key.index("/") - 1 for keys in self._log_keys.values() for key in keys)
        for output_format in self.logger.output_formats:
            if isinstance(output_format, HumanOutputFormat):
                output_format.max_length = max(output_format.max_length, longest)

    def dump_logs(self) -> None:
        assert self._rollout_selection_counts is not None
        total = self._rollout_selection_counts.sum()
        if total > 0:
            for key, count in zip(self._log_keys["selected"], self._rollout_selection_counts, strict=True):
                self.logger.record(key, count / total)
        self._rollout_selection_counts[:] = 0
        super().dump_logs()

    def train(self, gradient_steps: int, batch_size: int = 32) -> None:
        if self.replay_buffer.n_stored() == 0:
            # E.g. right after loading a model without its buffer: the first squashed transitions are still forming.
            return
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        statistics: dict[str, list[th.Tensor]] = defaultdict(list)
        for _ in range(gradient_steps):
            sequences = self.replay_buffer.sample_sequences(batch_size, self.sequence_length, env=self._vec_normalize_env)
            for key, value in self._gradient_step(sequences).items():
                statistics[key].append(value)
            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:
                self._copy_to_target(self.critic, self.critic_target)
            if self._n_updates % (self.target_policy_update_interval or self.target_update_interval) == 0:
                self._copy_to_target(self.actor, self.actor_target)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self._record_statistics(statistics)

    @staticmethod
    def _copy_to_target(online: th.nn.Module, target: th.nn.Module) -> None:
        """Hard copy of one network into its target, with the running statistics of any batch norm layers."""
        polyak_update(online.parameters(), target.parameters(), 1.0)
        polyak_update(get_parameters_by_name(online, ["running_"]), get_parameters_by_name(target, ["running_"]), 1.0)

    def _target_evaluations(
        self, observations: PyTorchObs, actions: th.Tensor, next_observations: PyTorchObs
    ) -> tuple[MixtureDistribution, th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """
        Everything the targets need, with one pass of the target actor over the states and next states together
        (fewer, larger matmuls are faster on CPU), and the target critic's state features once per state.

        :param observations: s_t, shape [B*T, *obs_shape] (per key for Dict observations).
        :param actions: Stored behaviour actions a_t, shape [B*T, D].
        :param next_observations: s'_t, shape [B*T, *obs_shape] (per key).
        :return: The target mixture at s'_t, N samples from it [N, B*T, D], their Q'(s'_t, a_j) [N, B*T],
            log pi'(a_t|s_t) [B*T] and Q'(s_t, a_t) [B*T] (the mean over the ``n_critics`` target critics).
        """
        n_samples, n_states = self.n_action_samples, actions.shape[0]

        def concatenate(first: th.Tensor, second: th.Tensor) -> th.Tensor:
            return th.cat([first, second])

        with th.no_grad():
            mixture = self.actor_target(_map_observations(concatenate, observations, next_observations))
            current, following = mixture.split(n_states)
            target_log_probs_of_behaviour_actions = self.actor_target.log_prob(current, actions.unsqueeze(0)).squeeze(0)
            sampled_actions, _ = self.actor_target.sample(following, n_samples)
            q_at_actions = self.critic_target.q_values_at_actions(observations, actions.clamp(-1.0, 1.0).unsqueeze(0))
            sampled_q = self.critic_target.q_values_at_actions(next_observations, sampled_actions.clamp(-1.0, 1.0))
        return following, sampled_actions, sampled_q, target_log_probs_of_behaviour_actions, q_at_actions.squeeze(0)

    def _critic_targets(
        self, sequences: RetraceSequenceSamples, target_log_probs: th.Tensor, target_q: th.Tensor, sampled_q: th.Tensor
    ) -> th.Tensor:
        """
        Retrace targets for every step of the windows.

        :param target_log_probs: log pi'(a_t|s_t), shape [B*T].
        :param target_q: Q'(s_t, a_t), shape [B*T].
        :param sampled_q: Q'(s'_t, a_j) for N target-policy samples at every next state, shape [N, B*T].
        :return: Shape [B, T].
        """
        batch, length = sequences.mask.shape
        behaviour = sequences.behaviour_log_probs
        # An unrecorded behaviour density (NaN) cuts the trace, c = 0: a 0 in ``continues`` at the column before it.
        recorded = ~th.isnan(behaviour)
        log_ratios = th.where(recorded, target_log_probs.view(batch, length) - behaviour, th.zeros_like(behaviour))
        next_target_q = th.zeros_like(behaviour)
        next_target_q[:, :-1] = target_q.view(batch, length)[:, 1:]
        next_log_ratios = th.zeros_like(log_ratios)
        next_log_ratios[:, :-1] = log_ratios[:, 1:]
        traced = sequences.continues.clone()
        traced[:, :-1] *= recorded[:, 1:]
        return retrace_targets(
            sequences.rewards,
            sequences.discounts,
            sequences.terminations,
            traced,
            sampled_q.mean(0).view(batch, length),
            next_target_q,
            next_log_ratios,
            self.retrace_lambda,
        )

    def e_step(self, sampled_q: th.Tensor, sampled_actions: th.Tensor, mask: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        The E-step (eqs. 2-5): the sample weights of eq. (4), plus the action penalty's weights when it is on, and the
        temperature duals' loss.

        :param sampled_q: Q(s, a_j) of the target policy's samples, shape [N, B].
        :param sampled_actions: The samples a_j, raw (unclipped), shape [N, B, D].
        :param mask: States that take part in the dual loss, shape [B].
        :return: Weights that sum to 1 over the N samples at each state (2 with the penalty), shape [N, B], and the
            dual loss g(eta) (plus the penalty temperature's), a scalar.
        """
        temperature = self.duals.temperature()
        weights = nonparametric_policy_weights(sampled_q, temperature)
        temperature_loss = temperature_dual_loss(sampled_q, temperature, self.epsilon, mask)
        if self.action_penalty:
            penalty_cost = action_penalty_cost(sampled_actions)
            penalty_temperature = self.duals.penalty_temperature()
            weights = weights + nonparametric_policy_weights(penalty_cost, penalty_temperature)
            temperature_loss = temperature_loss + temperature_dual_loss(
                penalty_cost, penalty_temperature, self.epsilon_penalty, mask
            )
        return weights, temperature_loss

    def _step_losses(self, sequences: RetraceSequenceSamples) -> dict[str, th.Tensor]:
        """
        Every loss of one gradient step, and what the guards and the log read, with no host sync and no
        data-dependent branch: the part of the step that ``compile=True`` compiles (forward and backward).

        :return: ``"total_loss"`` (the sum whose backward gives every network and dual its own gradient: the policy's
            losses use the target critic only), the four losses, the inputs the guards name on failure, and the
            per-step statistics of ``_record_statistics``.
        """
        batch, length = sequences.mask.shape
        mask = sequences.mask.reshape(batch * length)

        # The networks see [B*T, *obs_shape], the shape predict() gives them, so features extractors that use the
        # observation's shape (CNNs, per-key extractors of Dict spaces) work the same in training.
        def merge_batch_and_time(values: th.Tensor) -> th.Tensor:
            return values.flatten(0, 1)

        observations = _map_observations(merge_batch_and_time, sequences.observations)
        next_observations = _map_observations(merge_batch_and_time, sequences.next_observations)
        actions = sequences.actions.reshape(batch * length, -1)

        # Policy evaluation (eq. 10): fit Q to Retrace targets. The N target-policy samples at the next states give
        # V(s') here and serve the E-step below (as in Acme, the policy is improved at the next states).
        target_next, sampled_actions, sampled_q, target_log_probs, target_q = self._target_evaluations(
            observations, actions, next_observations
        )
        targets = self._critic_targets(sequences, target_log_probs, target_q, sampled_q).reshape(batch * length)
        # Each of the n_critics Q-networks is fitted to the same targets; their mean is the Q-value elsewhere.
        every_q = th.cat(self.critic(observations, actions.clamp(-1.0, 1.0)), dim=-1).T  # [n_critics, B*T]
        critic_loss = masked_mean((every_q - targets) ** 2, mask).sum()
        q_values = mean_over_critics(every_q)

        # E-step (eqs. 2-5): sample weights and the temperature dual.
        weights, temperature_loss = self.e_step(sampled_q, sampled_actions, mask)

        # M-step (eq. 8): weighted maximum likelihood with one decoupled KL trust region per parameter group.
        online_next = self.actor(next_observations)
        decoupled = self.actor.decoupled_terms(online_next, target_next, sampled_actions)
        target_component_log_probs = decoupled.target_log_probs
        selector_log_probs = mixture_log_prob(online_next.selector_log_probs, target_component_log_probs)
        component_log_probs = decoupled_mixture_log_probs(
            target_next.selector_log_probs, target_component_log_probs, decoupled.log_probs, decoupled.component_index
        )
        log_likelihood_losses = weighted_log_likelihood_loss(
            weights, th.cat([selector_log_probs.unsqueeze(0), component_log_probs]), mask
        )
        component_kl = (
            decoupled.kl.transpose(1, 2) if self.kl_per_action_dim else decoupled.kl.mean(-1, keepdim=True).transpose(1, 2)
        )
        mean_kl = th.cat(
            [
                masked_mean(MixtureActor.selector_kl(target_next, online_next), mask).unsqueeze(0),
                masked_mean(component_kl, mask).flatten(),  # [P * dims], constraint-major
            ]
        )
        multipliers = self.duals.multipliers()
        kl_loss, multiplier_loss = kl_trust_region_losses(mean_kl, multipliers, self.constraint_epsilons)
        policy_loss = log_likelihood_losses.sum() + kl_loss
        temperature_loss = temperature_loss.sum()

        q_detached = q_values.detach()
        in_batch = mask > 0
        return {
            "total_loss": critic_loss + policy_loss + temperature_loss + multiplier_loss,
            "critic_loss": critic_loss.detach(),
            "policy_loss": policy_loss.detach(),
            "temperature_loss": temperature_loss.detach(),
            "multiplier_loss": multiplier_loss.detach(),
            # What a failed guard names (``_raise_at_first_non_finite``).
            "q_values": q_detached,
            "retrace_targets": targets,
            "log_likelihood_losses": log_likelihood_losses.detach(),
            "mean_kl": mean_kl.detach(),
            "weights": weights,
            "sampled_q": sampled_q,
            # Statistics; padding is replaced by a value of the batch, not dropped, so every shape stays fixed.
            "log_likelihood": log_likelihood_losses.detach().sum(),
            "q_mean": masked_mean(q_detached, mask),
            "q_min": th.where(in_batch, q_detached, q_detached.max()).min(),
            "q_max": th.where(in_batch, q_detached, q_detached.min()).max(),
            "multipliers": multipliers.detach(),
            "kl_relative": mean_kl.detach() / self.constraint_epsilons,
            "selector_activation": masked_mean(online_next.selector_log_probs.detach().exp().T, mask),
            "estep_share": masked_mean(
                component_weight_shares(
                    weights, posterior_responsibilities(target_next.selector_log_probs, target_component_log_probs)
                ),
                mask,
            ),
            "spread": self.actor.spreads(online_next),
        }

    def _gradient_step(self, sequences: RetraceSequenceSamples) -> dict[str, th.Tensor]:
        losses = self._losses_of_step(sequences)
        for optimizer in (self.critic.optimizer, self.actor.optimizer, self.dual_optimizer):
            optimizer.zero_grad()
        losses["total_loss"].backward()
        critic_grad_norm = th.nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
        actor_grad_norm = th.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
        # One host sync for every guard: the details are worked out only when it fails. No optimizer has stepped, so
        # an error leaves every parameter as it was.
        guarded = [losses[key] for key in ("critic_loss", "policy_loss", "temperature_loss", "multiplier_loss")]
        if not bool(
            all_finite(*guarded, critic_grad_norm, actor_grad_norm, self.duals.gradient()) & duals_are_valid(self.duals)
        ):
            self._raise_at_first_non_finite(losses, critic_grad_norm, actor_grad_norm)
        self.critic.optimizer.step()
        self.actor.optimizer.step()
        self.dual_optimizer.step()
        self.duals.project_()

        statistics = {key: losses[key] for key in self._STATISTICS}
        statistics["policy_loss"] = statistics.pop("log_likelihood")
        statistics["temperature"] = self.duals.temperature().detach().squeeze()
        # Before the clip: how far over max_grad_norm each step would have gone, and how often the clip bound.
        statistics["critic_grad_norm"] = critic_grad_norm.detach()
        statistics["actor_grad_norm"] = actor_grad_norm.detach()
        statistics["critic_grad_clipped"] = (critic_grad_norm > self.max_grad_norm).to(critic_grad_norm.dtype)
        statistics["actor_grad_clipped"] = (actor_grad_norm > self.max_grad_norm).to(actor_grad_norm.dtype)
        return statistics

    _STATISTICS = (
        "critic_loss",
        "log_likelihood",
        "q_mean",
        "q_min",
        "q_max",
        "multipliers",
        "kl_relative",
        "selector_activation",
        "estep_share",
        "spread",
    )

    def _raise_at_first_non_finite(
        self, losses: dict[str, th.Tensor], critic_grad_norm: th.Tensor, actor_grad_norm: th.Tensor
    ) -> None:
        """Name the first guard of the step that fails, in the order the values are formed."""
        step = self._n_updates
        retrace_inputs = {"Q(s, a)": losses["q_values"], "Retrace targets": losses["retrace_targets"]}
        check_finite_tensor("critic loss", losses["critic_loss"], step, retrace_inputs)
        check_finite_tensor("critic gradient norm", critic_grad_norm, step)
        check_duals(self.duals, self.multiplier_names, step)
        policy_inputs = {
            "log-likelihood": losses["log_likelihood_losses"],
            "KL": losses["mean_kl"],
            "E-step weights": losses["weights"],
        }
        check_finite_tensor("policy loss", losses["policy_loss"], step, policy_inputs)
        check_finite_tensor("temperature loss", losses["temperature_loss"], step, {"Q(s', a_j)": losses["sampled_q"]})
        check_finite_tensor("multiplier loss", losses["multiplier_loss"], step, {"KL": losses["mean_kl"]})
        check_finite_tensor("policy gradient norm", actor_grad_norm, step)
        check_finite_tensor("dual gradient", self.duals.gradient(), step)

    def _record_statistics(self, statistics: dict[str, list[th.Tensor]]) -> None:
        if not statistics:
            return
        means = {key: th.stack(values).mean(0).cpu().numpy() for key, values in statistics.items()}
        for key in (
            "critic_loss",
            "policy_loss",
            "temperature",
            "q_mean",
            "critic_grad_norm",
            "actor_grad_norm",
            "critic_grad_clipped",
            "actor_grad_clipped",
        ):
            self.logger.record(f"train/{key}", float(means[key]))
        self.logger.record("train/q_min", float(th.stack(statistics["q_min"]).min()))
        self.logger.record("train/q_max", float(th.stack(statistics["q_max"]).max()))
        for group, values in (
            # Per-dimension constraints are summarized per parameter: the mean multiplier, and the tightest KL.
            ("lambda", self._per_constraint(means["multipliers"], np.mean)),
            ("kl_over_epsilon", self._per_constraint(means["kl_relative"], np.max)),
            ("selector_activation", means["selector_activation"]),
            ("estep_share", means["estep_share"]),
            ("spread", means["spread"]),
        ):
            for key, value in zip(self._log_keys[group], values, strict=True):
                self.logger.record(key, float(value))

    def _per_constraint(self, values: np.ndarray, reduce: Any) -> np.ndarray:
        """:return: One value per constraint name: the selector's, then ``reduce`` over each block of dimensions."""
        blocks = values[1:].reshape(-1, self._dims_per_constraint)
        return np.concatenate([values[:1], reduce(blocks, axis=1)])

    def learn(
        self: SelfHMP,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "HMP",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfHMP:
        # Not a pass-through: the override exists for the tensorboard run name (HMP_1, ...), as in every SB3 algorithm.
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfHMP],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfHMP:
        if isinstance(path, str | os.PathLike):
            # SB3 reads the file first and fails deep inside for a damaged file or another algorithm's model.
            path = check_model_file(path, cls.__name__, ("duals.pth", "dual_optimizer.pth"))
        return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        previous = self.replay_buffer
        super().load_replay_buffer(path, truncate_last_traj)
        loaded = self.replay_buffer
        problem = None
        if not isinstance(loaded, RetraceReplayBuffer):
            problem = f"holds a {type(loaded).__name__}, not the RetraceReplayBuffer of an HMP model"
        elif loaded.n_envs != self.n_envs:
            problem = f"holds the transitions of {loaded.n_envs} envs, but the model runs {self.n_envs}"
        if problem is not None:
            self.replay_buffer = previous  # the model keeps its own buffer
            raise ValueError(
                f"HMP.load_replay_buffer: {path} {problem}. Load it into a model with the same number of envs "
                "(HMP.load(model_path, env=...)) saved by HMP.save_replay_buffer, or continue without it."
            )

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "actor",
            "actor_target",
            "critic",
            "critic_target",
            "duals",
            "dual_optimizer",
            "constraint_epsilons",
            "_log_keys",
            "_losses_of_step",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "actor.optimizer", "critic.optimizer", "duals", "dual_optimizer"], []
