"""Categorical controllers: free logits per action dimension over evenly spaced bins."""

from typing import ClassVar

import torch as th

from sb3_hmp.common.components.base import DistributionParams
from sb3_hmp.common.components.discrete import DiscreteFamily, normalize_bin_logits


class CategoricalFamily(DiscreteFamily):
    """Independent categorical per dimension with free logits, initialized uniform; ``n_bins=2`` is bang-bang."""

    parameter_names: ClassVar[tuple[str, ...]] = ("logits",)

    @property
    def raw_output_dim(self) -> int:
        return self.action_dim * self.n_bins

    def distribution_params(self, raw: th.Tensor) -> DistributionParams:
        return {"logits": raw.unflatten(-1, (self.action_dim, self.n_bins))}

    def bin_log_probs(self, params: DistributionParams) -> th.Tensor:
        return normalize_bin_logits(params["logits"])
