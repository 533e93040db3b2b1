"""Networks of HMP: the mixture actor (selector and component groups), the critic, and the policy container."""

import copy
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim, is_image_space, preprocess_obs
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    NatureCNN,
    create_mlp,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_hmp.common.components import ComponentFamily, DistributionParams, with_online_parameter
from sb3_hmp.common.components.discrete import DiscreteFamily
from sb3_hmp.common.mixture import categorical_kl_divergence, mixture_log_prob
from sb3_hmp.common.optimizers import fused_adam_kwargs
from sb3_hmp.common.pseudo_density import DEFAULT_BALL_RADIUS
from sb3_hmp.hmp.component_specs import (
    ACTIVATION_NAMES,
    ACTIVATIONS,
    ComponentSpec,
    group_key,
    make_family,
    resolve_components,
)
from sb3_hmp.hmp.critic import ActionSetCritic

# Output layers start near zero so every component starts at its configured initial spread, whatever the state
# (Acme initializes its policy heads the same way).
OUTPUT_LAYER_INIT_SCALE = 1e-2
DEFAULT_CRITIC_NET_ARCH = [256, 256]


def _is_layer_widths(value: Any) -> bool:
    return isinstance(value, list | tuple) and all(
        isinstance(width, int) and not isinstance(width, bool) and width >= 1 for width in value
    )


def split_net_arch(net_arch: Any) -> tuple[list[int] | None, list[int] | None]:
    """
    Read SB3's ``net_arch``: a list gives the hidden layers of the actor's components and of the critic, a dict
    ``dict(pi=..., qf=...)`` gives them separately (a missing key keeps that side's default).

    :param net_arch: The value of ``policy_kwargs['net_arch']``.
    :return: The components' default hidden layers and the critic's, None where ``net_arch`` does not set them.
    :raises ValueError: Naming the field and the fix.
    """
    if net_arch is None:
        return None, None
    if isinstance(net_arch, dict):
        unknown = sorted(set(net_arch) - {"pi", "qf"})
        if unknown:
            raise ValueError(
                f"policy_kwargs['net_arch'] has keys {unknown}, but HMP's networks are the actor ('pi') and the "
                "critic Q(s, a) ('qf'). Pass e.g. dict(pi=[200], qf=[256, 256])."
            )
        for key, value in net_arch.items():
            if not _is_layer_widths(value):
                raise ValueError(
                    f"policy_kwargs['net_arch']['{key}'] must be a list of positive layer widths, got {value!r}. "
                    "Pass e.g. [256, 256]."
                )
        pi, qf = net_arch.get("pi"), net_arch.get("qf")
        return None if pi is None else list(pi), None if qf is None else list(qf)
    if not _is_layer_widths(net_arch):
        raise ValueError(
            f"policy_kwargs['net_arch'] must be a list of positive layer widths or dict(pi=[...], qf=[...]), got "
            f"{net_arch!r}. Pass e.g. [256, 256]."
        )
    return list(net_arch), list(net_arch)


def activation_name(activation_fn: Any) -> str:
    """
    :param activation_fn: SB3's ``activation_fn``: a torch activation class such as ``nn.ReLU``.
    :return: The component activation name it maps to (``nn.ELU`` -> ``"elu"``, ``nn.LeakyReLU`` -> ``"leaky_relu"``,
        ``nn.Tanh`` -> ``"tanh"``, ``nn.ReLU`` -> ``"relu"``).
    :raises ValueError: For anything else, naming the field and the choices.
    """
    choices = ", ".join(f"nn.{activation.__name__}" for activation in ACTIVATION_NAMES)
    if isinstance(activation_fn, nn.Module):
        raise ValueError(
            f"policy_kwargs['activation_fn'] must be a class, got the instance {activation_fn!r}. "
            f"Pass the class, e.g. nn.{type(activation_fn).__name__}."
        )
    if activation_fn not in ACTIVATION_NAMES:
        name = getattr(activation_fn, "__name__", repr(activation_fn))
        raise ValueError(
            f"policy_kwargs['activation_fn'] is {name}, which the mixture's components cannot express (their "
            f"activations are named in specs so that YAML can hold them: {sorted(ACTIVATIONS)}). Pass one of "
            f"{choices}, or set the critic's alone with critic_activation_fn."
        )
    return ACTIVATION_NAMES[activation_fn]


def check_policy_structure(n_critics: Any, share_features_extractor: Any) -> None:
    """
    :raises ValueError: For an ``n_critics`` that is not a positive integer, or ``share_features_extractor=True``.
    """
    if isinstance(n_critics, bool) or not isinstance(n_critics, int) or n_critics < 1:
        raise ValueError(
            f"policy_kwargs['n_critics'] must be a positive integer, got {n_critics!r}. Pass 1 (HMP's default), or e.g. "
            "2 for an ensemble whose mean gives V(s) and the E-step's Q-values."
        )
    if share_features_extractor is not False:
        raise ValueError(
            f"policy_kwargs['share_features_extractor'] must be False, got {share_features_extractor!r}: HMP gives the "
            "actor and the critic each their own features extractor (and target copy), trained by their own losses. "
            "Pass share_features_extractor=False or leave it out."
        )


class ComponentGroupNetwork(nn.Module):
    """
    Networks of G components with identical architecture, run as one batched matmul. Each component keeps its own
    ``nn.Linear`` layers (so it can have its own learning rate and be read in a state dict); their weights are stacked
    at every forward pass, which costs one copy of a few small matrices.

    :param input_dim: Size of the features.
    :param specs: Validated specs of the G components.
    :param family: The family they share.
    """

    members: nn.ModuleList

    def __init__(self, input_dim: int, specs: list[ComponentSpec], family: ComponentFamily) -> None:
        super().__init__()
        self.activation = ACTIVATIONS[specs[0]["activation"]]()
        widths = [input_dim, *specs[0]["net_arch"], family.raw_output_dim]
        self.members = nn.ModuleList()
        for spec in specs:
            layers = nn.ModuleList(nn.Linear(widths[i], widths[i + 1]) for i in range(len(widths) - 1))
            output_layer = layers[-1]
            assert isinstance(output_layer, nn.Linear)
            with th.no_grad():
                output_layer.weight.mul_(OUTPUT_LAYER_INIT_SCALE)
                output_layer.bias.copy_(family.initial_raw_bias(spec))
            if spec["distractor"]:
                layers.requires_grad_(False)
            self.members.append(layers)
        self.n_layers = len(widths) - 1

    def forward(self, features: th.Tensor) -> th.Tensor:
        """
        :param features: Shape [B, input_dim].
        :return: Raw head outputs, shape [G, B, raw_output_dim].
        """
        if len(self.members) == 1:
            # A group of one: plain linear layers, fewer ops than stacking (most mixtures are mostly singletons).
            hidden = features
            layers: nn.ModuleList = self.members[0]  # type: ignore[assignment]
            for layer_index, layer in enumerate(layers):
                hidden = layer(hidden)
                if layer_index < self.n_layers - 1:
                    hidden = self.activation(hidden)
            return hidden.unsqueeze(0)
        hidden = features.unsqueeze(0)
        for layer_index in range(self.n_layers):
            weight = th.stack([member[layer_index].weight for member in self.members])  # type: ignore[index]
            bias = th.stack([member[layer_index].bias for member in self.members])  # type: ignore[index]
            hidden = th.baddbmm(bias.unsqueeze(1), hidden.expand(weight.shape[0], -1, -1), weight.transpose(1, 2))
            if layer_index < self.n_layers - 1:
                hidden = self.activation(hidden)
        return hidden


@dataclass
class MixtureDistribution:
    """
    The mixture for a batch of B states: selector log-probabilities and the parameters of every component group.
    Components are ordered group by group (``MixtureActor.component_specs`` gives that order).
    """

    selector_log_probs: th.Tensor  # [B, M]
    group_params: list[DistributionParams]

    def split(self, size: int) -> tuple["MixtureDistribution", "MixtureDistribution"]:
        """:return: The mixtures of the first ``size`` states and of the others."""

        def part(start: int, stop: int | None) -> "MixtureDistribution":
            return MixtureDistribution(
                self.selector_log_probs[start:stop],
                [{name: value[:, start:stop] for name, value in params.items()} for params in self.group_params],
            )

        return part(0, size), part(size, None)


@dataclass
class DecoupledTerms:
    """
    What the decoupled M-step needs for P = sum over trainable components of their parameter groups.

    ``log_probs[p]`` is log pi^L_c(a|s) of component ``component_index[p]`` with parameter group p online and the
    others at their target values; ``kl[p]`` is the matching KL(target || decoupled) per state;
    ``target_log_probs`` holds log pi^L_i(a|s) of every component at its target values.
    """

    target_log_probs: th.Tensor  # [M, N, B]
    log_probs: th.Tensor  # [P, N, B]
    kl: th.Tensor  # [P, B, D]
    component_index: th.Tensor  # [P]


class MixtureActor(nn.Module):
    """
    pi(a|s) = sum_i pi^H(i|s) pi^L(a|s, i) (eq. 1), with a state-conditioned or unconditional selector.

    :param features_extractor: Extracts features from observations.
    :param features_dim: Size of the features.
    :param action_dim: Number of action dimensions.
    :param component_specs: Validated specs, in the user's order.
    :param selector: ``"conditional"`` for pi^H(i|s), ``"unconditional"`` for state-independent logits pi^H(i).
    :param selector_net_arch: Hidden layers of the conditional selector.
    :param ball_radius: Radius delta of the pseudo-densities (eq. 9).
    :param normalize_images: Whether to divide image observations by 255.
    """

    optimizer: th.optim.Optimizer
    group_networks: nn.ModuleList

    def __init__(
        self,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        action_dim: int,
        component_specs: list[ComponentSpec],
        selector: str = "conditional",
        selector_net_arch: list[int] | None = None,
        ball_radius: float = DEFAULT_BALL_RADIUS,
        normalize_images: bool = True,
    ) -> None:
        super().__init__()
        self.features_extractor = features_extractor
        self.normalize_images = normalize_images
        self.action_dim = action_dim
        self.ball_radius = ball_radius
        keys: dict[tuple, list[int]] = {}
        for index, spec in enumerate(component_specs):
            keys.setdefault(group_key(spec), []).append(index)
        self.user_index_of_component = [index for members in keys.values() for index in members]
        self.component_specs = [component_specs[index] for index in self.user_index_of_component]
        self.n_components = len(self.component_specs)
        self.families: list[ComponentFamily] = []
        self.group_sizes: list[int] = []
        self.group_networks = nn.ModuleList()
        for members in keys.values():
            specs = [component_specs[index] for index in members]
            family = make_family(specs[0], action_dim, ball_radius)
            self.families.append(family)
            self.group_sizes.append(len(members))
            self.group_networks.append(ComponentGroupNetwork(features_dim, specs, family))
        trainable = [not spec["distractor"] for spec in self.component_specs]
        # Per group, which rows of its stacked decoupled variants are trained (distractors are not), and the component
        # of each: fixed index tensors, so that no boolean mask gives the M-step a data-dependent shape.
        self._decoupled_rows: list[str | None] = []
        offset = 0
        for group, (family, size) in enumerate(zip(self.families, self.group_sizes, strict=True)):
            variant_trainable = trainable[offset : offset + size] * len(family.parameter_names)
            components = list(range(offset, offset + size)) * len(family.parameter_names)
            rows = [row for row, keep in enumerate(variant_trainable) if keep]
            component_of_row = th.tensor([components[row] for row in rows], dtype=th.long)
            self.register_buffer(f"_decoupled_components_{group}", component_of_row, persistent=False)
            if len(rows) == len(variant_trainable):
                self._decoupled_rows.append(None)
            else:
                self.register_buffer(f"_decoupled_rows_{group}", th.tensor(rows, dtype=th.long), persistent=False)
                self._decoupled_rows.append(f"_decoupled_rows_{group}")
            offset += size

        self.selector = selector
        self.selector_net: nn.Module
        if selector == "conditional":
            arch = [200] if selector_net_arch is None else selector_net_arch
            layers = create_mlp(features_dim, self.n_components, arch, nn.ELU)
            self.selector_net = nn.Sequential(*layers)
            with th.no_grad():
                # A uniform selector at initialization: no component is favoured before any data.
                output_layer = self.selector_net[-1]
                assert isinstance(output_layer, nn.Linear)
                output_layer.weight.mul_(OUTPUT_LAYER_INIT_SCALE)
                output_layer.bias.zero_()
        elif selector == "unconditional":
            self.selector_logits = nn.Parameter(th.zeros(self.n_components))
        else:
            raise ValueError(f"selector must be 'conditional' or 'unconditional', got {selector!r}.")

    def component_names(self) -> list[str]:
        """:return: One readable name per component, in internal order, e.g. ``"0_gaussian"`` (0 is the user's index)."""
        return [
            f"{index}_{spec['type']}" for index, spec in zip(self.user_index_of_component, self.component_specs, strict=True)
        ]

    def constraints(self) -> list[tuple[str, str, str, float]]:
        """
        The decoupled KL constraints of the components, in the order of ``decoupled_terms`` (group, then parameter,
        then component); the selector's constraint is handled separately.

        :return: (name, family, parameter, epsilon_p) per constraint, e.g. ``("0_gaussian/mean", "gaussian", "mean", 2.5e-3)``.
        """
        table = []
        names = self.component_names()
        offset = 0
        for family, size in zip(self.families, self.group_sizes, strict=True):
            for parameter_name in family.parameter_names:
                for index in range(offset, offset + size):
                    spec = self.component_specs[index]
                    if not spec["distractor"]:
                        table.append(
                            (
                                f"{names[index]}/{parameter_name}",
                                spec["type"],
                                parameter_name,
                                spec["kl_bounds"][parameter_name],
                            )
                        )
            offset += size
        return table

    def forward(self, obs: PyTorchObs) -> MixtureDistribution:
        # SB3's preprocessing: casts to float32 (envs such as Metaworld return float64) and normalizes images.
        observation_space = self.features_extractor._observation_space
        features = self.features_extractor(preprocess_obs(obs, observation_space, self.normalize_images))
        if self.selector == "conditional":
            selector_logits = self.selector_net(features)
        else:
            selector_logits = self.selector_logits.expand(features.shape[0], -1)
        group_params = [
            family.distribution_params(network(features))
            for family, network in zip(self.families, self.group_networks, strict=True)
        ]
        return MixtureDistribution(selector_logits.log_softmax(-1), group_params)

    def component_log_probs(self, mixture: MixtureDistribution, actions: th.Tensor) -> th.Tensor:
        """
        :param actions: Shape [N, B, D].
        :return: log pi^L_i(a|s) of every component, shape [M, N, B].
        """
        return th.cat(
            [family.log_prob(params, actions) for family, params in zip(self.families, mixture.group_params, strict=True)]
        )

    def log_prob(self, mixture: MixtureDistribution, actions: th.Tensor) -> th.Tensor:
        """
        :param actions: Shape [N, B, D].
        :return: Mixture log-(pseudo-)densities, shape [N, B].
        """
        return mixture_log_prob(mixture.selector_log_probs, self.component_log_probs(mixture, actions))

    def component_samples(self, mixture: MixtureDistribution, n_samples: int) -> th.Tensor:
        """:return: Actions drawn from every component, shape [M, N, B, D] (no gradient: each family samples without)."""
        groups = zip(self.families, mixture.group_params, strict=True)
        return th.cat([family.sample(params, n_samples) for family, params in groups])

    def sample(self, mixture: MixtureDistribution, n_samples: int) -> tuple[th.Tensor, th.Tensor]:
        """
        Pick a component from the selector, then an action from it.

        :return: Actions [N, B, D] (no gradient) and the chosen component indices [N, B].
        """
        all_samples = self.component_samples(mixture, n_samples)  # [M, N, B, D]
        chosen = th.distributions.Categorical(logits=mixture.selector_log_probs.detach()).sample((n_samples,))  # [N, B]
        index = chosen.unsqueeze(0).unsqueeze(-1).expand(1, *all_samples.shape[1:])
        return all_samples.gather(0, index).squeeze(0), chosen

    def component_point_actions(self, mixture: MixtureDistribution) -> th.Tensor:
        """
        :return: Every component's point action (``ComponentFamily.point_action``: a Gaussian's clipped mean, a
            Kumaraswamy's median, a discrete head's most likely bin), shape [M, B, D].
        """
        groups = zip(self.families, mixture.group_params, strict=True)
        return th.cat([family.point_action(params) for family, params in groups])

    def decoupled_terms(self, online: MixtureDistribution, target: MixtureDistribution, actions: th.Tensor) -> DecoupledTerms:
        """
        Evaluate every trainable parameter group online with all others at their target values (eq. 8 decoupling).

        :param online: The online mixture.
        :param target: The target mixture (no gradient).
        :param actions: Shape [N, B, D].
        """
        target_log_probs, log_probs, kls, indices = [], [], [], []
        for group, (family, size, online_params, target_params) in enumerate(
            zip(self.families, self.group_sizes, online.group_params, target.group_params, strict=True)
        ):
            # The target and every decoupled variant of the group, stacked along the component axis: one log-prob call.
            variants = [with_online_parameter(target_params, online_params, name) for name in family.parameter_names]
            stacked = {key: th.cat([target_params[key]] + [variant[key] for variant in variants]) for key in target_params}
            group_log_probs = family.log_prob(stacked, actions)
            target_log_probs.append(group_log_probs[:size].detach())
            # One KL call per variant, in the stacking order: a family can use what its variant shares with the target
            # (the Kumaraswamy's b variant has a closed form).
            variant_kls = th.cat(
                [family.decoupled_kl_divergence(target_params, online_params, name) for name in family.parameter_names]
            )
            variant_log_probs = group_log_probs[size:]
            rows_name = self._decoupled_rows[group]
            if rows_name is not None:
                rows = getattr(self, rows_name)
                variant_log_probs, variant_kls = variant_log_probs.index_select(0, rows), variant_kls.index_select(0, rows)
            log_probs.append(variant_log_probs)
            kls.append(variant_kls)
            indices.append(getattr(self, f"_decoupled_components_{group}"))
        return DecoupledTerms(th.cat(target_log_probs), th.cat(log_probs), th.cat(kls), th.cat(indices))

    SPREAD_PARAMETERS = ("std", "a", "b")

    def spread_names(self) -> list[str]:
        """:return: Names of the entries of ``spreads``, e.g. ``0_gaussian/std``, ``1_kumaraswamy/a``, ``2_c/entropy``."""
        names, component_names, offset = [], self.component_names(), 0
        for family, size in zip(self.families, self.group_sizes, strict=True):
            kinds = [name for name in family.parameter_names if name in self.SPREAD_PARAMETERS]
            kinds += ["entropy"] if family.is_discrete else []
            names += [f"{component_names[offset + member]}/{kind}" for kind in kinds for member in range(size)]
            offset += size
        return names

    def spreads(self, mixture: MixtureDistribution) -> th.Tensor:
        """
        How spread out each component is, averaged over states and action dimensions: a Gaussian's std, a
        Kumaraswamy's a and b, a discrete head's bin entropy (nats), in the order of ``spread_names``.

        :return: Shape [len(spread_names())], without gradient.
        """
        values = []
        with th.no_grad():
            for family, params in zip(self.families, mixture.group_params, strict=True):
                for name in family.parameter_names:
                    if name in self.SPREAD_PARAMETERS:
                        values.append(params[name].flatten(1).mean(1))
                if family.is_discrete:
                    assert isinstance(family, DiscreteFamily)
                    bin_log_probs = family.bin_log_probs(params)
                    values.append(-(bin_log_probs.exp() * bin_log_probs).sum(-1).flatten(1).mean(1))
        return th.cat(values)

    @staticmethod
    def selector_kl(target: MixtureDistribution, online: MixtureDistribution) -> th.Tensor:
        """:return: KL(pi^H_target || pi^H_online) per state, shape [B]."""
        return categorical_kl_divergence(target.selector_log_probs, online.selector_log_probs)


class HMPPolicy(BasePolicy):
    """
    Policy container of HMP: the mixture actor, its target copy, the critic Q(s, a) and its target copy.

    :param observation_space: Observation space.
    :param action_space: Action space (a bounded Box).
    :param lr_schedule: Schedule of the policy learning rate (the default of components without their own).
    :param net_arch: SB3's ``net_arch``: a list of hidden widths for every component without a ``net_arch`` of its
        own and for the critic, or ``dict(pi=[...], qf=[...])`` for each side (None: components [200], critic
        [256, 256]). ``critic_net_arch`` wins over it for the critic; the selector keeps ``selector_net_arch``.
    :param activation_fn: SB3's ``activation_fn``: the activation class of every component without an ``activation``
        of its own (``nn.ELU``, ``nn.LeakyReLU``, ``nn.Tanh`` or ``nn.ReLU``) and of the critic (None: components
        ELU, critic ReLU). ``critic_activation_fn`` wins over it for the critic.
    :param components: A preset name (``"MPO"``, ``"RHPO"``, ``"NC2"``, ``"NC9"``, ``"NKCD"``, ...), ``"random:K"``, or a
        list of component specs (see ``sb3_hmp.hmp.component_specs``).
    :param selector: ``"conditional"`` (pi^H(i|s)) or ``"unconditional"`` (state-independent logits).
    :param selector_net_arch: Hidden layers of the conditional selector.
    :param critic_net_arch: Hidden layers of the critic (None: from ``net_arch``, else [256, 256]).
    :param critic_activation_fn: Activation of the critic (None: ``activation_fn``, else ReLU).
    :param critic_learning_rate: Learning rate of the critic (None: the policy learning rate).
    :param n_critics: Number of Q-networks, each fitted to the same Retrace targets; their mean is the Q-value used
        everywhere else (targets, E-step, deterministic actions). 1 (Acme's MPO); SB3's SAC uses 2 for its minimum,
        which HMP does not take.
    :param share_features_extractor: Must be False: the actor and the critic each have their own features extractor.
    :param ball_radius: Radius delta of the pseudo-densities of discrete components (eq. 9).
    :param random_components_seed: Seed of ``"random:K"`` draws.
    :param deterministic_selector_threshold: ``predict(deterministic=True)`` considers the point actions of the components
        whose selector probability is at least this (and always the selector's favourite), and takes the one with the
        highest Q(s, a).
    :param features_extractor_class: Features extractor, shared by nothing (actor and critic each get one).
    :param features_extractor_kwargs: Its keyword arguments.
    :param normalize_images: Whether to divide image observations by 255.
    :param optimizer_class: Optimizer of the actor and the critic.
    :param optimizer_kwargs: Its keyword arguments. Adam and AdamW get ``fused=True`` unless they name ``fused``,
        ``foreach`` or ``differentiable`` (``sb3_hmp.common.optimizers.fused_adam_kwargs``).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] | None = None,
        components: str | list[dict[str, Any]] = "NKCD",
        selector: str = "conditional",
        selector_net_arch: list[int] | None = None,
        critic_net_arch: list[int] | None = None,
        critic_activation_fn: type[nn.Module] | None = None,
        critic_learning_rate: float | None = None,
        n_critics: int = 1,
        share_features_extractor: bool = False,
        ball_radius: float = DEFAULT_BALL_RADIUS,
        random_components_seed: int | None = None,
        deterministic_selector_threshold: float = 0.1,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=fused_adam_kwargs(optimizer_class, optimizer_kwargs),
            squash_output=True,
            normalize_images=normalize_images,
        )
        if not (isinstance(ball_radius, float | int) and 0 < ball_radius <= 1):
            raise ValueError(f"ball_radius must be in (0, 1], got {ball_radius!r}. The paper uses 0.1.")
        if not (isinstance(deterministic_selector_threshold, float | int) and 0 <= deterministic_selector_threshold <= 1):
            raise ValueError(
                f"deterministic_selector_threshold must be in [0, 1], got {deterministic_selector_threshold!r}. "
                "0.1 considers every component the selector picks at least one time in ten."
            )
        self.deterministic_selector_threshold = float(deterministic_selector_threshold)
        check_policy_structure(n_critics, share_features_extractor)
        components_net_arch, critic_default_net_arch = split_net_arch(net_arch)
        component_defaults: dict[str, Any] = {}
        if components_net_arch is not None:
            component_defaults["net_arch"] = components_net_arch
        if activation_fn is not None:
            component_defaults["activation"] = activation_name(activation_fn)
        self.component_specs = resolve_components(components, random_components_seed, component_defaults)
        self.selector = selector
        self.selector_net_arch = selector_net_arch
        if critic_net_arch is None:
            critic_net_arch = DEFAULT_CRITIC_NET_ARCH if critic_default_net_arch is None else critic_default_net_arch
        self.critic_net_arch = list(critic_net_arch)
        self.critic_activation_fn = critic_activation_fn or activation_fn or nn.ReLU
        self.n_critics = n_critics
        self.critic_learning_rate = critic_learning_rate
        self.ball_radius = float(ball_radius)
        self.random_components_seed = random_components_seed
        self._build(lr_schedule)

    def _make_actor(self) -> MixtureActor:
        features_extractor = self.make_features_extractor()
        return MixtureActor(
            features_extractor,
            features_extractor.features_dim,
            get_action_dim(self.action_space),
            self.component_specs,
            self.selector,
            self.selector_net_arch,
            self.ball_radius,
            self.normalize_images,
        ).to(self.device)

    def _make_critic(self) -> ActionSetCritic:
        features_extractor = self.make_features_extractor()
        return ActionSetCritic(
            self.observation_space,
            self.action_space,  # type: ignore[arg-type]
            net_arch=self.critic_net_arch,
            features_extractor=features_extractor,
            features_dim=features_extractor.features_dim,
            activation_fn=self.critic_activation_fn,
            normalize_images=self.normalize_images,
            n_critics=self.n_critics,
            share_features_extractor=False,
        ).to(self.device)

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self._make_actor()
        self.actor_target = self._make_actor()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.actor_target.requires_grad_(False)
        # Targets are evaluated, never trained: dropout off, batch norm with the running statistics copied to them.
        self.actor_target.train(False)
        self.critic = self._make_critic()
        self.critic_target = self._make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.critic_target.train(False)

        default_lr = lr_schedule(1)
        # One parameter group per component so each keeps its own learning rate (paper section 5.3).
        param_groups: list[dict[str, Any]] = []
        offset = 0
        for network, size in zip(self.actor.group_networks, self.actor.group_sizes, strict=True):
            assert isinstance(network, ComponentGroupNetwork)
            for row, member in enumerate(network.members):
                spec = self.actor.component_specs[offset + row]
                if spec["distractor"]:
                    continue
                lr = default_lr if spec["learning_rate"] is None else spec["learning_rate"]
                param_groups.append({"params": list(member.parameters()), "lr": lr, "base_lr": lr})
            offset += size
        selector_params = [p for name, p in self.actor.named_parameters() if not name.startswith("group_networks")]
        param_groups.append({"params": selector_params, "lr": default_lr, "base_lr": default_lr})
        self.actor.optimizer = self.optimizer_class(param_groups, lr=default_lr, **self.optimizer_kwargs)  # type: ignore[call-arg]
        critic_lr = default_lr if self.critic_learning_rate is None else self.critic_learning_rate
        self.critic.optimizer = self.optimizer_class(
            [{"params": list(self.critic.parameters()), "lr": critic_lr, "base_lr": critic_lr}],
            lr=critic_lr,
            **self.optimizer_kwargs,  # type: ignore[call-arg]
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                components=copy.deepcopy(self.component_specs),
                selector=self.selector,
                selector_net_arch=self.selector_net_arch,
                critic_net_arch=self.critic_net_arch,
                critic_activation_fn=self.critic_activation_fn,
                critic_learning_rate=self.critic_learning_rate,
                n_critics=self.n_critics,
                ball_radius=self.ball_radius,
                random_components_seed=self.random_components_seed,
                deterministic_selector_threshold=self.deterministic_selector_threshold,
                lr_schedule=self._dummy_schedule,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                features_extractor_class=self.features_extractor_class,
                features_extractor_kwargs=self.features_extractor_kwargs,
            )
        )
        return data

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        if deterministic:
            return self.deterministic_action(observation)[0]
        return self.actor.sample(self.actor(observation), 1)[0].squeeze(0).clamp(-1.0, 1.0)

    def deterministic_action(self, observation: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """
        The action of ``predict(deterministic=True)``: among the point actions (``MixtureActor.component_point_actions``)
        of the components whose selector probability is at least ``deterministic_selector_threshold`` (the selector's
        favourite always among them), the one the critic rates highest. Each candidate is the centre of what its
        component does, so the critic has seen its like; the selector's favourite alone can be a component whose point
        action is worse than another frequently chosen component's.

        :return: Actions [B, D] in [-1, 1], and the index of the component whose point action each is [B].
        """
        mixture = self.actor(observation)
        candidates = self.actor.component_point_actions(mixture)  # [M, B, D]
        n_components, n_states = candidates.shape[:2]
        states = th.arange(n_states, device=candidates.device)
        if n_components == 1:
            return candidates[0], th.zeros(n_states, dtype=th.long, device=candidates.device)
        selector_probs = mixture.selector_log_probs.exp().T  # [M, B]
        eligible = selector_probs >= self.deterministic_selector_threshold
        eligible[selector_probs.argmax(0), states] = True

        q_values = self.critic.q_values_at_actions(observation, candidates)  # [M, B]
        best = q_values.masked_fill(~eligible, -th.inf).argmax(0)
        return candidates[best, states], best

    def act_with_log_prob(self, observation: PyTorchObs) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        Sample behaviour actions for data collection.

        :return: Raw actions [B, D] (Gaussian samples may leave [-1, 1]; the env gets them clipped), their log-density
            under the full mixture with pseudo-densities [B], and the chosen components [B].
        """
        with th.no_grad():
            mixture = self.actor(observation)
            actions, chosen = self.actor.sample(mixture, 1)
            return actions.squeeze(0), self.actor.log_prob(mixture, actions).squeeze(0), chosen.squeeze(0)

    def set_training_mode(self, mode: bool) -> None:
        self.actor.train(mode)
        self.critic.train(mode)
        self.actor_target.train(False)
        self.critic_target.train(False)
        self.training = mode


MlpPolicy = HMPPolicy


class MultiInputPolicy(HMPPolicy):
    """
    ``HMPPolicy`` for Dict observations: SB3's ``CombinedExtractor`` (an MLP-ready flattening of each vector key, a
    CNN for each image key, concatenated) feeds the selector and the components, and a second one feeds the critic.
    The parameters are those of ``HMPPolicy``.

    :param observation_space: A ``gymnasium.spaces.Dict`` observation space.
    :param action_space: Action space (a bounded Box).
    :param lr_schedule: Schedule of the policy learning rate.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] | None = None,
        components: str | list[dict[str, Any]] = "NKCD",
        selector: str = "conditional",
        selector_net_arch: list[int] | None = None,
        critic_net_arch: list[int] | None = None,
        critic_activation_fn: type[nn.Module] | None = None,
        critic_learning_rate: float | None = None,
        n_critics: int = 1,
        share_features_extractor: bool = False,
        ball_radius: float = DEFAULT_BALL_RADIUS,
        random_components_seed: int | None = None,
        deterministic_selector_threshold: float = 0.1,
        features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            components=components,
            selector=selector,
            selector_net_arch=selector_net_arch,
            critic_net_arch=critic_net_arch,
            critic_activation_fn=critic_activation_fn,
            critic_learning_rate=critic_learning_rate,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
            ball_radius=ball_radius,
            random_components_seed=random_components_seed,
            deterministic_selector_threshold=deterministic_selector_threshold,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )


class CnnPolicy(HMPPolicy):
    """
    ``HMPPolicy`` for image observations, as SB3's ``CnnPolicy`` of SAC: SB3's ``NatureCNN`` (three convolutions and a
    linear layer to 512 features) feeds the selector and the components, and a second one feeds the critic (HMP gives
    each its own extractor). The networks get the images channel-first (SB3 wraps an env of channel-last uint8 images in
    ``VecTransposeImage``) and divided by 255 (``normalize_images=True``); the replay buffer keeps them as uint8. The
    parameters are those of ``HMPPolicy``, plus ``ortho_init``.

    :param observation_space: An image Box: uint8 in [0, 255] (any dtype and bounds with ``normalize_images=False``),
        channel-first once wrapped, each side at least ``MIN_IMAGE_SIDE`` pixels.
    :param action_space: Action space (a bounded Box).
    :param lr_schedule: Schedule of the policy learning rate.
    :param ortho_init: Initialize the features extractors (of any class) orthogonally with gain sqrt(2) and zero
        biases, as SB3's ``ActorCriticPolicy`` (PPO, A2C) does with its ``ortho_init``; SAC's ``CnnPolicy`` keeps
        PyTorch's default initialization, which False restores. See ``make_features_extractor`` for why.
    :raises ValueError: With ``NatureCNN`` as the extractor, for observations it cannot take (SB3 only asserts, or fails
        inside a convolution for small images).
    """

    # NatureCNN's convolutions (kernel 8 stride 4, kernel 4 stride 2, kernel 3 stride 1) leave no pixel of a side
    # shorter than 36 pixels.
    MIN_IMAGE_SIDE = 36

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] | None = None,
        components: str | list[dict[str, Any]] = "NKCD",
        selector: str = "conditional",
        selector_net_arch: list[int] | None = None,
        critic_net_arch: list[int] | None = None,
        critic_activation_fn: type[nn.Module] | None = None,
        critic_learning_rate: float | None = None,
        n_critics: int = 1,
        share_features_extractor: bool = False,
        ball_radius: float = DEFAULT_BALL_RADIUS,
        random_components_seed: int | None = None,
        deterministic_selector_threshold: float = 0.1,
        features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        ortho_init: bool = True,
    ) -> None:
        if isinstance(features_extractor_class, type) and issubclass(features_extractor_class, NatureCNN):
            self.check_image_space(observation_space, normalize_images)
        # Set before HMPPolicy.__init__, which builds the networks.
        self.ortho_init = ortho_init
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            components=components,
            selector=selector,
            selector_net_arch=selector_net_arch,
            critic_net_arch=critic_net_arch,
            critic_activation_fn=critic_activation_fn,
            critic_learning_rate=critic_learning_rate,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
            ball_radius=ball_radius,
            random_components_seed=random_components_seed,
            deterministic_selector_threshold=deterministic_selector_threshold,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def make_features_extractor(self) -> BaseFeaturesExtractor:
        """
        :return: A new features extractor, orthogonally initialized if ``ortho_init``. At PyTorch's default
            initialization NatureCNN gives the images of different states nearly the same features (on the images of
            ``tests/hmp/image_envs.py`` their spread over states is a tenth of their mean, 0.7 to 0.85 of it
            orthogonally initialized), so the critic's Q-values hardly depend on the action until the CNN has learned
            to tell states apart, and HMP's policy settles on one constant action meanwhile. At the settings of the
            slow learning test in ``tests/hmp/test_cnn_policy.py``, seeds 0-2 returned -18.8, -14.4 and -19.3 after
            3000 env steps at the default initialization (doing nothing: -14.7), and -2.7, -2.0 and -13.5
            orthogonally initialized.
        """
        features_extractor = super().make_features_extractor()
        if self.ortho_init:
            features_extractor.apply(partial(self.init_weights, gain=np.sqrt(2)))
        return features_extractor

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(ortho_init=self.ortho_init)
        return data

    @classmethod
    def check_image_space(cls, observation_space: spaces.Space, normalize_images: bool) -> None:
        """
        :param observation_space: The space the policy is built for (channel-first, as SB3's wrapper leaves it).
        :param normalize_images: False skips the uint8 and [0, 255] checks (images already scaled), as SB3 does.
        :raises ValueError: Unless ``NatureCNN`` can take ``observation_space``, naming the fix.
        """
        if not (
            isinstance(observation_space, spaces.Box)
            and is_image_space(observation_space, check_channels=False, normalized_image=not normalize_images)
        ):
            raise ValueError(
                "HMP: CnnPolicy (SB3's NatureCNN) needs image observations, a Box of uint8 in [0, 255] of shape "
                f"(H, W, C) or (C, H, W), got {observation_space}. Use policy='MlpPolicy' for vector observations, "
                "'MultiInputPolicy' for Dict observations (it gives each image key a NatureCNN), or "
                "normalize_images=False for images already scaled to floats."
            )
        shape = observation_space.shape
        if min(shape[1:]) < cls.MIN_IMAGE_SIDE:
            raise ValueError(
                f"HMP: CnnPolicy (SB3's NatureCNN) needs images of at least {cls.MIN_IMAGE_SIDE} x {cls.MIN_IMAGE_SIDE} "
                f"pixels, got the shape {shape}, read as (C, H, W): its strided convolutions leave nothing of a smaller side. "
                "Enlarge the env's images (e.g. gymnasium.wrappers.ResizeObservation(env, (64, 64))), or pass your own "
                "features_extractor_class."
            )
