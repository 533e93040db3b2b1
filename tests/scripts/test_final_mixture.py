"""scripts/final_mixture.py: shares, probabilities and spreads of a mixture along one episode."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import pytest

from sb3_hmp import HMP

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("final_mixture", ROOT / "scripts" / "final_mixture.py")
assert spec is not None and spec.loader is not None
final_mixture = importlib.util.module_from_spec(spec)
spec.loader.exec_module(final_mixture)


def test_an_untrained_mixture_is_uniform_and_at_its_initial_spreads(tmp_path):
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(components="NC2"), seed=0)
    model.save(tmp_path / "model")
    table, _ = final_mixture.final_mixture(HMP.load(tmp_path / "model"), gym.make("Pendulum-v1"), 50, seed=0)
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ") for line in table.splitlines()[2:]}
    assert set(rows) == {"0_gaussian", "1_categorical"}
    # Selector outputs start uniform; NC2's Gaussian starts at std 0.3, the bang-bang head at entropy log 2.
    for cells in rows.values():
        assert float(cells[1]) == pytest.approx(0.5, abs=0.01)
    assert sum(float(cells[2]) for cells in rows.values()) == pytest.approx(1.0)
    assert float(rows["0_gaussian"][3].split()[1]) == pytest.approx(0.3, abs=0.01)
    assert float(rows["1_categorical"][3].split()[1]) == pytest.approx(0.693, abs=0.01)


def test_a_missing_model_is_refused(tmp_path):
    with pytest.raises(SystemExit):
        final_mixture.main([str(tmp_path / "none.zip"), "--env", "Pendulum-v1"])
