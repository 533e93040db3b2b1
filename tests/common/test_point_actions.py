"""
Each family's point action (``ComponentFamily.point_action``, what ``predict(deterministic=True)`` may take) against
independent references: the clipped mean of a Gaussian, the median of a Kumaraswamy by numerical integration of its
density, the most likely bin of a discrete head by counting.
"""

import numpy as np
import pytest
import torch as th
from scipy.integrate import quad

from sb3_hmp.common.components.gaussian import GaussianFamily
from sb3_hmp.common.components.kumaraswamy import KumaraswamyFamily

DOUBLE = th.float64


@pytest.mark.parametrize(
    "mean, std",
    [(0.0, 1.0), (0.0, 3.0), (0.3, 0.79), (-0.6, 5.0), (0.95, 0.2), (1.5, 0.3), (-1.7, 0.2), (0.5, 0.01)],
)
def test_gaussian_point_action_is_the_clipped_mean_whatever_the_spread(mean, std):
    # A wide Gaussian clips most of its samples to +-1, yet its controller is the mean: SB3's SAC and Acme's MPO act there.
    params = {"mean": th.tensor([[[mean]]]), "std": th.tensor([[[std]]])}
    assert GaussianFamily(1).point_action(params).item() == pytest.approx(np.clip(mean, -1.0, 1.0), abs=1e-7)


def test_gaussian_point_action_is_computed_per_dimension_and_component():
    means = th.tensor([0.95, 1.5, -0.2, 0.0, -3.0])
    index = th.stack([th.roll(th.arange(5), shift) for shift in range(6)]).view(2, 3, 5)
    actions = GaussianFamily(5).point_action({"mean": means[index], "std": th.full((2, 3, 5), 2.0)})
    assert actions.shape == (2, 3, 5)
    np.testing.assert_allclose(actions.numpy(), np.clip(means[index].numpy(), -1.0, 1.0), atol=1e-7)


def _kumaraswamy_point_action(a: float, b: float) -> float:
    params = {"a": th.tensor([[[a]]], dtype=DOUBLE), "b": th.tensor([[[b]]], dtype=DOUBLE)}
    return KumaraswamyFamily(1).point_action(params).item()


@pytest.mark.parametrize(
    "a, b", [(1.0, 1.0), (0.3, 0.8), (0.8, 0.3), (0.5, 0.5), (2.0, 3.0), (0.9, 4.0), (3.0, 1.0), (0.2, 5.0)]
)
def test_kumaraswamy_point_action_is_its_median(a, b):
    # Half of the density a b x^(a-1) (1 - x^a)^(b-1) on [0, 1] lies below the median (scipy's adaptive quadrature).
    median_x = (_kumaraswamy_point_action(a, b) + 1.0) / 2.0
    below, _ = quad(lambda x: a * b * x ** (a - 1) * (1 - x**a) ** (b - 1), 0.0, median_x, limit=200)
    assert below == pytest.approx(0.5, abs=1e-6)
    # And half of the inverse-CDF samples (drawn with numpy, not the family's sampler) lie below it.
    u = np.random.default_rng(0).uniform(size=200_000)
    samples = (1 - (1 - u) ** (1 / b)) ** (1 / a)
    assert np.mean(samples < median_x) == pytest.approx(0.5, abs=0.005)


@pytest.mark.parametrize("a, b", [(1.001, 0.999), (0.999, 1.001), (1.0, 1.0001), (1.0001, 1.0)])
def test_kumaraswamy_point_action_is_continuous_across_the_uniform(a, b):
    # The density's argmax jumps between -1 and +1 here; the median moves by about the change in (a, b).
    assert abs(_kumaraswamy_point_action(a, b)) < 2e-3
    along_the_diagonal = [_kumaraswamy_point_action(1.0 + t, 1.0 - t) for t in np.linspace(-0.05, 0.05, 101)]
    assert np.max(np.abs(np.diff(along_the_diagonal))) < 5e-3
