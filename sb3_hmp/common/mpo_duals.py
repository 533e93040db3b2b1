"""The dual variables of MPO: the E-step temperatures and one Lagrange multiplier per KL constraint."""

import torch as th
from torch import nn

from sb3_hmp.common.mpo_losses import MIN_LOG_DUAL, dual_value, inverse_dual_value


class MPODuals(nn.Module):
    """
    Log-parameterized dual variables, each read through ``dual_value`` (softplus + 1e-8) so it stays positive.

    :param initial_temperature: Initial eta of the E-step (eq. 5).
    :param initial_penalty_temperature: Initial temperature of the MO-MPO action penalty.
    :param initial_multipliers: Initial lambda_p of every KL constraint (eq. 8).
    """

    def __init__(
        self, initial_temperature: float, initial_penalty_temperature: float, initial_multipliers: list[float]
    ) -> None:
        super().__init__()
        self.log_temperature = nn.Parameter(th.tensor([inverse_dual_value(initial_temperature)]))
        self.log_penalty_temperature = nn.Parameter(th.tensor([inverse_dual_value(initial_penalty_temperature)]))
        self.log_multipliers = nn.Parameter(th.tensor([inverse_dual_value(value) for value in initial_multipliers]))

    def temperature(self) -> th.Tensor:
        """:return: eta, shape [1]."""
        return dual_value(self.log_temperature)

    def penalty_temperature(self) -> th.Tensor:
        """:return: The action-penalty temperature, shape [1]."""
        return dual_value(self.log_penalty_temperature)

    def multipliers(self) -> th.Tensor:
        """:return: lambda_p of every constraint, shape [P]."""
        return dual_value(self.log_multipliers)

    def gradient(self) -> th.Tensor:
        """:return: The gradients of all log-parameters, flattened (zeros where none was computed)."""
        return th.cat(
            [th.zeros_like(param).reshape(-1) if param.grad is None else param.grad.reshape(-1) for param in self.parameters()]
        )

    def project_(self) -> None:
        """Clip the log-parameters from below after each step (Acme's projection), so no dual vanishes."""
        with th.no_grad():
            for parameter in self.parameters():
                parameter.clamp_(min=MIN_LOG_DUAL)
