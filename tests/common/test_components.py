"""Component families against closed forms, numerical integration and brute-force references."""

import itertools
import math

import numpy as np
import pytest
import torch as th
from scipy import integrate

from sb3_hmp.common.components import CategoricalFamily, DiscreteGaussianFamily, GaussianFamily, KumaraswamyFamily
from sb3_hmp.common.components.discrete import normalize_bin_logits
from sb3_hmp.common.components.kumaraswamy import MIN_CONCENTRATION, kumaraswamy_kl_divergence
from sb3_hmp.common.pseudo_density import LOG_DENSITY_FLOOR
from tests.inductor import needs_cpp_compiler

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


def test_gaussian_log_prob_of_a_batch_matches_torch_normal_and_its_gradients():
    family = GaussianFamily(4)
    generator = th.Generator().manual_seed(0)
    mean = th.randn(3, 5, 4, generator=generator).requires_grad_()
    std = (0.05 + 2 * th.rand(3, 5, 4, generator=generator)).requires_grad_()
    actions = 2 * th.randn(7, 5, 4, generator=generator)
    upstream = th.randn(3, 7, 5, generator=generator)
    actual = family.log_prob({"mean": mean, "std": std}, actions)
    expected = th.distributions.Normal(mean.unsqueeze(1), std.unsqueeze(1)).log_prob(actions).sum(-1)
    th.testing.assert_close(actual, expected, rtol=1e-5, atol=1e-5)
    actual_gradients = th.autograd.grad((actual * upstream).sum(), [mean, std])
    expected_gradients = th.autograd.grad((expected * upstream).sum(), [mean, std])
    for actual_gradient, expected_gradient in zip(actual_gradients, expected_gradients, strict=True):
        th.testing.assert_close(actual_gradient, expected_gradient, rtol=1e-5, atol=1e-5)


def test_gaussian_initial_std():
    family = GaussianFamily(3)
    bias = family.initial_raw_bias({"init_std": 0.3})
    params = family.distribution_params(bias.expand(1, 1, -1))
    assert th.allclose(params["std"], th.full((1, 1, 3), 0.3), atol=1e-6)


def test_gaussian_kl_matches_closed_form():
    family = GaussianFamily(1)
    p = {"mean": th.tensor([[[0.2]]]), "std": th.tensor([[[0.7]]])}
    q = {"mean": th.tensor([[[-0.5]]]), "std": th.tensor([[[1.3]]])}
    expected = math.log(1.3 / 0.7) + (0.7**2 + 0.7**2) / (2 * 1.3**2) - 0.5
    assert family.kl_divergence(p, q).item() == pytest.approx(expected, rel=1e-5)


def test_gaussian_kl_is_per_action_dimension():
    family = GaussianFamily(2)
    p = {"mean": th.tensor([[[0.0, 0.0]]]), "std": th.tensor([[[1.0, 1.0]]])}
    q = {"mean": th.tensor([[[0.0, 2.0]]]), "std": th.tensor([[[1.0, 1.0]]])}
    # Only the second dimension moved: mean shift 2 at unit std is KL 2 there and 0 in the first.
    assert family.kl_divergence(p, q)[0, 0].tolist() == pytest.approx([0.0, 2.0], abs=1e-6)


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


@pytest.mark.parametrize("dtype", [th.float32, DOUBLE])
def test_kumaraswamy_log_prob_is_finite_at_the_edges_and_floored_beyond_them(dtype):
    family = KumaraswamyFamily(1)
    eps = th.finfo(dtype).eps
    # The edges, the floats next to them, and concentrations far beyond the grid (where x^a underflows at an edge).
    concentrations = [MIN_CONCENTRATION, 1.0, 5.0, 1e4]
    pairs = [(a, b) for a in concentrations for b in concentrations]
    params = {
        "a": th.tensor([[[a] for a, _ in pairs]], dtype=dtype, requires_grad=True),
        "b": th.tensor([[[b] for _, b in pairs]], dtype=dtype, requires_grad=True),
    }
    actions = th.tensor([-1.0, -1.0 + eps / 2, 1.0 - eps / 2, 1.0], dtype=dtype).view(4, 1, 1).expand(4, len(pairs), 1)
    values = family.log_prob(params, actions)
    values.sum().backward()
    assert th.isfinite(values).all()
    assert th.isfinite(params["a"].grad).all() and th.isfinite(params["b"].grad).all()

    params = {"a": th.tensor([[[0.4]]], requires_grad=True), "b": th.tensor([[[3.0]]], requires_grad=True)}
    values = family.log_prob(params, th.tensor([[[-4.0]], [[1.0]], [[-1.0]], [[1.2]]]))
    assert th.isfinite(values).all()
    assert values[0, [0, 3], 0].tolist() == pytest.approx([LOG_DENSITY_FLOOR] * 2)
    # Outside the box the density is the constant floor: no gradient reaches a or b from there.
    values[0, 0, 0].backward()
    assert params["a"].grad.abs().item() == 0.0 and params["b"].grad.abs().item() == 0.0


def _mpmath_edge_cell(a: float, b: float, cell: float, upper: bool):
    """
    The mass of the cell [0, cell] in x (in 1 - x if ``upper``) and the mean scores of a and b over it, from the
    density's closed form by 20-digit quadrature, as log P(cell) and E[d log p / d(a, b) | cell].
    """
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.dps = 20
    a, b, cell = mpmath.mpf(a), mpmath.mpf(b), mpmath.mpf(cell)

    def terms(t):
        # x, log x and 1 - x^a at the distance t from the edge, each without cancellation.
        if upper:
            log_x = mpmath.log1p(-t)
            return 1 - t, log_x, -mpmath.expm1(a * log_x)
        return t, mpmath.log(t), -mpmath.expm1(a * mpmath.log(t))

    def density(t):
        x, _, one_minus_power = terms(t)
        return a * b * x ** (a - 1) * one_minus_power ** (b - 1)

    def score_a(t):
        _, log_x, one_minus_power = terms(t)
        return 1 / a + log_x - (b - 1) * (1 - one_minus_power) * log_x / one_minus_power

    def score_b(t):
        return 1 / b + mpmath.log(terms(t)[2])

    def integral(f):
        return mpmath.quad(lambda t: density(t) * f(t), [0, cell / 1e6, cell])

    mass = integral(lambda t: 1)
    return float(mpmath.log(mass)), float(integral(score_a) / mass), float(integral(score_b) / mass)


@pytest.mark.parametrize(
    "a, b, dtype",
    [
        (MIN_CONCENTRATION, 1.0, th.float32),
        (MIN_CONCENTRATION, 1.0, DOUBLE),
        (1.0, MIN_CONCENTRATION, th.float32),
        (MIN_CONCENTRATION, 5.0, th.float32),
        (0.5, 0.3, DOUBLE),
        (2.0, 3.0, th.float32),
    ],
)
def test_kumaraswamy_exact_edges_score_the_mean_density_and_mean_score_of_their_cell(a, b, dtype):
    # y = -1 (+1) is the float of every x (1 - x) in [0, eps / 8]: its log-density is log(P(cell) / |cell|) in y, and
    # its gradient is the mean score over the cell, which keeps the expected score zero.
    family = KumaraswamyFamily(1)
    cell = th.finfo(dtype).eps / 8
    params = {
        "a": th.tensor([[[a]]], dtype=dtype, requires_grad=True),
        "b": th.tensor([[[b]]], dtype=dtype, requires_grad=True),
    }
    for edge, upper in ((-1.0, False), (1.0, True)):
        log_mass, score_a, score_b = _mpmath_edge_cell(a, b, cell, upper)
        value = family.log_prob(params, th.tensor([[[edge]]], dtype=dtype))[0, 0, 0]
        grad_a, grad_b = th.autograd.grad(value, [params["a"], params["b"]])
        assert value.item() == pytest.approx(log_mass - math.log(2 * cell), rel=1e-5)
        assert grad_a.item() == pytest.approx(score_a, rel=1e-4, abs=1e-6)
        assert grad_b.item() == pytest.approx(score_b, rel=1e-4, abs=1e-6)


@pytest.mark.parametrize("dtype", [th.float32, DOUBLE])
@pytest.mark.parametrize("a, b, edge", [(MIN_CONCENTRATION, 1.0, -1.0), (1.0, MIN_CONCENTRATION, 1.0)])
def test_kumaraswamy_samples_round_onto_an_edge_as_often_as_its_cell_holds(a, b, edge, dtype):
    # The cells that log_prob assumes: the edge holds x (or 1 - x) in [0, eps / 8], the next float [eps / 8, 3 eps / 8].
    family = KumaraswamyFamily(1)
    th.manual_seed(0)
    n = 400_000
    samples = family.sample({"a": th.tensor([[[a]]], dtype=dtype), "b": th.tensor([[[b]]], dtype=dtype)}, n).flatten()
    eps = th.finfo(dtype).eps

    def tail(t):  # P(x <= t) at the lower edge, P(1 - x <= t) at the upper one, from the closed-form CDF
        return -math.expm1(b * math.log1p(-(t**a))) if edge < 0 else (-math.expm1(a * math.log1p(-t))) ** b

    next_float = edge - math.copysign(eps / 2, edge)
    for value, probability in ((edge, tail(eps / 8)), (next_float, tail(3 * eps / 8) - tail(eps / 8))):
        frequency = (samples == value).double().mean().item()
        assert abs(frequency - probability) < 5 * math.sqrt(probability * (1 - probability) / n)


def test_kumaraswamy_log_prob_keeps_its_precision_next_to_the_upper_edge():
    # 1 - x is tiny here: computing log(1 - x^a) from x itself would lose it, from 1 - y it does not.
    family = KumaraswamyFamily(1)
    a, b = 2.0, 0.5
    params = {"a": th.tensor([[[a]]]), "b": th.tensor([[[b]]])}
    # 2^-24 is the last float32 below 1, which the sampler reaches (it rounds 1 - 2(1 - x) from 1 - x).
    for distance in (2.0**-20, 2.0**-24):
        log_x = math.log1p(-distance / 2.0)  # x = (y + 1) / 2 = 1 - distance / 2, exactly
        expected = math.log(a * b) + (a - 1) * log_x + (b - 1) * math.log(-math.expm1(a * log_x)) - math.log(2)
        assert family.log_prob(params, th.tensor([[[1.0 - distance]]])).item() == pytest.approx(expected, rel=1e-5)


def test_kumaraswamy_log_prob_of_a_batch_matches_the_plain_formula_and_its_gradients():
    # The M-step's shapes in small: G components (target and decoupled variants) scoring N samples at B states, in
    # float32, against the density written out per element in float64, values and gradients of a and b.
    family = KumaraswamyFamily(3)
    generator = th.Generator().manual_seed(0)
    n_components, n_samples, n_states = 3, 6, 4
    a = (MIN_CONCENTRATION + 4.8 * th.rand(n_components, n_states, 3, generator=generator)).requires_grad_()
    b = (MIN_CONCENTRATION + 4.8 * th.rand(n_components, n_states, 3, generator=generator)).requires_grad_()
    actions = th.empty(n_samples, n_states, 3).uniform_(-0.999, 0.999, generator=generator)
    upstream = th.randn(n_components, n_samples, n_states, generator=generator)
    value = family.log_prob({"a": a, "b": b}, actions)
    grad_a, grad_b = th.autograd.grad((value * upstream).sum(), [a, b])

    a64, b64 = (t.detach().double().unsqueeze(1).requires_grad_() for t in (a, b))
    x = (actions.double() + 1.0) / 2.0
    reference = (a64.log() + b64.log() + (a64 - 1) * x.log() + (b64 - 1) * th.log(1 - x**a64) - math.log(2)).sum(-1)
    reference_grad_a, reference_grad_b = th.autograd.grad((reference * upstream.double()).sum(), [a64, b64])
    th.testing.assert_close(value.double(), reference, rtol=1e-5, atol=1e-5)
    th.testing.assert_close(grad_a.double(), reference_grad_a.squeeze(1), rtol=1e-5, atol=1e-4)
    th.testing.assert_close(grad_b.double(), reference_grad_b.squeeze(1), rtol=1e-5, atol=1e-4)


def test_kumaraswamy_log_prob_scores_each_dimension_of_a_batch_on_its_own():
    # Interior points, exact edges and points outside the box in one batch: every dimension's score is the one it
    # gets alone (edges and the floor are checked against mpmath and the constant above).
    family = KumaraswamyFamily(1)
    generator = th.Generator().manual_seed(1)
    a = MIN_CONCENTRATION + 4.8 * th.rand(2, 3, 4, generator=generator)
    b = MIN_CONCENTRATION + 4.8 * th.rand(2, 3, 4, generator=generator)
    choices = th.tensor([-1.5, -1.0, -0.3, 0.0, 0.7, 1.0, 2.0])
    actions = choices[th.randint(0, len(choices), (5, 3, 4), generator=generator)]
    batched = KumaraswamyFamily(4).log_prob({"a": a, "b": b}, actions)
    alone = th.zeros(2, 5, 3)
    for g, n, state, dim in itertools.product(range(2), range(5), range(3), range(4)):
        params = {"a": a[g : g + 1, state : state + 1, dim : dim + 1], "b": b[g : g + 1, state : state + 1, dim : dim + 1]}
        alone[g, n, state] += family.log_prob(params, actions[n : n + 1, state : state + 1, dim : dim + 1])[0, 0, 0]
    th.testing.assert_close(batched, alone, rtol=1e-5, atol=1e-4)


def test_kumaraswamy_samples_match_the_analytic_mean():
    family = KumaraswamyFamily(1)
    a, b = 2.0, 3.0
    params = {"a": th.tensor([[[a]]], dtype=DOUBLE), "b": th.tensor([[[b]]], dtype=DOUBLE)}
    samples = family.sample(params, 200_000)
    mean_x = b * math.gamma(1 + 1 / a) * math.gamma(b) / math.gamma(1 + 1 / a + b)
    assert samples.mean().item() == pytest.approx(2 * mean_x - 1, abs=5e-3)
    assert samples.min() >= -1 and samples.max() <= 1


CONCENTRATIONS = [0.2, 0.25, 0.5, 1.0, 2.0, 5.0]


@pytest.mark.parametrize("a_p", CONCENTRATIONS)
@pytest.mark.parametrize("a_q", CONCENTRATIONS)
def test_kumaraswamy_kl_matches_the_closed_form_at_b_one(a_p, a_q):
    # With b = 1, x = u^(1/a_p) and E_p[log x] = -1/a_p, so KL = log(a_p / a_q) - (a_p - a_q) / a_p.
    expected = math.log(a_p / a_q) - (a_p - a_q) / a_p
    one = th.tensor(1.0)
    actual = kumaraswamy_kl_divergence(th.tensor(a_p), one, th.tensor(a_q), one).item()
    # The accuracy claimed in the module and docs/hmp.md (1e-4 relative); abs for a_p = a_q, where KL = 0.
    assert actual == pytest.approx(expected, rel=1e-4, abs=1e-7)


def _mpmath_kumaraswamy_kl(a_p: float, b_p: float, a_q: float, b_q: float) -> float:
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.dps = 30
    a_p, b_p, a_q, b_q = (mpmath.mpf(v) for v in (a_p, b_p, a_q, b_q))

    def log_density(x, a, b):
        return mpmath.log(a * b) + (a - 1) * mpmath.log(x) + (b - 1) * mpmath.log(1 - x**a)

    def integrand(x):
        if x <= 0 or x**a_p >= 1 or x**a_q >= 1:
            return mpmath.mpf(0)  # nodes rounded onto an end: mass below 1e-25
        return mpmath.exp(log_density(x, a_p, b_p)) * (log_density(x, a_p, b_p) - log_density(x, a_q, b_q))

    # In x, with 30 digits and the ends split off: independent of our quantile-space rule.
    return float(mpmath.quad(integrand, [0, mpmath.mpf("1e-12"), 0.01, 0.5, 0.99, 1 - mpmath.mpf("1e-12"), 1]))


@pytest.mark.parametrize(
    "p, q",
    [
        ((0.2, 0.2), (0.25, 0.3)),
        ((0.2, 5.0), (5.0, 0.2)),
        ((0.5, 2.0), (1.0, 1.0)),
        ((2.0, 3.0), (2.5, 2.0)),
        ((5.0, 5.0), (4.0, 5.0)),
        ((1.0, 0.3), (1.0, 0.35)),
        ((3.0, 0.2), (0.2, 3.0)),
    ],
)
def test_kumaraswamy_kl_matches_a_high_precision_integral(p, q):
    expected = _mpmath_kumaraswamy_kl(*p, *q)
    actual = kumaraswamy_kl_divergence(*(th.tensor(v) for v in (*p, *q))).item()
    assert actual == pytest.approx(expected, rel=1e-4)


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
def test_discrete_sampling_frequencies_and_point_action(family):
    params = _params(family, 2 * th.randn(1, 1, family.raw_output_dim))
    samples = family.sample(params, 40_000)  # [1, N, 1, 2]
    centres = np.linspace(-1, 1, family.n_bins)
    probabilities = family.bin_log_probs(params).exp()[0, 0].numpy()
    for dim in range(2):
        values = samples[0, :, 0, dim].numpy()
        counts = np.array([(np.abs(values - c) <= family.ball_radius).mean() for c in centres])
        np.testing.assert_allclose(counts, probabilities[dim], atol=0.015)
        assert family.point_action(params)[0, 0, dim].item() == pytest.approx(centres[probabilities[dim].argmax()])


def test_bin_logits_are_normalized_as_log_softmax_does_in_value_and_gradient():
    generator = th.Generator().manual_seed(0)
    logits = th.randn(3, 4, 2, 5, generator=generator) * 30
    logits[0, 0, 0, 1] = -1e4  # an empty bin
    logits.requires_grad_()
    upstream = th.randn(3, 4, 2, 5, generator=generator)
    actual = normalize_bin_logits(logits)
    expected = th.nn.functional.log_softmax(logits, -1)
    th.testing.assert_close(actual, expected, rtol=1e-5, atol=1e-5)
    (actual_gradient,) = th.autograd.grad((actual * upstream).sum(), logits)
    (expected_gradient,) = th.autograd.grad((expected * upstream).sum(), logits)
    th.testing.assert_close(actual_gradient, expected_gradient, rtol=1e-5, atol=1e-5)


def test_discrete_sampling_follows_every_row_of_a_batch_and_never_draws_an_empty_bin():
    # Several components and states at once, each row with its own bin probabilities; bins 1 and 3 of the first
    # dimension are empty (probability exp(-1e4) = 0 in float32).
    family = CategoricalFamily(2, 5, 0.1)
    generator = th.Generator().manual_seed(0)
    logits = th.randn(2, 3, 2, 5, generator=generator) * 2
    logits[:, :, 0, [1, 3]] = -1e4
    params = {"logits": logits}
    n = 40_000
    th.manual_seed(0)
    samples = family.sample(params, n)  # [G, N, B, D]
    centres = np.linspace(-1, 1, 5)
    probabilities = th.softmax(logits, -1).numpy()
    counted = np.stack([(np.abs(samples.numpy()[..., None] - c) <= 0.1).mean(1)[..., 0] for c in centres], -1)
    # Every sample lies in the ball of exactly one bin, and each bin's share is its probability within 5 sigma.
    np.testing.assert_allclose(counted.sum(-1), 1.0, atol=1e-12)
    sigma = np.sqrt(probabilities * (1 - probabilities) / n)
    assert (np.abs(counted - probabilities) <= 5 * sigma + 1e-12).all()
    assert (counted[:, :, 0, [1, 3]] == 0).all()


@pytest.mark.parametrize("family", _discrete_families())
def test_discrete_kl_matches_brute_force(family):
    p = _params(family, th.randn(1, 3, family.raw_output_dim))
    q = _params(family, th.randn(1, 3, family.raw_output_dim))
    log_p, log_q = family.bin_log_probs(p), family.bin_log_probs(q)
    brute_force = np.zeros((3, 2))
    for state in range(3):
        for dim in range(2):
            for k in range(family.n_bins):
                pk = math.exp(log_p[0, state, dim, k])
                brute_force[state, dim] += pk * (log_p[0, state, dim, k] - log_q[0, state, dim, k]).item()
    np.testing.assert_allclose(family.kl_divergence(p, q)[0].numpy(), brute_force, rtol=1e-9)


ALL_FAMILIES = [GaussianFamily(3), KumaraswamyFamily(3), CategoricalFamily(3, 5, 0.1), DiscreteGaussianFamily(3, 9, 0.1)]


@pytest.mark.parametrize("family", ALL_FAMILIES, ids=lambda f: type(f).__name__)
def test_every_kl_is_zero_at_identical_parameters_and_positive_otherwise(family):
    p = _params(family, th.randn(2, 16, family.raw_output_dim))
    q = _params(family, th.randn(2, 16, family.raw_output_dim))
    assert th.allclose(family.kl_divergence(p, p), th.zeros(2, 16, 3, dtype=DOUBLE), atol=1e-9)
    assert (family.kl_divergence(p, q) >= -1e-9).all()
    for name in family.parameter_names:
        decoupled = dict(p)
        decoupled[name] = q[name]
        assert (family.kl_divergence(p, decoupled) >= -1e-9).all()


DECOUPLED_KUMARASWAMY_CASES = [
    # (a_target, b_target, online value): trust-region-sized moves, and large ones, over the reachable range.
    (1.0, 1.0, 1.05),
    (0.2, 5.0, 0.21),
    (5.0, 0.2, 4.7),
    (0.3, 0.3, 0.6),
    (2.0, 3.0, 1.2),
    (4.0, 1.0, 4.0001),
]


@pytest.mark.parametrize("a, b, online", DECOUPLED_KUMARASWAMY_CASES)
@pytest.mark.parametrize("name", ["a", "b"])
def test_kumaraswamy_decoupled_kl_matches_quadrature_and_the_general_kls_gradient(a, b, online, name):
    family = KumaraswamyFamily(1)
    target = {"a": th.tensor([[[a]]], dtype=DOUBLE), "b": th.tensor([[[b]]], dtype=DOUBLE)}
    online_value = th.tensor([[[online]]], dtype=DOUBLE, requires_grad=True)
    decoupled = family.decoupled_kl_divergence(target, {**target, name: online_value}, name)
    # Reference value: the definition integrated in x with 30 digits (the module claims 1e-4 relative).
    a_q, b_q = (online, b) if name == "a" else (a, online)
    assert decoupled.item() == pytest.approx(_mpmath_kumaraswamy_kl(a, b, a_q, b_q), rel=1e-4)
    # Reference gradient: the general two-parameter quadrature, through autograd (itself checked against mpmath above).
    (gradient,) = th.autograd.grad(decoupled.sum(), online_value)
    general_online = online_value.detach().clone().requires_grad_(True)
    general = family.kl_divergence(target, {**target, name: general_online})
    (general_gradient,) = th.autograd.grad(general.sum(), general_online)
    assert gradient.item() == pytest.approx(general_gradient.item(), rel=1e-5, abs=1e-10)


def test_kumaraswamy_decoupled_kl_is_zero_without_a_move_and_keeps_the_general_kls_float32_values():
    generator = th.Generator().manual_seed(0)
    a = 0.2 + 4.8 * th.rand(3, 40, 4, generator=generator)
    b = 0.2 + 4.8 * th.rand(3, 40, 4, generator=generator)
    family = KumaraswamyFamily(4)
    target = {"a": a, "b": b}
    for name in ("a", "b"):
        assert th.all(family.decoupled_kl_divergence(target, target, name).abs() <= 1e-7)
        moved = {**target, name: target[name] * (1.0 + 0.05 * th.randn(3, 40, 4, generator=generator)).clamp(min=0.5)}
        th.testing.assert_close(
            family.decoupled_kl_divergence(target, moved, name),
            family.kl_divergence(target, {**target, name: moved[name]}),
            rtol=1e-4,
            atol=1e-7,
        )


@needs_cpp_compiler
def test_kumaraswamy_log_prob_and_kl_keep_their_precision_when_compiled():
    # Inductor's CPU kernels (torch 2.13) form expm1(z) as exp(z) - 1, which is 0 in float32 for |z| < 6e-8: next to
    # the upper edge, log(1 - x^a) became -inf and the log-density NaN. Against float64 formulas written out here.
    family = KumaraswamyFamily(1)
    a, b = th.tensor([[[2.0], [0.3]]]), th.tensor([[[0.5], [4.0]]])  # [G=1, B=2, D=1]
    distances = th.tensor([2.0**-24, 2.0**-20, 1e-3, 0.5, 1.5])
    actions = (1.0 - distances).view(5, 1, 1).expand(5, 2, 1).contiguous()
    compiled = th.compile(family.log_prob, dynamic=False)({"a": a, "b": b}, actions)[0]  # [N, B]
    log_x = th.log1p(-distances.double() / 2.0).view(5, 1)
    a64, b64 = a.double().view(1, 2), b.double().view(1, 2)
    expected = (a64 * b64).log() + (a64 - 1) * log_x + (b64 - 1) * th.log(-th.expm1(a64 * log_x)) - math.log(2.0)
    np.testing.assert_allclose(compiled.numpy(), expected.numpy(), rtol=1e-5)

    target, online = {"a": a, "b": b}, {"a": a * 1.001, "b": b * 0.999}
    for name in family.parameter_names:
        eager = family.decoupled_kl_divergence(target, online, name)
        compiled_kl = th.compile(family.decoupled_kl_divergence, dynamic=False)(target, online, name)
        assert th.isfinite(compiled_kl).all() and (eager > 0).all()
        np.testing.assert_allclose(compiled_kl.numpy(), eager.numpy(), rtol=1e-4)
