"""
The M-step's drift without reward: with flat E-step weights and actions sampled from the mixture itself, the expected
score E_a[d/d theta log pi(a|s)] of every parameter theta of the mixture is zero when pi samples from the density that
scores it. This script estimates it by Monte Carlo at the initialization of a mixture, one independent state per
sample, and prints mean, standard error and z = mean / SE per component parameter (averaged over action dimensions;
categorical logits per bin, since their sum over bins is zero by construction).

Usage: python scripts/score_drift.py [--components NC2 NKCD random:10] [--states 20000] [--action-dim 2] [--seed 0]
"""

import argparse
from dataclasses import dataclass

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import FlattenExtractor

from sb3_hmp.hmp.component_specs import resolve_components
from sb3_hmp.hmp.policies import MixtureActor, MixtureDistribution

OBSERVATION_DIM = 3


@dataclass(frozen=True)
class DriftRow:
    """The Monte Carlo expected score of one parameter (``index``: the bin of a categorical, else -1)."""

    component: str
    parameter: str
    index: int
    mean: float
    standard_error: float

    @property
    def z(self) -> float:
        return self.mean / max(self.standard_error, 1e-12)


def score_drift(components: str, action_dim: int = 2, n_states: int = 20_000, seed: int = 0) -> list[DriftRow]:
    """
    :param components: A preset or ``"random:K"``.
    :param action_dim: Action dimensions D.
    :param n_states: Independent states, one action sampled from the mixture in each.
    :param seed: Seed of the networks, the random components and the samples.
    :return: One row per selector logit, per component parameter and (for categorical logits) per bin.
    """
    th.manual_seed(seed)
    observation_space = spaces.Box(-1, 1, (OBSERVATION_DIM,), np.float32)
    specs = resolve_components(components, seed)
    actor = MixtureActor(FlattenExtractor(observation_space), OBSERVATION_DIM, action_dim, specs)
    with th.no_grad():
        mixture = actor(th.rand(n_states, OBSERVATION_DIM) * 2 - 1)
    selector_logits = mixture.selector_log_probs.clone().requires_grad_(True)
    group_params = [
        {key: value.clone().requires_grad_(True) for key, value in params.items()} for params in mixture.group_params
    ]
    scored = MixtureDistribution(selector_logits.log_softmax(-1), group_params)
    actions, _ = actor.sample(scored, 1)
    log_probs = actor.log_prob(scored, actions)  # [1, B]: each state's log-density is a function of its own leaves only
    leaves = [selector_logits] + [value for params in group_params for value in params.values()]
    gradients = th.autograd.grad(log_probs.sum(), leaves)
    names = actor.component_names()
    rows = [_row("selector", f"logit/{names[i]}", -1, gradients[0][:, i]) for i in range(actor.n_components)]
    position, offset = 1, 0
    for params, size in zip(group_params, actor.group_sizes, strict=True):
        for key in params:
            gradient = gradients[position]  # [G, B, D, ...]
            position += 1
            for member in range(size):
                per_state = gradient[member]
                if per_state.dim() == 3:  # categorical logits [B, D, K]: one row per bin, pooled over dimensions
                    rows += [
                        _row(names[offset + member], key, k, per_state[..., k].mean(-1)) for k in range(per_state.shape[-1])
                    ]
                else:
                    rows.append(_row(names[offset + member], key, -1, per_state.mean(-1)))
        offset += size
    return rows


def _row(component: str, parameter: str, index: int, per_state: th.Tensor) -> DriftRow:
    values = per_state.double()
    return DriftRow(component, parameter, index, values.mean().item(), (values.std() / values.numel() ** 0.5).item())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--components", nargs="+", default=["NC2", "NKCD", "random:10"])
    parser.add_argument("--states", type=int, default=20_000)
    parser.add_argument("--action-dim", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)
    for components in args.components:
        rows = score_drift(components, args.action_dim, args.states, args.seed)
        print(f"\n{components}: {args.states} states, D = {args.action_dim}, max |z| = {max(abs(r.z) for r in rows):.1f}")
        print("| component | parameter | bin | mean score | SE | z |\n|---|---|---:|---:|---:|---:|")
        for row in rows:
            bin_label = "" if row.index < 0 else str(row.index)
            numbers = f"{row.mean:+.4f} | {row.standard_error:.4f} | {row.z:+.1f}"
            print(f"| {row.component} | {row.parameter} | {bin_label} | {numbers} |")


if __name__ == "__main__":
    main()
