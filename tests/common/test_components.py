"""Component families against closed forms, numerical integration and brute-force references."""

import math

import numpy as np
import pytest
import torch as th
from scipy import integrate

from sb3_hmp.common.components import CategoricalFamily, DiscreteGaussianFamily, GaussianFamily, KumaraswamyFamily
from sb3_hmp.common.components.kumaraswamy import kumaraswamy_kl_divergence, kumaraswamy_log_prob, kumaraswamy_mode

DOUBLE = th.float64


def _params(family, raw):
    return family.distribution_params(th.as_tensor(raw, dtype=DOUBLE))


def test_gaussian_log_prob_matches_closed_form():
    family = GaussianFamily(2)
    params = {"mean": th.tensor([[[0.3, -0.2]]], dtype=DOUBLE), "std": th.tensor([[[0.5, 2.0]]], dtype=DOUBLE)}
    actions = th.tensor([[[1.1, -3.0]]], dtype=DOUBLE)
    expected = sum(
        -0.5 * ((a - m) / s) ** 2 - math.log(s) - 0.5 * math.log(2 * math.pi)
        for a, m, s in [(1.1, 0.3, 0.5), (-3.0, -0.2, 2.0)]
    )
    assert family.log_prob(params, actions).item() == pytest.approx(expected, rel=1e-10)


def test_gaussian_initial_std_and_mode():
    family = GaussianFamily(3)
    bias = family.initial_raw_bias({"init_std": 0.3})
    params = family.distribution_params(bias.expand(1, 1, -1))
    assert th.allclose(params["std"], th.full((1, 1, 3), 0.3), atol=1e-6)
    params = {"mean": th.tensor([[[0.4, 1.7, -2.0]]]), "std": th.ones(1, 1, 3)}
    assert th.allclose(family.mode(params), th.tensor([[[0.4, 1.0, -1.0]]]))


def test_gaussian_kl_matches_closed_form():
    family = GaussianFamily(1)
    p = {"mean": th.tensor([[[0.2]]]), "std": th.tensor([[[0.7]]])}
    q = {"mean": th.tensor([[[-0.5]]]), "std": th.tensor([[[1.3]]])}
    expected = math.log(1.3 / 0.7) + (0.7**2 + 0.7**2) / (2 * 1.3**2) - 0.5
    assert family.kl_divergence(p, q).item() == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("a, b", [(2.0, 3.0), (1.0, 1.0), (0.5, 2.0), (4.0, 0.7), (0.4, 0.6)])
def test_kumaraswamy_log_prob_matches_closed_form_and_integrates_to_one(a, b):
    family = KumaraswamyFamily(1)
    params = {"a": th.tensor([[[a]]], dtype=DOUBLE), "b": th.tensor([[[b]]], dtype=DOUBLE)}
    for y in (-0.9, -0.2, 0.35, 0.8):
        x = (y + 1) / 2
        expected = math.log(a * b) + (a - 1) * math.log(x) + (b - 1) * math.log(1 - x**a) - math.log(2)
        actual = family.log_prob(params, th.tensor([[[y]]], dtype=DOUBLE)).item()
        assert actual == pytest.approx(expected, rel=1e-9)

    def density(y):
        return math.exp(family.log_prob(params, th.tensor([[[y]]], dtype=DOUBLE)).item())

    total, _ = integrate.quad(density, -1, 1, limit=200, points=[-0.999, 0.999])
    assert total == pytest.approx(1.0, abs=2e-3)


def test_kumaraswamy_log_prob_is_finite_at_and_beyond_the_edges():
    a, b = th.tensor(2.0), th.tensor(5.0)
    values = kumaraswamy_log_prob(th.tensor([0.0, 1e-8, 1.0 - 1e-8, 1.0]), a, b)
    assert th.isfinite(values).all()
    family = KumaraswamyFamily(1)
    params = {"a": th.tensor([[[2.0]]]), "b": th.tensor([[[3.0]]])}
    assert th.isfinite(family.log_prob(params, th.tensor([[[-4.0]], [[1.0]], [[7.0]]]))).all()


@pytest.mark.parametrize("a, b", [(2.0, 3.0), (5.0, 2.0), (1.5, 4.0), (0.7, 3.0), (3.0, 0.8)])
def test_kumaraswamy_mode_is_the_density_argmax(a, b):
    grid = th.linspace(1e-5, 1 - 1e-5, 200_001, dtype=DOUBLE)
    brute_force = grid[kumaraswamy_log_prob(grid, th.tensor(a, dtype=DOUBLE), th.tensor(b, dtype=DOUBLE)).argmax()]
    assert kumaraswamy_mode(th.tensor(a, dtype=DOUBLE), th.tensor(b, dtype=DOUBLE)).item() == pytest.approx(
        brute_force.item(), abs=1e-3
    )


def test_kumaraswamy_samples_match_the_analytic_mean():
    family = KumaraswamyFamily(1)
    a, b = 2.0, 3.0
    params = {"a": th.tensor([[[a]]], dtype=DOUBLE), "b": th.tensor([[[b]]], dtype=DOUBLE)}
    samples = family.sample(params, 200_000)
    mean_x = b * math.gamma(1 + 1 / a) * math.gamma(b) / math.gamma(1 + 1 / a + b)
    assert samples.mean().item() == pytest.approx(2 * mean_x - 1, abs=5e-3)
    assert samples.min() >= -1 and samples.max() <= 1


@pytest.mark.parametrize(
    "p, q", [((2.0, 3.0), (2.5, 2.0)), ((1.0, 1.0), (1.5, 1.2)), ((0.6, 2.0), (1.0, 1.0)), ((3.0, 4.0), (3.0, 4.0))]
)
def test_kumaraswamy_kl_matches_monte_carlo(p, q):
    generator = th.Generator().manual_seed(1)
    u = th.rand(2_000_000, generator=generator, dtype=DOUBLE)
    a_p, b_p, a_q, b_q = (th.tensor(v, dtype=DOUBLE) for v in (*p, *q))
    x = (1 - (1 - u) ** (1 / b_p)) ** (1 / a_p)
    monte_carlo = (kumaraswamy_log_prob(x, a_p, b_p) - kumaraswamy_log_prob(x, a_q, b_q)).mean().item()
    quadrature = kumaraswamy_kl_divergence(a_p, b_p, a_q, b_q).item()
    assert quadrature == pytest.approx(monte_carlo, abs=2e-3 + 0.02 * abs(monte_carlo))
    assert quadrature >= -1e-9


def test_kumaraswamy_initial_concentration():
    family = KumaraswamyFamily(2)
    params = family.distribution_params(family.initial_raw_bias({"init_concentration": 1.0}).expand(1, 1, -1))
    assert th.allclose(params["a"], th.ones(1, 1, 2), atol=1e-6)
    assert th.allclose(params["b"], th.ones(1, 1, 2), atol=1e-6)


def _discrete_families():
    return [CategoricalFamily(2, 5, 0.1), DiscreteGaussianFamily(2, 5, 0.1), CategoricalFamily(2, 2, 0.1)]


@pytest.mark.parametrize("family", _discrete_families())
def test_discrete_bin_probabilities_sum_to_one_and_pseudo_density_integrates(family):
    params = _params(family, th.randn(1, 1, family.raw_output_dim))
    probabilities = family.bin_log_probs(params).exp()
    assert th.allclose(probabilities.sum(-1), th.ones(1, 1, 2, dtype=DOUBLE))
    one_dim = type(family)(1, family.n_bins, family.ball_radius)
    one_dim_params = {key: value[:, :, :1] for key, value in params.items()}  # first action dimension

    def density(y):
        return math.exp(one_dim.log_prob(one_dim_params, th.tensor([[[y]]], dtype=DOUBLE)).item())

    edges = sorted({float(c) + s * family.ball_radius for c in np.linspace(-1, 1, family.n_bins) for s in (-1, 1)})
    inside = [e for e in edges if -1 < e < 1]
    total, _ = integrate.quad(density, -1, 1, points=inside, limit=200)
    assert total == pytest.approx(1.0, abs=1e-3)


def test_discrete_gaussian_bins_follow_the_gaussian_at_the_centres():
    family = DiscreteGaussianFamily(1, 5, 0.1)
    params = {"mean": th.tensor([[[0.3]]], dtype=DOUBLE), "std": th.tensor([[[0.4]]], dtype=DOUBLE)}
    centres = np.linspace(-1, 1, 5)
    unnormalized = np.exp(-0.5 * ((centres - 0.3) / 0.4) ** 2)
    expected = unnormalized / unnormalized.sum()
    np.testing.assert_allclose(family.bin_log_probs(params).exp().reshape(-1).numpy(), expected, rtol=1e-10)


@pytest.mark.parametrize("family", _discrete_families())
def test_discrete_sampling_frequencies_and_mode(family):
    params = _params(family, 2 * th.randn(1, 1, family.raw_output_dim))
    samples = family.sample(params, 40_000)  # [1, N, 1, 2]
    centres = np.linspace(-1, 1, family.n_bins)
    probabilities = family.bin_log_probs(params).exp()[0, 0].numpy()
    for dim in range(2):
        counts = np.array([(samples[0, :, 0, dim].numpy() == c).mean() for c in centres.astype(np.float64)])
        np.testing.assert_allclose(counts, probabilities[dim], atol=0.015)
        assert family.mode(params)[0, 0, dim].item() == pytest.approx(centres[probabilities[dim].argmax()])


@pytest.mark.parametrize("family", _discrete_families())
def test_discrete_kl_matches_brute_force(family):
    p = _params(family, th.randn(1, 3, family.raw_output_dim))
    q = _params(family, th.randn(1, 3, family.raw_output_dim))
    log_p, log_q = family.bin_log_probs(p), family.bin_log_probs(q)
    brute_force = np.zeros(3)
    for state in range(3):
        for dim in range(2):
            for k in range(family.n_bins):
                pk = math.exp(log_p[0, state, dim, k])
                brute_force[state] += pk * (log_p[0, state, dim, k] - log_q[0, state, dim, k]).item() / 2
    np.testing.assert_allclose(family.kl_divergence(p, q)[0].numpy(), brute_force, rtol=1e-9)


ALL_FAMILIES = [GaussianFamily(3), KumaraswamyFamily(3), CategoricalFamily(3, 5, 0.1), DiscreteGaussianFamily(3, 9, 0.1)]


@pytest.mark.parametrize("family", ALL_FAMILIES, ids=lambda f: type(f).__name__)
def test_every_kl_is_zero_at_identical_parameters_and_positive_otherwise(family):
    p = _params(family, th.randn(2, 16, family.raw_output_dim))
    q = _params(family, th.randn(2, 16, family.raw_output_dim))
    assert th.allclose(family.kl_divergence(p, p), th.zeros(2, 16, dtype=DOUBLE), atol=1e-9)
    assert (family.kl_divergence(p, q) >= -1e-9).all()
    for name in family.parameter_names:
        decoupled = dict(p)
        decoupled[name] = q[name]
        assert (family.kl_divergence(p, decoupled) >= -1e-9).all()
