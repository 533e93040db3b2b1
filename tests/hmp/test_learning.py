"""HMP learns Pendulum-v1 with a fixed seed: mean deterministic evaluation return >= -250."""

import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_hmp import HMP

# The Pendulum-v1 entry of zoo_configs/hmp.yml, with a small critic so the run fits in CI.
PENDULUM = dict(learning_rate=1e-3, target_update_interval=25, learning_starts=1000, seed=0)
THRESHOLD = -250.0


def train_and_evaluate(components: str, steps: int) -> float:
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(components=components, critic_net_arch=[64, 64]), **PENDULUM)
    model.learn(steps)
    mean_return, _ = evaluate_policy(model, make_vec_env("Pendulum-v1", seed=123), n_eval_episodes=10, deterministic=True)
    print(f"HMP {components}, {steps} steps: mean deterministic evaluation return {mean_return:.1f}")
    return mean_return


def test_nc2_learns_pendulum():
    assert train_and_evaluate("NC2", 6000) >= THRESHOLD


@pytest.mark.slow
def test_nkcd_learns_pendulum():
    assert train_and_evaluate("NKCD", 8000) >= THRESHOLD
