"""
Eq. (9) of the HMP paper: piecewise-constant pseudo-densities that let discrete components score any action, and the
one measure in which every component of a mixture is a density.

The mixture is a density on R^D (Lebesgue measure): the Gaussian is scored where it samples, including outside the
box; bounded families (Kumaraswamy, discrete) have ``LOG_DENSITY_FLOOR`` per dimension outside [-1, 1]; and a discrete
component is the piecewise-uniform density of eq. (9), so it also *samples* from it: a bin, then a uniform point of
that bin's ball inside the box. Samples then come from the very density that scores them, so with flat E-step weights
the expected score of every parameter is zero (``scripts/score_drift.py`` measures it,
``tests/scripts/test_score_drift.py`` tests it).
"""

import numpy as np
import torch as th

from sb3_hmp.common.utils import LOG_OF_EMPTY_SUM

DEFAULT_BALL_RADIUS = 0.1
# Per-dimension floor of the log-density of bounded families, outside their support (outside every ball of a discrete
# component, outside [-1, 1] for all of them): eq. (9) gives exactly 0 there. A constant, so it gives no gradient.
LOG_DENSITY_FLOOR = -18.420680743952367  # log(1e-8)
# Uniform draws inside a ball stay this far (as a fraction of the ball) from its ends, so that no sample lands on the
# box's edge, where a Kumaraswamy density is singular.
_BALL_END_MARGIN = 1e-6


def bin_centres(n_bins: int, device: th.device | str = "cpu") -> th.Tensor:
    """
    :param n_bins: Number of bins (2 is bang-bang).
    :return: ``n_bins`` centres evenly spaced on [-1, 1], both ends included.
    """
    return th.linspace(-1.0, 1.0, n_bins, device=device)


def ball_lengths_in_box(centres: th.Tensor, radius: float) -> th.Tensor:
    """
    :return: Length of each ball [c - radius, c + radius] inside [-1, 1].
    """
    return (centres + radius).clamp(max=1.0) - (centres - radius).clamp(min=-1.0)


def sample_in_balls(chosen_centres: th.Tensor, radius: float) -> th.Tensor:
    """
    Uniform points of the balls [c - radius, c + radius] inside [-1, 1]: a sample of eq. (9)'s density once the bin
    is drawn.

    :param chosen_centres: The centre of the drawn bin of every sample, any shape.
    :param radius: Ball radius delta.
    :return: Points of the same shape, never on the box's edge.
    """
    lower = (chosen_centres - radius).clamp(min=-1.0)
    upper = (chosen_centres + radius).clamp(max=1.0)
    fraction = th.rand_like(chosen_centres).clamp(_BALL_END_MARGIN, 1.0 - _BALL_END_MARGIN)
    return lower + (upper - lower) * fraction


def gather_bins(bin_log_probs: th.Tensor, indices: th.Tensor) -> th.Tensor:
    """
    ``bin_log_probs[..., indices]`` element-wise, where ``bin_log_probs`` broadcasts over ``indices`` (one table of bins
    per state, scored at many sampled actions). The dimensions along which only the indices vary are moved into the
    gathered axis, so that the gather's backward accumulates into a tensor of the table's own size rather than into
    an expanded copy of it (N times larger for N samples).

    :param bin_log_probs: Shape [..., K], broadcastable to ``indices.shape`` + [K].
    :param indices: Bin indices in [0, K), any shape with at least as many dimensions as ``bin_log_probs`` has
        leading ones.
    :return: Shape ``indices.shape``.
    """
    n_leading = indices.dim() - (bin_log_probs.dim() - 1)
    table = bin_log_probs.reshape((1,) * n_leading + bin_log_probs.shape)
    varying = [dim for dim in range(indices.dim()) if table.shape[dim] == 1 and indices.shape[dim] > 1]
    if not varying:
        return table.gather(-1, indices.unsqueeze(-1)).squeeze(-1)
    kept = [dim for dim in range(indices.dim()) if dim not in varying]
    folded_indices = indices.permute(*kept, *varying).flatten(len(kept))  # [kept..., P]
    folded_table = table.permute(*kept, *varying, -1).flatten(len(kept), -2)  # [kept..., 1, K]
    gathered = folded_table.squeeze(-2).gather(-1, folded_indices)
    unfolded = gathered.unflatten(-1, [indices.shape[dim] for dim in varying])
    # Back to the order of ``indices``: position i of ``unfolded`` holds dimension (kept + varying)[i].
    order = kept + varying
    return unfolded.permute(*sorted(range(len(order)), key=order.__getitem__))


def log_pseudo_density(bin_log_probs: th.Tensor, actions: th.Tensor, centres: th.Tensor, radius: float) -> th.Tensor:
    """
    Per-dimension log of eq. (9), pi(a) = sum_k p_k * 1[a in B_radius(c_k)] / |B_radius(c_k) within [-1, 1]|.

    The indicator of each ball is read as the uniform density on the part of the ball inside the action box, so the
    pseudo-density integrates to 1 over the box whenever balls do not overlap (e.g. 2, 5 or 9 bins with radius 0.1).
    Actions outside every ball, or outside the box, get ``LOG_DENSITY_FLOOR``.

    :param bin_log_probs: Log-probabilities of the bins, shape [..., K].
    :param actions: Actions, shape broadcastable to ``bin_log_probs.shape[:-1]``.
    :param centres: Bin centres, shape [K].
    :param radius: Ball radius delta (0.1 in the paper).
    :return: Log pseudo-densities, broadcast shape of ``bin_log_probs.shape[:-1]`` and ``actions``.
    """
    inside_box = actions.abs() <= 1.0
    n_bins = centres.shape[0]
    log_lengths = ball_lengths_in_box(centres, radius).log()
    if _balls_are_disjoint(n_bins, radius):
        # Only the nearest centre can contain the action, so a gather replaces the sum over bins.
        nearest, in_ball = _nearest_ball(actions, centres, radius)
        shape = _broadcast_shape(bin_log_probs.shape[:-1], actions.shape)
        log_density = gather_bins(bin_log_probs, nearest.expand(shape)) - lookup(log_lengths, nearest)
        return th.where(in_ball, log_density, th.full_like(log_density, LOG_DENSITY_FLOOR))
    in_balls = ((actions.unsqueeze(-1) - centres).abs() <= radius) & inside_box.unsqueeze(-1)
    in_any_ball = in_balls.any(-1)
    scores = bin_log_probs - log_lengths
    # Bins whose ball misses the action add nothing (LOG_OF_EMPTY_SUM, not -inf: see its comment), however improbable
    # the bin that holds it; an action in no ball gets zeros instead, so that its (discarded) logsumexp and the
    # gradient through it stay finite.
    masked = th.where(in_balls, scores, th.full_like(scores, LOG_OF_EMPTY_SUM))
    masked = th.where(in_any_ball.unsqueeze(-1), masked, th.zeros_like(masked))
    log_density = th.logsumexp(masked, dim=-1)
    # The floor replaces only actions outside every ball: inside one, however improbable, the score keeps its gradient.
    return th.where(in_any_ball, log_density, th.full_like(log_density, LOG_DENSITY_FLOOR))


def summed_log_pseudo_density(bin_log_probs: th.Tensor, actions: th.Tensor, centres: th.Tensor, radius: float) -> th.Tensor:
    """
    ``log_pseudo_density`` summed over the last (action) dimension, the log-density of a discrete component.

    With disjoint balls, its two parts are formed apart: -log |ball| or the floor depends on the action alone, so it
    is summed once per sample; the bins' log-probabilities are gathered per component from the table with a zero
    appended as bin K, which the actions outside every ball pick. A component then costs one gather and one sum per
    sample instead of a per-dimension floor and mask.

    :param bin_log_probs: Log-probabilities of the bins, shape [..., D, K].
    :param actions: Actions, shape [..., D], broadcastable to ``bin_log_probs.shape[:-1]``.
    :param centres: Bin centres, shape [K].
    :param radius: Ball radius delta.
    :return: Shape of the broadcast leading dimensions, without D.
    """
    n_bins = centres.shape[0]
    if not _balls_are_disjoint(n_bins, radius):
        return log_pseudo_density(bin_log_probs, actions, centres, radius).sum(-1)
    nearest, in_ball = _nearest_ball(actions, centres, radius)
    log_lengths = ball_lengths_in_box(centres, radius).log()
    per_sample = th.where(in_ball, -lookup(log_lengths, nearest), th.full_like(actions, LOG_DENSITY_FLOOR)).sum(-1)
    with_empty_bin = th.nn.functional.pad(bin_log_probs, (0, 1))
    shape = _broadcast_shape(bin_log_probs.shape[:-1], actions.shape)
    bin_or_empty = th.where(in_ball, nearest, th.full_like(nearest, n_bins))
    return gather_bins(with_empty_bin, bin_or_empty.expand(shape)).sum(-1) + per_sample


def lookup(values: th.Tensor, indices: th.Tensor) -> th.Tensor:
    """:return: ``values[indices]`` for a 1-D ``values``, through ``index_select`` (4x faster than indexing here)."""
    return values.index_select(0, indices.flatten()).view(indices.shape)


def _broadcast_shape(*shapes: th.Size) -> tuple[int, ...]:
    # NumPy's rule is the same; torch.broadcast_shapes took 190 us a call here (60 times NumPy's), a step calls it often.
    return tuple(np.broadcast_shapes(*shapes))


def _balls_are_disjoint(n_bins: int, radius: float) -> bool:
    return 2.0 * radius <= 2.0 / (n_bins - 1)


def _nearest_ball(actions: th.Tensor, centres: th.Tensor, radius: float) -> tuple[th.Tensor, th.Tensor]:
    """:return: The index of the centre nearest to each action, and whether the action lies in its ball inside the box."""
    n_bins = centres.shape[0]
    nearest = ((actions + 1.0) / (2.0 / (n_bins - 1))).round().long().clamp(0, n_bins - 1)
    in_ball = ((actions - lookup(centres, nearest)).abs() <= radius) & (actions.abs() <= 1.0)
    return nearest, in_ball
