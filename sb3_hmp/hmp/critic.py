"""HMP's critic: SB3's ``ContinuousCritic``, evaluated at many actions per state without repeating the state."""

import torch as th
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn
from torch.nn import functional as F


def mean_over_critics(every_q: th.Tensor) -> th.Tensor:
    """
    :param every_q: The values of the ``n_critics`` Q-networks, stacked along the first dimension.
    :return: Their mean: the Q-value HMP uses everywhere but in each network's own loss (targets, E-step,
        deterministic actions). With one critic, its values.
    """
    return every_q.mean(0)


class ActionSetCritic(ContinuousCritic):
    """
    SB3's ``ContinuousCritic`` (the same layers, names and ``forward``), plus ``q_values_at_actions``: Q(s, a) for N
    actions at each state. The target critic scores N = 20 sampled actions at each of the 320 next states of a gradient
    step, the largest part of its cost. Its input layer acts on [features(s), a], so its state half (and the features
    extractor, a CNN for images) is computed once per state and broadcast over the N actions instead of on N copies of
    every state.
    """

    def q_values_at_actions(self, obs: PyTorchObs, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: S observations, shape [S, *obs_shape] (per key for Dict observations).
        :param actions: N actions at each state, shape [N, S, D], inside the action box.
        :return: Q(s_i, a_ji), the mean over the ``n_critics`` networks, shape [N, S].
        """
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        n_features = features.shape[-1]
        values = []
        for q_net in self.q_networks:
            assert isinstance(q_net, nn.Sequential)
            input_layer = q_net[0]
            assert isinstance(input_layer, nn.Linear)
            state_part = F.linear(features, input_layer.weight[:, :n_features], input_layer.bias)
            # In place, where autograd allows it: at [N * S, 256] a freshly allocated output costs more than the add
            # or the ReLU itself (measured 2-3x on one CPU thread).
            hidden = F.linear(actions, input_layer.weight[:, n_features:]).add_(state_part)
            for layer in list(q_net)[1:]:
                hidden = hidden.relu_() if isinstance(layer, nn.ReLU) else layer(hidden)
            values.append(hidden.squeeze(-1))
        return mean_over_critics(th.stack(values))
