"""
The M-step's drift without reward: with flat E-step weights and actions sampled from the mixture itself, the expected
score E_a[d/d theta log pi(a|s)] of every parameter theta of the mixture is zero when pi samples from the density that
scores it. This script estimates it by Monte Carlo at the initialization of a mixture, one independent state per
sample, and prints mean, standard error and z = mean / SE per component parameter (averaged over action dimensions;
categorical logits per bin, since their sum over bins is zero by construction).

``--grid`` measures single components instead, away from their initialization: the Kumaraswamy over a, b in
[MIN_CONCENTRATION, 5], Gaussians with small and large sigma and means near or past the edges, and the discrete heads
at their extremes (``GRID``, which ``tests/scripts/test_score_drift.py`` checks); the score is the gradient with
respect to the distribution parameters (a, b, mean, std, logits), one sample per state.

Usage: python scripts/score_drift.py [--components NC2 NKCD random:10] [--states 20000] [--action-dim 2] [--seed 0]
       python scripts/score_drift.py --grid [--samples 200000] [--seed 0] [--float64]
"""

import argparse
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import FlattenExtractor

from sb3_hmp.common.components import (
    CategoricalFamily,
    ComponentFamily,
    DiscreteGaussianFamily,
    GaussianFamily,
    KumaraswamyFamily,
)
from sb3_hmp.common.components.discrete_gaussian import MIN_STD as DISCRETE_GAUSSIAN_MIN_STD
from sb3_hmp.common.components.kumaraswamy import MIN_CONCENTRATION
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


@dataclass(frozen=True)
class GridPoint:
    """
    One component at fixed distribution parameters: each is a scalar, or one value per bin (categorical logits).
    """

    label: str
    family: ComponentFamily
    params: dict[str, float | tuple[float, ...]]


def _kumaraswamy_grid() -> list[GridPoint]:
    # Every corner of [MIN_CONCENTRATION, 5]^2 and the points the review measured: small a piles mass on the lower edge,
    # small b on the upper one, where float rounding puts samples exactly on -1 or +1.
    low = MIN_CONCENTRATION
    values = (low, 0.3, 1.0, 5.0)
    pairs = [(a, b) for a in values for b in values] + [(0.4, 1.0), (1.0, 0.25), (0.5, 0.5), (2.0, 3.0)]
    return [GridPoint(f"kumaraswamy a={a:g} b={b:g}", KumaraswamyFamily(1), {"a": a, "b": b}) for a, b in pairs]


def _gaussian_grid() -> list[GridPoint]:
    points = []
    for std in (0.05, 1.0, 3.0):
        for mean in (0.0, -0.95, 0.95, -1.5, 1.5):
            points.append(GridPoint(f"gaussian mean={mean:g} std={std:g}", GaussianFamily(1), {"mean": mean, "std": std}))
    return points


def _discrete_grid() -> list[GridPoint]:
    # Near-one-hot logits still leave each rare bin ~180 hits in 200k samples, so that its standard error is estimated.
    near_one_hot = 7.0
    categorical = [
        ("edge bin", 5, (near_one_hot, 0.0, 0.0, 0.0, 0.0)),
        ("middle bin", 5, (0.0, 0.0, near_one_hot, 0.0, 0.0)),
        ("bang-bang", 2, (0.0, near_one_hot)),
    ]
    discrete_gaussian = [
        # At the smallest std a bin centre holds all the mass: every score is exactly 0.
        (5, 1.0, DISCRETE_GAUSSIAN_MIN_STD),
        # A tiny std between two centres: two bins, scores of +-0.25 / std^2.
        (5, 0.2501, 0.01),
        (9, -1.5, 0.3),
        (5, 0.0, 3.0),
    ]
    points = [
        GridPoint(f"categorical {name} K={n_bins}", CategoricalFamily(1, n_bins, 0.1), {"logits": logits})
        for name, n_bins, logits in categorical
    ]
    points += [
        GridPoint(
            f"discrete_gaussian K={n_bins} mean={mean:g} std={std:g}",
            DiscreteGaussianFamily(1, n_bins, 0.1),
            {"mean": mean, "std": std},
        )
        for n_bins, mean, std in discrete_gaussian
    ]
    return points


GRID: list[GridPoint] = _kumaraswamy_grid() + _gaussian_grid() + _discrete_grid()


def component_score_drift(
    point: GridPoint, n_samples: int = 200_000, seed: int = 0, dtype: th.dtype = th.float32
) -> list[DriftRow]:
    """
    The flat-weight expected score of one component at fixed parameters, one action dimension, one sample per state.

    :param point: The family and its parameters.
    :param n_samples: Independent samples (states with the same parameters).
    :param seed: Offset by a checksum of the label and seeded here, so that a point's estimate depends neither on
        which points ran before it nor on its place in the grid, and distinct points draw independent samples.
    :param dtype: Of the parameters, hence of the samples and of the scoring.
    :return: One row per parameter (per bin for categorical logits), the score taken with respect to it.
    """
    th.manual_seed(seed + zlib.crc32(point.label.encode()))
    params = {
        name: th.tensor(value, dtype=dtype).expand(1, n_samples, 1, *th.tensor(value).shape).clone().requires_grad_(True)
        for name, value in point.params.items()
    }
    actions = point.family.sample(params, 1)[0]  # [1, B, 1]: one action per state
    log_probs = point.family.log_prob(params, actions)  # [1, 1, B]
    gradients = th.autograd.grad(log_probs.sum(), list(params.values()))
    rows = []
    for name, gradient in zip(params, gradients, strict=True):
        per_state = gradient[0, :, 0]
        if per_state.dim() == 2:  # one logit per bin
            rows += [_row(point.label, name, k, per_state[:, k]) for k in range(per_state.shape[-1])]
        else:
            rows.append(_row(point.label, name, -1, per_state))
    return rows


def grid_score_drift(points: Sequence[GridPoint], n_samples: int, seed: int, dtype: th.dtype) -> list[DriftRow]:
    """:return: ``component_score_drift`` of every point, concatenated."""
    return [row for point in points for row in component_score_drift(point, n_samples, seed, dtype)]


def _print_rows(rows: list[DriftRow]) -> None:
    print("| component | parameter | bin | mean score | SE | z |\n|---|---|---:|---:|---:|---:|")
    for row in rows:
        bin_label = "" if row.index < 0 else str(row.index)
        numbers = f"{row.mean:+.4g} | {row.standard_error:.3g} | {row.z:+.1f}"
        print(f"| {row.component} | {row.parameter} | {bin_label} | {numbers} |")


def _row(component: str, parameter: str, index: int, per_state: th.Tensor) -> DriftRow:
    values = per_state.double()
    return DriftRow(component, parameter, index, values.mean().item(), (values.std() / values.numel() ** 0.5).item())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--components", nargs="+", default=["NC2", "NKCD", "random:10"])
    parser.add_argument("--states", type=int, default=20_000)
    parser.add_argument("--action-dim", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--grid", action="store_true", help="single components over GRID instead of mixtures")
    parser.add_argument("--samples", type=int, default=200_000, help="samples per grid point")
    parser.add_argument("--float64", action="store_true", help="grid points in float64 (default float32)")
    args = parser.parse_args()
    th.set_num_threads(1)
    if args.grid:
        dtype = th.float64 if args.float64 else th.float32
        rows = grid_score_drift(GRID, args.samples, args.seed, dtype)
        print(f"{len(GRID)} grid points, {args.samples} samples each, {dtype}, max |z| = {max(abs(r.z) for r in rows):.1f}")
        _print_rows(rows)
        return
    for components in args.components:
        rows = score_drift(components, args.action_dim, args.states, args.seed)
        print(f"\n{components}: {args.states} states, D = {args.action_dim}, max |z| = {max(abs(r.z) for r in rows):.1f}")
        _print_rows(rows)


if __name__ == "__main__":
    main()
