"""Actor-critic policy whose critic takes the discount and GAE parameters as inputs, ``V(s; gamma, lambda)``."""

from functools import partial
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn


class GammaLambdaActorCriticPolicy(ActorCriticPolicy):
    """
    ``ActorCriticPolicy`` with a (gamma, lambda)-conditioned critic, as in HOOF-TNPG (a universal value function over the
    two hyperparameters HOOF searches, so one critic serves every candidate).

    The critic is an MLP (``net_arch["vf"]``) on ``concat(features, gamma, lambda)`` named ``value_net``, so that
    sb3-contrib's TRPO leaves it out of the natural-gradient step. The actor is SB3's. ``gamma_lambda`` is a buffer (saved
    with the policy) holding the pair that :meth:`predict_values` and :meth:`forward` use.

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule (critic optimizer)
    :param gamma_lambda: the (gamma, lambda) pair used when none is given explicitly
    :param kwargs: the other arguments of :class:`stable_baselines3.common.policies.ActorCriticPolicy`
    """

    value_net: nn.Sequential  # type: ignore[assignment]  # replaces SB3's Linear critic head
    gamma_lambda: th.Tensor

    def __init__(self, *args: Any, gamma_lambda: tuple[float, float] = (0.99, 0.98), **kwargs: Any):
        if kwargs.get("use_sde", False):
            raise ValueError("GammaLambdaActorCriticPolicy does not support gSDE: pass use_sde=False.")
        self._initial_gamma_lambda = (float(gamma_lambda[0]), float(gamma_lambda[1]))
        super().__init__(*args, **kwargs)

    def _value_arch(self) -> list[int]:
        if isinstance(self.net_arch, dict):
            return list(self.net_arch.get("vf", []))
        return list(self.net_arch)

    def _build_mlp_extractor(self) -> None:
        # The critic lives entirely in the conditioned value_net, so the extractor's value branch is the identity.
        policy_arch = self.net_arch.get("pi", []) if isinstance(self.net_arch, dict) else list(self.net_arch)
        self.mlp_extractor = MlpExtractor(
            self.features_dim, net_arch=dict(pi=policy_arch, vf=[]), activation_fn=self.activation_fn, device=self.device
        )

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        self.register_buffer("gamma_lambda", th.tensor(self._initial_gamma_lambda, dtype=th.float32))
        self.value_net = nn.Sequential(*create_mlp(self.features_dim + 2, 1, self._value_arch(), self.activation_fn))
        if self.ortho_init:
            # Same gains as SB3 gives its own critic: sqrt(2) for hidden layers, 1 for the output.
            self.value_net.apply(partial(self.init_weights, gain=np.sqrt(2)))
            self.value_net[-1].apply(partial(self.init_weights, gain=1.0))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(gamma_lambda=self._initial_gamma_lambda)
        return data

    def _value_features(self, obs: PyTorchObs) -> th.Tensor:
        features = self.extract_features(obs)
        if isinstance(features, tuple):
            return features[1]
        return features

    def conditioned_values(self, value_features: th.Tensor, gamma_lambda: th.Tensor) -> th.Tensor:
        """
        :param value_features: ``[batch, features_dim]`` critic features
        :param gamma_lambda: ``[2]`` (one pair for the batch) or ``[batch, 2]``
        :return: ``[batch, 1]`` values ``V(s; gamma, lambda)``
        """
        gamma_lambda = gamma_lambda.to(value_features).expand(value_features.shape[0], 2)
        return self.value_net(th.cat([value_features, gamma_lambda], dim=1))

    def values_for(self, obs: PyTorchObs, gamma_lambda: th.Tensor) -> th.Tensor:
        """
        :param obs: observations
        :param gamma_lambda: ``[2]`` or ``[batch, 2]`` pairs to condition on
        :return: ``[batch, 1]`` values
        """
        return self.conditioned_values(self._value_features(obs), gamma_lambda)

    def predict_values(self, obs: PyTorchObs) -> th.Tensor:
        return self.values_for(obs, self.gamma_lambda)

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        distribution = self.get_distribution(obs)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        values = self.predict_values(obs)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob  # type: ignore[misc]

    def evaluate_actions(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        distribution = self.get_distribution(obs)
        return self.predict_values(obs), distribution.log_prob(actions), distribution.entropy()
