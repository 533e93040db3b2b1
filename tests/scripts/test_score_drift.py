"""scripts/score_drift.py: with flat weights and samples from the mixture itself, no parameter drifts."""

import importlib.util
from pathlib import Path

import pytest
import torch as th

from sb3_hmp.common.components.discrete import DiscreteFamily

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("score_drift", ROOT / "scripts" / "score_drift.py")
assert spec is not None and spec.loader is not None
score_drift = importlib.util.module_from_spec(spec)
spec.loader.exec_module(score_drift)


@pytest.mark.parametrize("components", ["NC2", "NKCD", "random:10"])
def test_every_parameter_has_zero_expected_score(components):
    rows = score_drift.score_drift(components, action_dim=2, n_states=20_000, seed=0)
    assert len(rows) > 2
    drifting = [(row.component, row.parameter, row.index, round(row.z, 1)) for row in rows if abs(row.z) >= 3.0]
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
