"""
HMP learns, and its deterministic action acts at least as well as the policy: a one-step target task over seeds in the
default suite (a seeded run takes another trajectory on another CPU, so one seed proves nothing there); Pendulum-v1 and
cartpole-swingup at the settings of zoo_configs/hmp.yml in the slow one.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_hmp import HMP
from sb3_hmp.common.components import GaussianFamily
from sb3_hmp.common.components.discrete import DiscreteFamily

# The Pendulum-v1 entry of zoo_configs/hmp.yml, with a small critic so the run fits in CI.
PENDULUM = dict(learning_rate=1e-3, gradient_steps=1, target_update_interval=25, learning_starts=1000, seed=0)
THRESHOLD = -250.0


def evaluate_both_ways(model: HMP, env_id: str, n_episodes: int = 10) -> tuple[float, float]:
    """:return: Mean deterministic and mean stochastic evaluation returns, on the same evaluation seed."""
    returns = []
    for deterministic in (True, False):
        env = make_vec_env(env_id, seed=123)
        mean_return, _ = evaluate_policy(model, env, n_eval_episodes=n_episodes, deterministic=deterministic)
        returns.append(float(mean_return))
    print(f"{env_id}: deterministic {returns[0]:.1f}, stochastic {returns[1]:.1f}")
    return returns[0], returns[1]


def at_least_nine_tenths_of(deterministic: float, stochastic: float) -> bool:
    """0.9 x stochastic for positive returns; within 10% of its magnitude below it for negative ones."""
    return deterministic >= stochastic - 0.1 * abs(stochastic)


def fraction_where_the_top_components_mode_differs(model: HMP, env_id: str, n_steps: int = 200) -> float:
    """
    The former deterministic rule, the clipped mean or most likely bin of the selector's favourite alone, against
    ``predict(deterministic=True)`` along one deterministic episode: the share of states where they differ by > 0.05.
    """
    env = make_vec_env(env_id, seed=7)
    observation, differing = env.reset(), 0
    for _ in range(n_steps):
        with th.no_grad():
            observation_tensor, _ = model.policy.obs_to_tensor(observation)
            mixture = model.actor(observation_tensor)
            modes = []
            for family, params in zip(model.actor.families, mixture.group_params, strict=True):
                if isinstance(family, GaussianFamily):
                    modes.append(params["mean"].clamp(-1, 1))
                else:
                    assert isinstance(family, DiscreteFamily)
                    bin_log_probs = family.bin_log_probs(params)
                    modes.append(family.centres(bin_log_probs)[bin_log_probs.argmax(-1)])
            favourite = mixture.selector_log_probs.argmax(-1)
            former = th.cat(modes)[favourite, th.arange(favourite.shape[0])]
        action, _ = model.predict(observation, deterministic=True)
        differing += int(np.abs(model.policy.scale_action(action) - former.numpy()).max() > 0.05)
        observation, *_ = env.step(action)
    return differing / n_steps


def train_pendulum(components: str, steps: int) -> HMP:
    model = HMP("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(components=components, critic_net_arch=[64, 64]), **PENDULUM)
    return model.learn(steps)


class TargetEnv(gym.Env):
    """Observe a target in [-0.8, 0.8], get minus the distance of the action to it; a new target every step, 20 steps."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._target = np.zeros(1, np.float32)
        self._steps = 0

    def _new_target(self) -> np.ndarray:
        self._target = self.np_random.uniform(-0.8, 0.8, 1).astype(np.float32)
        return self._target

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._steps = 0
        return self._new_target(), {}

    def step(self, action):
        reward = -float(abs(action[0] - self._target[0]))
        self._steps += 1
        return self._new_target(), reward, False, self._steps >= 20, {}


def learn_the_target(components: str, seed: int) -> tuple[float, float]:
    model = HMP(
        "MlpPolicy",
        make_vec_env(TargetEnv, seed=seed),
        learning_rate=1e-3,
        learning_starts=200,
        batch_size=16,
        sequence_length=5,
        n_action_samples=10,
        gradient_steps=1,
        gamma=0.5,
        target_update_interval=25,
        policy_kwargs=dict(components=components, net_arch=[32], selector_net_arch=[16], critic_net_arch=[64, 64]),
        seed=seed,
    ).learn(1000)
    returns = []
    for deterministic in (True, False):
        mean_return, _ = evaluate_policy(
            model, make_vec_env(TargetEnv, seed=100), n_eval_episodes=5, deterministic=deterministic
        )
        returns.append(float(mean_return))
    return returns[0], returns[1]


@pytest.mark.parametrize("components", ["NC2", "NKCD"])
def test_mixtures_learn_a_target_over_seeds_and_act_deterministically_as_well(components):
    # Measured at 1000 env steps, seeds 0-2 (Intel Xeon, one thread): deterministic -2.7 to -3.1 for NKCD, -5.1 to -5.2
    # for NC2 (a bang-bang member and a sigma 0.3 Gaussian); stochastic -8.2 to -11.3. The untrained models score -8.6
    # to -21 (mean -17; a uniform random action about -11). -7 leaves 2 to NC2's mean and 10 to the untrained one.
    results = [learn_the_target(components, seed) for seed in range(3)]
    print(f"{components}: (deterministic, stochastic) per seed {results}")
    assert np.mean([deterministic for deterministic, _ in results]) >= -7.0, results
    assert all(at_least_nine_tenths_of(deterministic, stochastic) for deterministic, stochastic in results), results


@pytest.mark.slow
def test_nc2_learns_pendulum_and_acts_deterministically_as_well():
    deterministic, stochastic = evaluate_both_ways(train_pendulum("NC2", 6000), "Pendulum-v1")
    assert deterministic >= THRESHOLD
    assert at_least_nine_tenths_of(deterministic, stochastic)


@pytest.mark.slow
def test_nkcd_learns_pendulum():
    deterministic, stochastic = evaluate_both_ways(train_pendulum("NKCD", 8000), "Pendulum-v1")
    assert deterministic >= THRESHOLD
    assert at_least_nine_tenths_of(deterministic, stochastic)


@pytest.mark.slow
def test_nc2_learns_cartpole_swingup_in_30k_steps():
    pytest.importorskip("dm_control")
    import sb3_hmp.envs  # noqa: F401

    env_id = "sb3_hmp/dmc-cartpole-swingup-v0"
    # zoo_configs/hmp.yml's entry is the class defaults (two gradient steps per env step); about 25 minutes on one core.
    model = HMP("MlpPolicy", env_id, policy_kwargs=dict(components="NC2"), seed=0).learn(30_000)
    deterministic, stochastic = evaluate_both_ways(model, env_id, n_episodes=5)
    assert deterministic >= 500.0
    assert at_least_nine_tenths_of(deterministic, stochastic)
    # A model on which the rule matters (on Pendulum the two rules differ in about 2% of the states only).
    differing = fraction_where_the_top_components_mode_differs(model, env_id, n_steps=1000)
    print(f"the former rule (the favourite's mode) differs in {differing:.0%} of the states")
    assert differing >= 0.05
