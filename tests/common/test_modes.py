"""
The Gaussian's mode against brute force: the environment receives the sampled action clipped to [-1, 1], which has
atoms at -1 and +1; the mode must be the outcome that holds the most clipped samples, among the two atoms and the
heaviest ball of the pseudo-densities' radius inside the box.
"""

import numpy as np
import pytest
import torch as th

from sb3_hmp.common.components.gaussian import GaussianFamily

RADIUS = 0.1
N_SAMPLES = 1_000_000
# Resolution of the brute-force histogram, and the radius of the narrow balls that check an interior mode is where the
# clipped samples are densest.
GRID_STEP = 1e-3
NARROW_RADIUS = 0.01


def _window_masses(interior: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """
    :return: The centres of every window (c - radius, c + radius) inside the box on a grid of step ``GRID_STEP``,
        and the fraction of all samples each holds (``interior`` are the samples strictly inside the box).
    """
    n_cells = round(2.0 / GRID_STEP)
    counts, _ = np.histogram(interior, bins=n_cells, range=(-1.0, 1.0))
    cumulative = np.concatenate([[0], np.cumsum(counts)])
    width = round(2 * radius / GRID_STEP)
    masses = (cumulative[width:] - cumulative[:-width]) / N_SAMPLES
    centres = -1.0 + radius + GRID_STEP * np.arange(masses.size)
    return centres, masses


def _brute_force_outcomes(mean: float, std: float) -> dict[str, float]:
    """:return: The fraction of clipped samples at each atom, and in the heaviest interior ball of radius RADIUS."""
    clipped = np.clip(np.random.default_rng(0).normal(mean, std, N_SAMPLES), -1.0, 1.0)
    interior = clipped[np.abs(clipped) < 1.0]
    return {
        "lower": float((clipped == -1.0).mean()),
        "upper": float((clipped == 1.0).mean()),
        "interior": float(_window_masses(interior, RADIUS)[1].max()),
    }


def _sampling_tolerance(mass: float) -> float:
    # Four standard errors of a frequency over N_SAMPLES, plus the grid's discretization of a window.
    return 4.0 * np.sqrt(max(mass, 1e-4) * (1.0 - mass) / N_SAMPLES) + 1e-3


@pytest.mark.parametrize(
    "mean, std, expected",
    [
        (0.95, 0.01, "interior"),  # 68% of its actions lie within 0.01 of 0.95, none at +1
        (-0.95, 0.01, "interior"),
        (0.92, 0.05, "interior"),  # 5.5% at +1, 94% in (0.8, 1)
        (0.0, 2.0, "edge"),  # 62% of its actions are exactly -1 or +1, 31% each
        (0.5, 0.1, "interior"),
        (1.5, 0.3, "upper"),
        (0.0, 0.5, "interior"),
        (0.0, 0.7, "interior"),  # 11% in (-0.1, 0.1), 7.7% at each edge
        (0.0, 1.0, "edge"),  # the default initial spread: 16% at each edge, 8% in (-0.1, 0.1)
        (0.9, 0.2, "interior"),  # 38% in (0.8, 1), 31% at +1
        (0.95, 0.2, "upper"),  # 40% at +1, 37% in (0.8, 1)
        (1.7, 0.2, "upper"),
        (0.5, 3.0, "upper"),
        (-0.2, 5.0, "lower"),
    ],
)
def test_gaussian_mode_is_the_clipped_outcome_with_the_most_samples(mean, std, expected):
    outcomes = _brute_force_outcomes(mean, std)
    best = max(outcomes, key=outcomes.__getitem__)
    assert best == expected or (expected == "edge" and best in ("lower", "upper"))

    family = GaussianFamily(1)
    params = {"mean": th.tensor([[[mean]]]), "std": th.tensor([[[std]]])}
    mode = family.mode(params, RADIUS).item()
    chosen = {-1.0: "lower", 1.0: "upper"}.get(mode, "interior")
    # Where two outcomes tie (the atoms of a centred Gaussian), either is right: the chosen one must hold the most
    # samples up to sampling error, and exactly the most where the others are clearly lighter.
    assert outcomes[chosen] >= outcomes[best] - _sampling_tolerance(outcomes[best])
    if chosen == "interior":
        clipped = np.clip(np.random.default_rng(1).normal(mean, std, N_SAMPLES), -1.0, 1.0)
        interior = clipped[np.abs(clipped) < 1.0]
        # An action inside a heaviest ball (several may tie up to sampling error) ...
        centres, masses = _window_masses(interior, RADIUS)
        around_mode = masses[np.abs(centres - mode) <= RADIUS]
        assert around_mode.max() >= masses.max() - _sampling_tolerance(masses.max())
        # ... where the clipped samples are densest at a finer radius too.
        narrow_mass = float((np.abs(interior - mode) < NARROW_RADIUS).sum() / N_SAMPLES)
        densest = float(_window_masses(interior, NARROW_RADIUS)[1].max())
        assert narrow_mass >= densest - _sampling_tolerance(densest)


def test_gaussian_mode_is_computed_per_dimension_and_component():
    # Cases of the brute-force test above, with their outcomes there.
    means = th.tensor([0.95, 1.5, -0.2, 0.0, 0.95])
    stds = th.tensor([0.01, 0.3, 5.0, 0.5, 0.2])
    expected = th.tensor([0.95, 1.0, -1.0, 0.0, 1.0])
    # Two components, three states: each (component, state) row holds the five dimensions in its own order.
    index = th.stack([th.roll(th.arange(5), shift) for shift in range(6)]).view(2, 3, 5)
    modes = GaussianFamily(5).mode({"mean": means[index], "std": stds[index]}, RADIUS)
    assert modes.shape == (2, 3, 5)
    np.testing.assert_allclose(modes.numpy(), expected[index].numpy(), atol=1e-6)
