"""Eq. (9) on hand-picked actions, in and out of the support, and sampling from it."""

import itertools
import math

import pytest
import torch as th

from sb3_hmp.common.pseudo_density import (
    LOG_DENSITY_FLOOR,
    bin_centres,
    gather_bins,
    log_pseudo_density,
    sample_in_balls,
    summed_log_pseudo_density,
)
from tests.inductor import needs_cpp_compiler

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


def _reference_log_pseudo_density(logits: th.Tensor, action: float, n_bins: int, radius: float) -> th.Tensor:
    """Eq. (9) term by term in float64, with no floor: log sum_k p_k 1[|a - c_k| <= radius] / |ball_k in box|."""
    centres = [-1.0 + 2.0 * k / (n_bins - 1) for k in range(n_bins)]
    indicators = th.tensor([float(abs(action - c) <= radius) for c in centres], dtype=th.float64)
    lengths = th.tensor([min(c + radius, 1.0) - max(c - radius, -1.0) for c in centres], dtype=th.float64)
    return (logits.double().softmax(-1) * indicators / lengths).sum().log()


@pytest.mark.parametrize("action", [0.03, 0.05, 0.08])
def test_overlapping_balls_keep_the_gradient_of_an_improbable_bin(action):
    # 21 bins at radius 0.1: the action lies only in the balls of the bins at 0 and 0.1, both of probability ~1e-19,
    # so its density lies far below the floor, yet it is inside the support and must score (and train) as such.
    n_bins = 21
    logits = th.zeros(n_bins)
    logits[[10, 11]] = -40.0
    logits.requires_grad_(True)
    value = log_pseudo_density(logits.log_softmax(-1), th.tensor(action), bin_centres(n_bins), 0.1)
    (gradient,) = th.autograd.grad(value, logits)
    reference_logits = logits.detach().double().requires_grad_(True)
    reference = _reference_log_pseudo_density(reference_logits, action, n_bins, 0.1)
    (reference_gradient,) = th.autograd.grad(reference, reference_logits)
    assert reference.item() < LOG_DENSITY_FLOOR - 20.0
    assert value.item() == pytest.approx(reference.item(), rel=1e-6)
    assert gradient.abs().max() > 0.1
    assert gradient.tolist() == pytest.approx(reference_gradient.tolist(), abs=1e-5)


def test_overlapping_balls_score_a_single_improbable_ball_exactly():
    # 13 bins are 1/6 apart: balls of radius 0.1 overlap, and 0.02 lies only in the ball around 0. Its bin's
    # log-probability, -1e5, is the score (minus the ball's log-length), with no other bin contributing.
    bin_log_probs = th.full((13,), math.log(1 / 12))
    bin_log_probs[6] = -1e5
    bin_log_probs.requires_grad_(True)
    value = log_pseudo_density(bin_log_probs, th.tensor(0.02), bin_centres(13), 0.1)
    (gradient,) = th.autograd.grad(value, bin_log_probs)
    assert value.item() == pytest.approx(-1e5 - math.log(0.2), rel=1e-6)
    assert gradient.tolist() == pytest.approx([0.0] * 6 + [1.0] + [0.0] * 6, abs=1e-6)


@pytest.mark.parametrize("action", [1.05, -1.2, -3.0])
def test_overlapping_balls_floor_actions_outside_every_ball(action):
    # With overlapping balls the union covers the box, so only actions beyond it are outside every ball.
    logits = th.zeros(21, requires_grad=True)
    value = log_pseudo_density(logits.log_softmax(-1), th.tensor(action), bin_centres(21), 0.1)
    (gradient,) = th.autograd.grad(value, logits)
    assert value.item() == pytest.approx(LOG_DENSITY_FLOOR, abs=1e-6)
    assert gradient.tolist() == [0.0] * 21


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


@pytest.mark.parametrize(
    "table_shape, index_shape",
    [
        ((3, 1, 4, 2, 5), (3, 6, 4, 2)),  # components x 1 x states x dims: the M-step's shapes
        ((1, 4, 2, 5), (6, 4, 2)),  # one fewer leading dimension than the indices
        ((4, 2, 5), (4, 2)),  # nothing to broadcast
        ((3, 1, 4, 1, 5), (3, 6, 4, 2)),  # two broadcast dimensions, not next to each other
    ],
)
def test_gather_bins_picks_each_index_and_accumulates_its_gradient_into_the_table(table_shape, index_shape):
    generator = th.Generator().manual_seed(0)
    table = th.randn(table_shape, generator=generator, dtype=th.float64, requires_grad=True)
    indices = th.randint(0, table_shape[-1], index_shape, generator=generator)
    upstream = th.randn(index_shape, generator=generator, dtype=th.float64)
    gathered = gather_bins(table, indices)
    (gathered * upstream).sum().backward()
    # Brute force: every element of the output looks up its own bin, and d/d table sums the upstream gradients of
    # every element that looked a bin up.
    padded_shape = (1,) * (len(index_shape) - len(table_shape) + 1) + table_shape
    table_values = table.detach().reshape(padded_shape)
    expected = th.zeros(index_shape, dtype=th.float64)
    expected_gradient = th.zeros(padded_shape, dtype=th.float64)
    for position in itertools.product(*(range(size) for size in index_shape)):
        source = tuple(0 if padded_shape[dim] == 1 else coordinate for dim, coordinate in enumerate(position))
        expected[position] = table_values[(*source, indices[position])]
        expected_gradient[(*source, indices[position])] += upstream[position]
    assert th.equal(gathered, expected)
    th.testing.assert_close(table.grad, expected_gradient.reshape(table_shape), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n_bins", [2, 5, 21])  # 21 bins at radius 0.1 overlap
def test_summed_pseudo_density_of_a_batch_is_the_term_by_term_sum_over_dimensions(n_bins):
    # Components x samples x states x dimensions, with actions inside balls, between them, on the box's edges and
    # beyond it: each component's score is the sum over dimensions of eq. (9) term by term (the floor where an action
    # lies in no ball), and so is its gradient.
    generator = th.Generator().manual_seed(n_bins)
    n_components, n_samples, n_states, n_dims = 2, 4, 3, 2
    logits = th.randn(n_components, 1, n_states, n_dims, n_bins, generator=generator, requires_grad=True)
    centres = bin_centres(n_bins)
    choices = th.cat([centres + 0.05, centres - 0.08, th.tensor([-1.0, 1.0, 1.3, -2.0, 0.45, -0.33])])
    actions = choices[th.randint(0, len(choices), (n_samples, n_states, n_dims), generator=generator)]
    upstream = th.randn(n_components, n_samples, n_states, generator=generator)
    value = summed_log_pseudo_density(logits.log_softmax(-1), actions, centres, 0.1)
    (gradient,) = th.autograd.grad((value * upstream).sum(), logits)

    reference_logits = logits.detach().double().requires_grad_(True)
    reference = th.zeros(n_components, n_samples, n_states, dtype=th.float64)
    for g, n, state, dim in itertools.product(range(n_components), range(n_samples), range(n_states), range(n_dims)):
        action = actions[n, state, dim].item()
        term = _reference_log_pseudo_density(reference_logits[g, 0, state, dim], action, n_bins, 0.1)
        reference[g, n, state] += term if abs(action) <= 1.0 and th.isfinite(term) else LOG_DENSITY_FLOOR
    (reference_gradient,) = th.autograd.grad((reference * upstream.double()).sum(), reference_logits)
    th.testing.assert_close(value.double(), reference, rtol=1e-5, atol=1e-4)
    th.testing.assert_close(gradient.double(), reference_gradient, rtol=1e-5, atol=1e-5)


@needs_cpp_compiler
def test_overlapping_balls_score_the_same_when_compiled():
    # The bins whose ball misses the action are masked by a finite sentinel rather than -inf, whose arithmetic
    # compiled kernels turn into NaN. Against eq. (9) term by term, on actions in two balls, in one and in none.
    n_bins = 21
    logits = th.zeros(n_bins)
    logits[[10, 11]] = -40.0
    actions = th.tensor([0.03, 0.05, 0.97, 1.0, -0.47])
    compiled = th.compile(log_pseudo_density, dynamic=False)(logits.log_softmax(-1), actions, bin_centres(n_bins), 0.1)
    for action, value in zip(actions.tolist(), compiled.tolist(), strict=True):
        assert value == pytest.approx(_reference_log_pseudo_density(logits, action, n_bins, 0.1).item(), rel=1e-6)
