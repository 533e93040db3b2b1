"""scripts/final_mixture.py: shares, probabilities, spreads and the sigma the E-step asks for, along one episode."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_hmp import HMP
from sb3_hmp.common.mpo_losses import inverse_dual_value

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


def test_the_sigma_the_e_step_asks_for_matches_the_closed_form_of_a_quadratic_critic():
    # One Gaussian N(mu, sigma^2) and Q(s, a) = -(a - a_star)^2: the E-step's q(a) ∝ N(a; mu, sigma^2) exp(Q / eta) is
    # Gaussian with precision 1 / sigma^2 + 2 / eta, so E_q[(a - mu)^2] is known in closed form.
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(components="N0.3"), action_penalty=False, seed=0)
    eta, a_star = 0.1, 0.2
    with th.no_grad():
        model.duals.log_temperature.fill_(inverse_dual_value(eta))
    model.critic = lambda observations, actions: (-((actions - a_star) ** 2),)
    observation, _ = model.policy.obs_to_tensor(gym.make("Pendulum-v1").reset(seed=0)[0])
    with th.no_grad():
        params = model.actor(observation).group_params[0]
    mu, sigma = float(params["mean"].flatten()[0]), float(params["std"].flatten()[0])
    variance = 1.0 / (1.0 / sigma**2 + 2.0 / eta)
    mean = variance * (mu / sigma**2 + 2.0 * a_star / eta)
    expected_ratio = np.sqrt((variance + (mean - mu) ** 2) / sigma**2)

    weighted, weight_sum, flat, flat_sum = final_mixture.em_target_moments(model, observation, n_samples=40_000)["0_gaussian"]
    assert np.sqrt(weighted / weight_sum) == pytest.approx(expected_ratio, rel=0.02)
    assert np.sqrt(flat / flat_sum) == pytest.approx(1.0, rel=0.02)


def test_flat_weights_ask_for_the_current_sigma_inside_a_mixture():
    # Responsibilities under the mixture's own densities: E_pi[r_i z^2] = pi^H_i E_i[z^2], so flat weights return 1.
    th.manual_seed(0)
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(components="NKCD"), seed=0)
    observation, _ = model.policy.obs_to_tensor(gym.make("Pendulum-v1").reset(seed=0)[0])
    _, _, flat, flat_sum = final_mixture.em_target_moments(model, observation, n_samples=40_000)["0_gaussian"]
    assert np.sqrt(flat / flat_sum) == pytest.approx(1.0, rel=0.03)
