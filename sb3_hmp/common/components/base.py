"""The interface every low-level controller family implements, batched over a group of components."""

from abc import ABC, abstractmethod
from typing import ClassVar

import torch as th

from sb3_hmp.common.utils import inverse_softplus

# Distribution parameters of a group of G components: name -> tensor with leading shape [G, B, ...].
DistributionParams = dict[str, th.Tensor]


class ComponentFamily(ABC):
    """
    Distribution maths of one component family (Gaussian, Kumaraswamy, ...), vectorized over a group of ``G``
    components that share the family and head shape. All actions live in the normalized box [-1, 1]^D.

    A family exposes its distribution parameters as named groups (``parameter_names``); the MPO M-step decouples its
    KL trust region along each of them (eq. 8 of the HMP paper).

    :param action_dim: Number of action dimensions D.
    """

    parameter_names: ClassVar[tuple[str, ...]]
    is_discrete: ClassVar[bool] = False

    def __init__(self, action_dim: int) -> None:
        self.action_dim = action_dim

    @property
    @abstractmethod
    def raw_output_dim(self) -> int:
        """Number of network outputs per component that ``distribution_params`` turns into parameters."""

    @abstractmethod
    def distribution_params(self, raw: th.Tensor) -> DistributionParams:
        """
        :param raw: Network outputs of shape [G, B, raw_output_dim].
        :return: Named distribution parameters, each of shape [G, B, D, ...].
        """

    @abstractmethod
    def log_prob(self, params: DistributionParams, actions: th.Tensor) -> th.Tensor:
        """
        Log-density (pseudo-density for discrete families) of actions, summed over action dimensions.

        :param params: Parameters of G components for B states.
        :param actions: Actions of shape [N, B, D], possibly outside [-1, 1] (they are mapped into the support).
        :return: Log-densities of shape [G, N, B].
        """

    @abstractmethod
    def sample(self, params: DistributionParams, n_samples: int) -> th.Tensor:
        """
        :return: Samples of shape [G, n_samples, B, D] (no gradient).
        """

    @abstractmethod
    def mode(self, params: DistributionParams, edge_width: float) -> th.Tensor:
        """
        The most likely action of each component, per dimension, as the environment receives it (clipped to the box),
        so that it is an action the component takes. Each family states its rule: a Gaussian's mean unless the atom
        that clipping puts on an edge holds more probability than the heaviest ball of radius ``edge_width`` inside
        the box (``edge_or_interior_mode``), a Kumaraswamy's density argmax (for a U shape, the edge whose ball of
        width ``edge_width`` holds more mass), a discrete head's most likely bin.

        :param params: Parameters of G components for B states.
        :param edge_width: The resolution at which continuous mass is weighed against atoms, in action units (the
            pseudo-densities' ball radius).
        :return: Shape [G, B, D], inside [-1, 1].
        """

    @abstractmethod
    def kl_divergence(self, params_p: DistributionParams, params_q: DistributionParams) -> th.Tensor:
        """
        KL(p || q) of every action dimension's distribution (each dimension has its own trust region, as in Acme's
        ``per_dim_constraining``).

        :return: Shape [G, B, D].
        """

    def decoupled_kl_divergence(self, target: DistributionParams, online: DistributionParams, name: str) -> th.Tensor:
        """
        KL(target || decoupled) of the M-step's variant with parameter ``name`` online and the others at their target
        values (eq. 8), per action dimension. A family whose variants have a cheaper form than its general KL
        overrides this.

        :param target: Target-network parameters (no gradient).
        :param online: Online-network parameters.
        :param name: The parameter group that is online.
        :return: Shape [G, B, D].
        """
        return self.kl_divergence(target, with_online_parameter(target, online, name))

    def initial_raw_bias(self, spec: dict) -> th.Tensor:
        """
        Bias of the output layer, so that the component starts at its configured initial spread.

        :param spec: The validated component spec (see ``sb3_hmp.hmp.component_specs``).
        :return: Shape [raw_output_dim].
        """
        return th.zeros(self.raw_output_dim)


def edge_or_interior_mode(
    lower_atom: th.Tensor, upper_atom: th.Tensor, interior_ball_mass: th.Tensor, interior_mode: th.Tensor
) -> th.Tensor:
    """
    Per dimension, the most likely of three outcomes of an action clipped to [-1, 1]: the atom at -1, the atom at
    +1, or the heaviest ball of the pseudo-densities' radius inside the box, where the density's own mode stands for
    it (see ``GaussianFamily.mode``). Ties go to the interior, then to the upper edge.

    :param lower_atom: P(a <= -1), the mass that clipping puts on -1, any shape.
    :param upper_atom: P(a >= 1), same shape.
    :param interior_ball_mass: Mass of the heaviest ball (c - radius, c + radius) inside the box, atoms excluded,
        same shape.
    :param interior_mode: The density's mode, same shape (clamped into the box).
    :return: -1, +1 or the interior mode, element-wise.
    """
    edge = th.where(upper_atom >= lower_atom, th.ones_like(interior_mode), -th.ones_like(interior_mode))
    edge_mass = th.maximum(lower_atom, upper_atom)
    return th.where(interior_ball_mass >= edge_mass, interior_mode.clamp(-1.0, 1.0), edge)


def with_online_parameter(target: DistributionParams, online: DistributionParams, name: str) -> DistributionParams:
    """
    The decoupled distribution of MPO: every parameter at its target value except ``name``, which is online.

    :param target: Target-network parameters (no gradient).
    :param online: Online-network parameters.
    :param name: The parameter group that stays online.
    :return: The mixed parameter dictionary.
    """
    mixed = dict(target)
    mixed[name] = online[name]
    return mixed


def mean_and_std(raw: th.Tensor, action_dim: int, min_std: float) -> DistributionParams:
    """
    Location-scale heads (Gaussian, discrete Gaussian): the first D outputs are the mean, the last D give
    std = softplus(raw) + min_std.
    """
    mean, raw_std = raw.split(action_dim, dim=-1)
    return {"mean": mean, "std": th.nn.functional.softplus(raw_std) + min_std}


def mean_and_std_initial_bias(action_dim: int, init_std: float, min_std: float) -> th.Tensor:
    """:return: The output bias that makes ``mean_and_std`` start at mean 0 and std ``init_std``."""
    bias = th.zeros(2 * action_dim)
    bias[action_dim:] = inverse_softplus(init_std - min_std)
    return bias
