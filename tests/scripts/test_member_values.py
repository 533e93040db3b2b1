"""scripts/member_values.py: the critic's value of each member's actions beside the returns they lead to."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium.envs.mujoco.inverted_pendulum_v5 import InvertedPendulumEnv

import sb3_hmp.envs  # noqa: F401
from sb3_hmp import HMP
from sb3_hmp.hmp.policies import MixtureDistribution
from tests.script_module import load_script

member_values = load_script("member_values")

GAMMA = 0.99
FALL_PENALTY = 7.0


class PenalizedInvertedPendulum(InvertedPendulumEnv):
    """Gymnasium's InvertedPendulum-v5 (reward 1 per step, 0 on the step the pole leaves +-0.2 rad; actions in
    [-3, 3]) with -7 on that step, so that the terminating step's reward is not 0."""

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        observation, reward, terminated, truncated, info = super().step(action)
        return observation, float(reward) - FALL_PENALTY * terminated, terminated, truncated, info


TASK = "test_member_values/PenalizedInvertedPendulum-v0"
gym.register(TASK, entry_point=PenalizedInvertedPendulum, max_episode_steps=1000)


@pytest.mark.parametrize("env_id", ["sb3_hmp/anymal-walk-v0", TASK])
def test_a_restored_state_replays_the_same_trajectory_in_any_instance(env_id):
    env, other = gym.make(env_id), gym.make(env_id)
    env.reset(seed=0)
    other.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(10):
        observed = env.step(rng.uniform(-0.3, 0.3, env.action_space.shape) * env.action_space.high)[0]
    snapshot = member_values.save_physics(member_values.mujoco_env(env))
    actions = [rng.uniform(-0.3, 0.3, env.action_space.shape) * env.action_space.high for _ in range(20)]

    def replay(target):
        steps = [target.step(action) for action in actions]
        return [np.concatenate([observation, [reward]]) for observation, reward, *_ in steps]

    original = replay(env.unwrapped)
    for target in (env, other):
        member_values.restore_physics(member_values.mujoco_env(target), snapshot)
        # The first action of a rollout is chosen from this observation (on ANYmal it holds the last action).
        np.testing.assert_array_equal(member_values.current_observation(target.unwrapped), observed)
        np.testing.assert_array_equal(replay(target.unwrapped), original)


def pinned_two_gaussian_model() -> HMP:
    """
    Two Gaussians, one pushing left (mean -1.5, clipped to -1) and one right (+1.5), with a selector that always picks
    the left one and a critic that scores an action a by 5 a. Gaussians rather than bang-bang: a discrete member's
    samples spread over its delta-balls, and these clip to exact forces that a replay by hand can repeat.
    """
    components = [{"type": "gaussian", "init_std": 0.3}, {"type": "gaussian", "init_std": 0.3}]
    model = HMP("MlpPolicy", TASK, policy_kwargs=dict(components=components), gamma=GAMMA, seed=0)

    def pinned(observations: th.Tensor) -> MixtureDistribution:
        batch = observations.shape[0]
        selector = th.tensor([0.0, -1e9]).expand(batch, 2)
        means = th.tensor([-1.5, 1.5]).view(2, 1, 1).expand(2, batch, 1)
        return MixtureDistribution(selector, [{"mean": means, "std": th.full((2, batch, 1), 1e-4)}])

    model.actor.forward = pinned  # type: ignore[method-assign]
    model.critic = lambda observations, actions: (5.0 * actions[:, :1],)
    return model


def brute_force(pre_steps: int, first: float, then: float, seed: int, horizon: int) -> tuple[float, int, bool, float]:
    """Discounted return, steps, termination and discounted terminating reward of a force sequence, from the reset."""
    env = gym.make(TASK).unwrapped
    env.reset(seed=seed)
    for _ in range(pre_steps):
        assert not env.step(np.array([-3.0]))[2]
    total, terminated = 0.0, False
    for step in range(horizon):
        _, reward, terminated, _, _ = env.step(np.array([3.0 * (first if step == 0 else then)]))
        total += GAMMA**step * reward
        if terminated:
            return total, step + 1, True, GAMMA**step * reward
    return total, horizon, False, 0.0


def test_the_rows_match_rollouts_replayed_by_hand_and_the_critic_of_each_first_action():
    horizon = 300
    table, merged = member_values.member_values(
        pinned_two_gaussian_model(), TASK, n_states=2, every=2, n_rollouts=2, horizon=horizon, seed=3
    )
    # The two states: the reset of seed 3, and two left pushes later.
    expected_rows = {
        ("mixture", "mixture"): (-1.0, -1.0, -5.0),
        ("0_gaussian", "mixture"): (-1.0, -1.0, -5.0),
        ("0_gaussian", "0_gaussian alone"): (-1.0, -1.0, -5.0),
        ("1_gaussian", "mixture"): (1.0, -1.0, 5.0),
        ("1_gaussian", "1_gaussian alone"): (1.0, 1.0, 5.0),
    }
    assert list(merged) == list(expected_rows)
    for key, (first, then, q_value) in expected_rows.items():
        by_hand = [brute_force(pre_steps, first, then, seed=3, horizon=horizon) for pre_steps in (0, 0, 2, 2)]
        np.testing.assert_allclose(merged[key].returns, [outcome[0] for outcome in by_hand], rtol=1e-12)
        np.testing.assert_array_equal(merged[key].lengths, [outcome[1] for outcome in by_hand])
        np.testing.assert_array_equal(merged[key].terminated, [outcome[2] for outcome in by_hand])
        np.testing.assert_allclose(merged[key].terminal_returns, [outcome[3] for outcome in by_hand], rtol=1e-12)
        np.testing.assert_allclose(merged[key].first_q, q_value, rtol=1e-6)
    # Pushing right after a left push ends the episode at another step than pushing left throughout: the rows differ.
    assert merged[("1_gaussian", "mixture")].lengths.tolist() != merged[("1_gaussian", "1_gaussian alone")].lengths.tolist()
    assert len(table.splitlines()) == 2 + len(expected_rows)
    # The standard error is over the two states' mean returns: |difference| / 2 for two values.
    row = next(line for line in table.splitlines() if line.startswith("| 1_gaussian | mixture |"))
    per_state = merged[("1_gaussian", "mixture")].returns.reshape(2, 2).mean(1)
    assert row.split(" | ")[3] == f"{per_state.mean():.2f} ({abs(per_state[0] - per_state[1]) / 2:.2f})"


def test_an_env_whose_state_cannot_be_restored_is_refused_before_loading_the_model(tmp_path):
    model_file = tmp_path / "model.zip"
    model_file.write_bytes(b"not read")
    with pytest.raises(ValueError, match="--env Pendulum-v1: not a Gymnasium MujocoEnv"):
        member_values.mujoco_env(gym.make("Pendulum-v1"))
    with pytest.raises(SystemExit):
        member_values.main([str(model_file), "--env", "Pendulum-v1"])


def test_a_missing_model_and_a_zero_horizon_are_refused(tmp_path):
    with pytest.raises(SystemExit):
        member_values.main([str(tmp_path / "none.zip"), "--env", TASK])
    model_file = tmp_path / "model.zip"
    model_file.write_bytes(b"not read")
    with pytest.raises(SystemExit):
        member_values.main([str(model_file), "--env", TASK, "--horizon", "0"])
