"""Eq. (9) on hand-picked actions, in and out of the support, and sampling from it."""

import math

import pytest
import torch as th

from sb3_hmp.common.pseudo_density import LOG_DENSITY_FLOOR, bin_centres, log_pseudo_density, sample_in_balls

PROBABILITIES = th.tensor([0.1, 0.2, 0.3, 0.15, 0.25], dtype=th.float64)  # bins at -1, -0.5, 0, 0.5, 1


@pytest.mark.parametrize(
    "action, expected",
    [
        (0.0, math.log(0.3 / 0.2)),  # centre of an interior ball of length 2 delta
        (0.07, math.log(0.3 / 0.2)),
        (-0.43, math.log(0.2 / 0.2)),
        (0.6, math.log(0.15 / 0.2)),  # on the edge of the ball around 0.5 (closed ball)
        (0.3, LOG_DENSITY_FLOOR),  # between balls: outside the support
        (-0.25, LOG_DENSITY_FLOOR),
        (0.95, math.log(0.25 / 0.1)),  # end balls are cut by the box to length delta
        (-1.0, math.log(0.1 / 0.1)),
        (1.0, math.log(0.25 / 0.1)),  # the box's edge belongs to the end ball
        (1.05, LOG_DENSITY_FLOOR),  # beyond the box: outside the support, not clipped into the end ball
        (-3.0, LOG_DENSITY_FLOOR),
    ],
)
def test_pseudo_density_on_hand_picked_actions(action, expected):
    value = log_pseudo_density(PROBABILITIES.log(), th.tensor(action, dtype=th.float64), bin_centres(5).double(), 0.1)
    assert value.item() == pytest.approx(expected, abs=1e-6)


def test_bang_bang_support_covers_only_the_ends():
    log_probs = th.tensor([0.4, 0.6], dtype=th.float64).log()
    centres = bin_centres(2).double()
    actions = th.tensor([-1.0, -0.9, -0.89, 0.0, 0.9, 1.0, 2.0], dtype=th.float64)
    values = log_pseudo_density(log_probs, actions, centres, 0.1)
    expected = [
        math.log(4),
        math.log(4),
        LOG_DENSITY_FLOOR,
        LOG_DENSITY_FLOOR,
        math.log(6),
        math.log(6),
        LOG_DENSITY_FLOOR,
    ]
    assert values.tolist() == pytest.approx(expected, abs=1e-6)


def test_overlapping_balls_add_their_probabilities():
    # 21 bins are 0.1 apart, so balls of radius 0.1 overlap and an action can sit in two of them.
    centres = bin_centres(21).double()
    log_probs = th.full((21,), 1 / 21, dtype=th.float64).log()
    value = log_pseudo_density(log_probs, th.tensor(0.05, dtype=th.float64), centres, 0.1)
    assert value.item() == pytest.approx(math.log(2 * (1 / 21) / 0.2), abs=1e-9)
    value = log_pseudo_density(log_probs, th.tensor(0.97, dtype=th.float64), centres, 0.1)
    assert value.item() == pytest.approx(math.log(1 / 21 / 0.1 + 1 / 21 / 0.2), abs=1e-9)


def test_gradient_is_finite_outside_the_support():
    log_probs = th.tensor([0.4, 0.6]).log().requires_grad_(True)
    log_pseudo_density(log_probs.log_softmax(-1), th.tensor([0.0, 0.95]), bin_centres(2), 0.1).sum().backward()
    assert th.isfinite(log_probs.grad).all()


@pytest.mark.parametrize("n_bins", [2, 5, 9])
def test_samples_in_balls_follow_the_pseudo_density(n_bins):
    # Draws of bins then uniform points must have eq. (9)'s density: compare a histogram with the density itself.
    generator_state = th.random.get_rng_state()
    th.manual_seed(0)
    centres = bin_centres(n_bins).double()
    probabilities = th.linspace(1.0, 2.0, n_bins, dtype=th.float64)
    probabilities /= probabilities.sum()
    chosen = centres[th.multinomial(probabilities, 400_000, replacement=True)]
    samples = sample_in_balls(chosen, 0.1)
    th.random.set_rng_state(generator_state)
    assert samples.abs().max() < 1.0  # never on the edge of the box
    edges = th.linspace(-1.0, 1.0, 401, dtype=th.float64)
    counts = th.histogram(samples, edges).hist
    midpoints = (edges[1:] + edges[:-1]) / 2
    expected = log_pseudo_density(probabilities.log(), midpoints, centres, 0.1).exp() * (2.0 / 400) * samples.numel()
    expected = th.where(expected < 1e-3 * samples.numel() * 1e-8, th.zeros_like(expected), expected)
    standard_error = expected.sqrt().clamp(min=1.0)
    assert ((counts - expected).abs() <= 5 * standard_error).all()
