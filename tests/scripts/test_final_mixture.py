"""scripts/final_mixture.py: shares, probabilities, spreads and the sigma the E-step asks for, along one episode."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_hmp import HMP
from sb3_hmp.common.mpo_losses import inverse_dual_value
from tests.script_module import load_script

final_mixture = load_script("final_mixture")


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

    moments, _ = final_mixture.em_target_moments(model, observation, n_samples=40_000)
    weighted, weight_sum, flat, flat_sum = moments["0_gaussian"]
    assert np.sqrt(weighted / weight_sum) == pytest.approx(expected_ratio, rel=0.02)
    assert np.sqrt(flat / flat_sum) == pytest.approx(1.0, rel=0.02)


def test_flat_weights_ask_for_the_current_sigma_inside_a_mixture():
    # Responsibilities under the mixture's own densities: E_pi[r_i z^2] = pi^H_i E_i[z^2], so flat weights return 1.
    th.manual_seed(0)
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(components="NKCD"), seed=0)
    observation, _ = model.policy.obs_to_tensor(gym.make("Pendulum-v1").reset(seed=0)[0])
    _, _, flat, flat_sum = final_mixture.em_target_moments(model, observation, n_samples=40_000)[0]["0_gaussian"]
    assert np.sqrt(flat / flat_sum) == pytest.approx(1.0, rel=0.03)


def test_the_e_step_weight_goes_to_the_bang_bang_head_when_only_its_bin_scores():
    # Q(s, a) = -(a - 1)^2 / 0.01 scores only actions at the bound a = 1. Of NC2's samples, the bang-bang head puts
    # half of its own there exactly, while the Gaussian (std 0.3 about its mean near 0) reaches a > 0.9 about once in
    # 1000. With an even selector, nearly all of the E-step's weight is the bang-bang head's.
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(components="NC2"), action_penalty=False, seed=0)
    with th.no_grad():
        model.duals.log_temperature.fill_(inverse_dual_value(1.0))
    model.critic = lambda observations, actions: (-((actions - 1.0) ** 2) / 0.01,)
    observation, _ = model.policy.obs_to_tensor(gym.make("Pendulum-v1").reset(seed=0)[0])
    th.manual_seed(0)
    _, shares = final_mixture.em_target_moments(model, observation, n_samples=4000)
    assert model.actor(observation).selector_log_probs.exp()[0, 1].item() == pytest.approx(0.5, abs=0.02)
    assert shares[1] > 0.97 and shares.sum() == pytest.approx(1.0, abs=1e-5)
    # A flat critic leaves the weight where the selector is (Bayes' rule: E_pi[r_i] = pi^H_i).
    model.critic = lambda observations, actions: (th.zeros_like(actions),)
    _, flat_shares = final_mixture.em_target_moments(model, observation, n_samples=40_000)
    assert flat_shares[1] == pytest.approx(model.actor(observation).selector_log_probs.exp()[0, 1].item(), abs=0.01)


class _ActionInfo(gym.Wrapper):
    """Pendulum that reports the torque it applied, and terminates after ``episode_steps`` steps."""

    def __init__(self, episode_steps: int):
        super().__init__(gym.make("Pendulum-v1"))
        self.episode_steps, self.steps = episode_steps, 0

    def reset(self, **kwargs):
        self.steps = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        observation, reward, _, truncated, info = self.env.step(action)
        self.steps += 1
        return observation, reward, self.steps >= self.episode_steps, truncated, {**info, "abs_torque": abs(float(action[0]))}


def _nc2_favouring(component: int) -> HMP:
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(components="NC2"), seed=0)
    with th.no_grad():
        model.actor.selector_net[-1].bias.copy_(th.tensor([20.0, -20.0] if component == 0 else [-20.0, 20.0]))
    return model


def _rows(table: str) -> dict[str, list[str]]:
    cells = [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in table.splitlines()[2:]]
    return {row[0]: row for row in cells}


def test_info_means_and_the_steps_before_a_termination_belong_to_the_component_that_acted():
    # Pendulum's torque bound is 2: the bang-bang head's point actions are its two bins, -2 and 2, so every step it acts
    # applies |torque| 2 exactly; the untrained Gaussian's point action (its mean, near 0) stays inside the bound.
    env = _ActionInfo(episode_steps=10)
    table, outcomes = final_mixture.final_mixture(_nc2_favouring(1), env, 50, seed=3, info_keys=["abs_torque"], n_episodes=2)
    rows = _rows(table)
    assert "mean abs_torque when chosen" in table.splitlines()[0]
    assert float(rows["1_categorical"][2]) == pytest.approx(1.0)
    assert float(rows["1_categorical"][6]) == pytest.approx(2.0, abs=1e-6)
    assert rows["0_gaussian"][6] == ""  # never chosen: no mean
    assert float(rows["1_categorical"][7]) == pytest.approx(1.0)
    assert float(rows["0_gaussian"][7]) == pytest.approx(0.0)
    assert [(outcome.length, outcome.terminated) for outcome in outcomes] == [(10, True), (10, True)]

    table, _ = final_mixture.final_mixture(_nc2_favouring(0), env, 50, seed=3, info_keys=["abs_torque"])
    rows = _rows(table)
    assert float(rows["0_gaussian"][2]) == pytest.approx(1.0)
    assert 0.0 <= float(rows["0_gaussian"][6]) < 1.0
    assert float(rows["0_gaussian"][7]) == pytest.approx(1.0)


def test_the_episodes_are_pooled_and_each_one_is_reported():
    # Each episode's return, summed independently from a rerun of the same deterministic policy and seeds.
    model, env = _nc2_favouring(0), _ActionInfo(episode_steps=1000)
    _, outcomes = final_mixture.final_mixture(model, env, 20, seed=5, n_episodes=3)
    for episode, outcome in enumerate(outcomes):
        observation, _ = env.reset(seed=5 + episode)
        expected = 0.0
        for _ in range(20):
            action, _ = model.predict(observation, deterministic=True)
            observation, reward, *_ = env.step(action)
            expected += float(reward)
        assert (outcome.length, outcome.terminated) == (20, False)
        assert outcome.episode_return == pytest.approx(expected, rel=1e-5)
    assert len({round(outcome.episode_return, 3) for outcome in outcomes}) == 3  # three different seeds


def test_an_info_key_the_env_lacks_is_named_with_the_ones_it_has(tmp_path):
    model = _nc2_favouring(0)
    with pytest.raises(ValueError, match=r"--info-keys torque_cost: .* It has: \['abs_torque'\]"):
        final_mixture.final_mixture(model, _ActionInfo(5), 5, seed=0, info_keys=["torque_cost"])
    model.save(tmp_path / "model")
    for bad in (["--info-keys", "torque_cost"], ["--episodes", "0"], ["--before-termination", "0"]):
        with pytest.raises(SystemExit):
            final_mixture.main([str(tmp_path / "model.zip"), "--env", "Pendulum-v1", *bad])


def test_the_command_line_prints_every_episode(tmp_path, capsys):
    _nc2_favouring(1).save(tmp_path / "model")
    assert final_mixture.main([str(tmp_path / "model.zip"), "--env", "Pendulum-v1", "--steps", "7", "--episodes", "2"]) == 0
    output = capsys.readouterr().out
    assert "2 deterministic episode(s) from seed 0" in output
    assert output.count("in 7 steps") == 2
    assert "| 1_categorical | " in output


def test_the_steps_before_a_termination_are_the_last_ones_of_terminated_episodes_only():
    # The component is forced by step: the Gaussian for an episode's first 7 steps, the categorical after. With
    # 10-step episodes, the last 3 steps are the categorical's alone; the first 3 would be the Gaussian's.
    model = _nc2_favouring(0)
    deterministic_action, step = model.policy.deterministic_action, [0]

    def by_step(observation):
        action, _ = deterministic_action(observation)
        component = th.tensor([0 if step[0] % 10 < 7 else 1])
        step[0] += 1
        return action, component

    model.policy.deterministic_action = by_step
    table, _ = final_mixture.final_mixture(model, _ActionInfo(10), 50, seed=0, n_episodes=2, before_termination=3)
    rows = _rows(table)
    assert float(rows["0_gaussian"][2]) == pytest.approx(0.7)
    assert float(rows["1_categorical"][6]) == pytest.approx(1.0)
    assert float(rows["0_gaussian"][6]) == pytest.approx(0.0)

    # Truncated episodes (the step limit, not a termination) give no such column.
    table, _ = final_mixture.final_mixture(_nc2_favouring(0), _ActionInfo(1000), 10, seed=0, before_termination=3)
    assert "before a termination" not in table.splitlines()[0]


def test_only_acts_with_the_named_components_point_action_whatever_the_selector_prefers(tmp_path, capsys):
    # The selector puts all its weight on the Gaussian, but the bang-bang head acts: its point actions are Pendulum's torque
    # bounds, so every step applies |torque| 2 exactly, and the selector column still reports the Gaussian's weight.
    model = _nc2_favouring(0)
    table, _ = final_mixture.final_mixture(
        model, _ActionInfo(1000), 12, seed=0, info_keys=["abs_torque"], only="1_categorical"
    )
    rows = _rows(table)
    assert float(rows["1_categorical"][2]) == pytest.approx(1.0)
    assert float(rows["1_categorical"][6]) == pytest.approx(2.0, abs=1e-6)
    assert float(rows["0_gaussian"][1]) == pytest.approx(1.0, abs=1e-6)

    with pytest.raises(
        ValueError, match=r"--only 2_gaussian: no such component. This model has: \['0_gaussian', '1_categorical'\]"
    ):
        final_mixture.final_mixture(model, _ActionInfo(5), 5, seed=0, only="2_gaussian")
    model.save(tmp_path / "model")
    assert (
        final_mixture.main([str(tmp_path / "model.zip"), "--env", "Pendulum-v1", "--steps", "3", "--only", "1_categorical"])
        == 0
    )
    assert "every action 1_categorical's point action" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        final_mixture.main([str(tmp_path / "model.zip"), "--env", "Pendulum-v1", "--only", "gaussian"])
