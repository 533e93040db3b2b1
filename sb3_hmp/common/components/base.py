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
    def point_action(self, params: DistributionParams) -> th.Tensor:
        """
        The one action of each component that ``predict(deterministic=True)`` may take, as the environment receives it
        (inside the box): a Gaussian's clipped mean, a Kumaraswamy's median, a discrete head's most likely bin. Each is
        continuous in the parameters wherever the family allows (a bin choice jumps where two bins tie), so that a
        wide component acts at its centre, as SB3's SAC and Acme's MPO do, and not at an edge.

        :param params: Parameters of G components for B states.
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
