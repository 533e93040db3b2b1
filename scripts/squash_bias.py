"""
The size of the bias that two-step squashing leaves in HMP's critic targets (HMP paper section 4.2).

A squashed transition (s_t, a_t, r_t + gamma r_{t+1}, s_{t+2}) carries the behaviour's second action a_{t+1} inside its
reward, and Retrace corrects only a_t: the target of Q(s_t, a_t) follows mu, not pi, for one env step in two. This script
trains HMP while a buffer subclass also keeps (s_{t+1}, a_{t+1}, log mu(a_{t+1}|s_{t+1})) of every squashed pair, then,
over transitions drawn as training draws them, prints:

- the truncated importance weights c = min(1, pi/mu) of the first actions (which Retrace applies) and of the second
  actions (which it cannot), under the target policy;
- gamma * E[Q(s_{t+1}, a_{t+1}) - E_{a~pi} Q(s_{t+1}, a)], the critic's estimate of how much better or worse the
  behaviour's second actions are than the policy's, i.e. the per-transition bias of the target, beside the mean target
  magnitude |Q| it sits in.

Usage: python scripts/squash_bias.py [--env sb3_hmp/dmc-cartpole-swingup-v0] [--components NC2] [--steps 20000]
    [--checkpoints 5000 10000 20000] [--samples 4000] [--seed 0]
"""

import argparse
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import sb3_hmp.envs  # noqa: F401
from sb3_hmp import HMP
from sb3_hmp.common.buffers import RetraceReplayBuffer


class SecondStepRecordingBuffer(RetraceReplayBuffer):
    """``RetraceReplayBuffer`` that also keeps the middle state, action and behaviour log-density of each squashed pair."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        shape = (self.buffer_size, self.n_envs)
        self.second_observations = np.zeros((*shape, *self.obs_shape), dtype=np.float32)
        self.second_actions = np.zeros((*shape, self.action_dim), dtype=np.float32)
        self.second_log_probs = np.full(shape, np.nan, dtype=np.float32)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:  # type: ignore[override]
        log_probs = self.pending_behaviour_log_probs
        for env, step in enumerate(self._squashing):
            if step is not None and log_probs is not None:  # this env step is the second of its pair
                step["second"] = (np.array(obs[env]), np.array(action[env]), float(np.asarray(log_probs).reshape(-1)[env]))
        super().add(obs, next_obs, action, reward, done, infos)

    def _write_row(self, steps: list[dict[str, Any]]) -> None:
        for env, step in enumerate(steps):
            if "second" in step:
                self.second_observations[self.pos, env], self.second_actions[self.pos, env], log_prob = step["second"]
                self.second_log_probs[self.pos, env] = log_prob
            else:
                self.second_log_probs[self.pos, env] = np.nan
        super()._write_row(steps)


def measure(model: HMP, n_samples: int, rng: np.random.Generator) -> dict[str, float]:
    """:return: The statistics of the module docstring over ``n_samples`` stored pairs drawn uniformly."""
    buffer = model.replay_buffer
    assert isinstance(buffer, SecondStepRecordingBuffer)
    rows = np.flatnonzero(~np.isnan(buffer.second_log_probs[: buffer.n_stored(), 0]))
    rows = rng.choice(rows, size=min(n_samples, rows.size), replace=False)
    with th.no_grad():
        first_obs = th.as_tensor(buffer.observations[rows, 0])
        first_actions = th.as_tensor(buffer.actions[rows, 0])
        second_obs = th.as_tensor(buffer.second_observations[rows, 0])
        second_actions = th.as_tensor(buffer.second_actions[rows, 0])
        actor, critic = model.actor_target, model.critic_target
        first_log_ratio = actor.log_prob(actor(first_obs), first_actions.unsqueeze(0))[0] - th.as_tensor(
            buffer.behaviour_log_probs[rows, 0]
        )
        second_mixture = actor(second_obs)
        second_log_ratio = actor.log_prob(second_mixture, second_actions.unsqueeze(0))[0] - th.as_tensor(
            buffer.second_log_probs[rows, 0]
        )
        q_behaviour = critic(second_obs, second_actions.clamp(-1, 1))[0].squeeze(-1)
        policy_actions, _ = actor.sample(second_mixture, 32)
        repeated = second_obs.unsqueeze(0).expand(32, *second_obs.shape).flatten(0, 1)
        q_policy = critic(repeated, policy_actions.flatten(0, 1).clamp(-1, 1))[0].view(32, -1).mean(0)
    advantage = (q_behaviour - q_policy).numpy()
    return {
        "c_first": float(first_log_ratio.clamp(max=0).exp().mean()),
        "c_second": float(second_log_ratio.clamp(max=0).exp().mean()),
        "bias": float(model.gamma * advantage.mean()),
        "bias_se": float(model.gamma * advantage.std() / np.sqrt(advantage.size)),
        "abs_q": float(q_behaviour.abs().mean()),
    }


class MeasureAt(BaseCallback):
    """Measure at the given env steps."""

    def __init__(self, checkpoints: list[int], n_samples: int, seed: int) -> None:
        super().__init__()
        self.checkpoints, self.n_samples = sorted(checkpoints), n_samples
        self.rng = np.random.default_rng(seed)
        self.rows: list[tuple[int, dict[str, float]]] = []

    def _on_step(self) -> bool:
        if self.checkpoints and self.num_timesteps >= self.checkpoints[0]:
            self.checkpoints.pop(0)
            assert isinstance(self.model, HMP)
            self.rows.append((self.num_timesteps, measure(self.model, self.n_samples, self.rng)))
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="sb3_hmp/dmc-cartpole-swingup-v0")
    parser.add_argument("--components", default="NC2")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--checkpoints", type=int, nargs="+", default=[5_000, 10_000, 20_000])
    parser.add_argument("--samples", type=int, default=4_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = HMP(
        "MlpPolicy",
        args.env,
        replay_buffer_class=SecondStepRecordingBuffer,
        policy_kwargs=dict(components=args.components),
        seed=args.seed,
    )
    callback = MeasureAt(args.checkpoints, args.samples, args.seed)
    model.learn(args.steps, callback=callback)
    print(f"\n{args.env}, HMP {args.components}, seed {args.seed}, {args.samples} stored pairs per row, target networks")
    print("| env steps | mean c, first action | mean c, second action | bias gamma E[A(s', a')] (SE) | mean abs Q |")
    print("|---:|---:|---:|---:|---:|")
    for steps, row in callback.rows:
        print(
            f"| {steps} | {row['c_first']:.3f} | {row['c_second']:.3f} | {row['bias']:+.3f} ({row['bias_se']:.3f}) "
            f"| {row['abs_q']:.2f} |"
        )


if __name__ == "__main__":
    main()
