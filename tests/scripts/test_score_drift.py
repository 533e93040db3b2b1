"""
scripts/score_drift.py: with flat weights and samples from the mixture itself, no parameter drifts, at initialization
(mixtures) and at the extremes of each component family (``GRID``).
"""

import math

import pytest
import torch as th

from sb3_hmp.common.components import kumaraswamy
from sb3_hmp.common.components.discrete import DiscreteFamily
from sb3_hmp.common.components.kumaraswamy import MIN_CONCENTRATION, kumaraswamy_log_prob_from_logs
from tests.script_module import load_script

score_drift = load_script("score_drift")

# The bound on every z = mean / SE, each nearly standard normal without drift (20k or 200k independent samples). The
# tests below check 51 (mixtures) and 90 (GRID) of them: a bound of 3 would fail by chance with probability
# 1 - (1 - 0.0027)^141 = 32% per seed (NKCD alone reaches 3.1 at seed 0), while 4.5 has 6.8e-6 per value, 1e-3 for
# all of them. Seeds are fixed, so the tests are deterministic on one machine; another CPU may round a few vectorized
# log/exp results differently, which moves a z by far less than the gap between the seeded values (at most 3.1) and
# 4.5. Drift is still caught: the Kumaraswamy scored exact edge samples at the clamp log x = log(tiny) before, with z
# from 6 (a = 0.4, b = 1) to 128 (a = 0.2, b = 5) on GRID, and the mixtures' old samplers reached z = 129.
Z_BOUND = 4.5
GRID_SAMPLES = 200_000


@pytest.mark.parametrize("components", ["NC2", "NKCD", "random:10"])
def test_every_parameter_has_zero_expected_score(components):
    rows = score_drift.score_drift(components, action_dim=2, n_states=20_000, seed=0)
    assert len(rows) > 2
    drifting = [(row.component, row.parameter, row.index, round(row.z, 1)) for row in rows if abs(row.z) >= Z_BOUND]
    assert not drifting


def test_the_estimate_detects_a_sampler_that_does_not_match_its_density(monkeypatch):
    # Discrete heads that act at their bin centres while scored as uniform over their balls: the drift the measure
    # removed. The same estimate must see it.
    def sample_at_centres(self, params, n_samples):
        with th.no_grad():
            bin_log_probs = self.bin_log_probs(params)
            indices = th.distributions.Categorical(logits=bin_log_probs).sample((n_samples,))
            return self.centres(bin_log_probs)[indices].transpose(0, 1)

    monkeypatch.setattr(DiscreteFamily, "sample", sample_at_centres)
    rows = score_drift.score_drift("NKCD", action_dim=2, n_states=20_000, seed=0)
    kumaraswamy = [row for row in rows if row.component.endswith("kumaraswamy")]
    assert max(abs(row.z) for row in kumaraswamy) > 10


@pytest.mark.parametrize("point", score_drift.GRID, ids=[point.label for point in score_drift.GRID])
def test_every_component_has_zero_expected_score_at_its_extremes(point):
    rows = score_drift.component_score_drift(point, n_samples=GRID_SAMPLES, seed=0)
    assert len(rows) == sum(len(value) if isinstance(value, tuple) else 1 for value in point.params.values())
    # A zero standard error is only right where every score is exactly zero (a one-hot discrete Gaussian).
    assert all(row.standard_error > 0 or row.mean == 0 for row in rows)
    drifting = [(row.parameter, row.index, round(row.z, 1)) for row in rows if abs(row.z) >= Z_BOUND]
    assert not drifting


def test_the_grid_catches_the_former_edge_scoring_of_the_kumaraswamy(monkeypatch):
    # Negative control: score an exact edge sample by the density at the clamped point x = tiny (or 1 - tiny), as the
    # Kumaraswamy did before its edges were scored by their rounding cells. The edge terms of ``log_prob`` are
    # log(tail mass / cell) - log 2; these tails make them log f(tiny) - log 2 instead.
    tiny = th.finfo(th.float32).tiny

    def lower_tail_at_the_clamp(log_cell, a, b):
        return kumaraswamy_log_prob_from_logs(th.tensor(math.log(tiny)), a, b) + log_cell

    def upper_tail_at_the_clamp(log1p_minus_cell, a, b):
        log_cell = math.log(-math.expm1(log1p_minus_cell))
        return kumaraswamy_log_prob_from_logs(th.tensor(math.log1p(-tiny)), a, b) + log_cell

    monkeypatch.setattr(kumaraswamy, "_log_lower_tail", lower_tail_at_the_clamp)
    monkeypatch.setattr(kumaraswamy, "_log_upper_tail", upper_tail_at_the_clamp)
    for a, b in ((MIN_CONCENTRATION, 5.0), (5.0, MIN_CONCENTRATION)):
        (point,) = [point for point in score_drift.GRID if point.params.get("a") == a and point.params.get("b") == b]
        rows = score_drift.component_score_drift(point, n_samples=GRID_SAMPLES, seed=0)
        assert max(abs(row.z) for row in rows) > 2 * Z_BOUND, (point.label, [round(row.z, 1) for row in rows])


def test_the_kumaraswamy_grid_spans_its_concentration_range():
    pairs = {(point.params["a"], point.params["b"]) for point in score_drift.GRID if point.label.startswith("kumaraswamy")}
    low = MIN_CONCENTRATION
    assert {(low, 1.0), (1.0, low), (low, low), (5.0, 5.0), (low, 5.0), (5.0, low)} <= pairs
    assert all(low <= value <= 5.0 for pair in pairs for value in pair)
