"""
What the critic of a trained HMP mixture predicts for each member's actions, beside what those actions return. At
states that the mixture visits (its stochastic policy, as in training), every member i draws a first action
a ~ pi^L_i(.|s), and three numbers are compared:

- the critic's Q(s, a) (the mean over its ensemble), which is what the E-step weighs a by (eq. 4);
- the discounted return of a followed by the mixture, which is what Retrace trains Q towards;
- the discounted return of a followed by member i alone, i.e. of the member acting on its own from s.

Beside the return, the part of it earned on the step that terminates (on ANYmal the fall's penalty, plus that step's
reward), to tell how much of a gap comes from ending early.

The first row does the same with the mixture's own first action. Where Q(s, a) matches the return under the mixture
but member i alone returns much less, the critic gives that member's actions their value under the mixture: the
update cannot see that the member fails on its own. Returns are summed over ``--horizon`` env steps (gamma per env
step, the model's), from the same saved physics state for every rollout; the part beyond the horizon is at most
gamma^horizon max|r| / (1 - gamma), printed as the bound. The env's time limit is not applied. Envs built on
Gymnasium's ``MujocoEnv`` (ANYmal, the Gymnasium MuJoCo tasks) are supported.

Usage: python scripts/member_values.py logs/robustness/hmp_nc2/<run>/<env>.zip --env sb3_hmp/anymal-walk-v0
    [--states 20] [--every 25] [--rollouts 8] [--horizon 500] [--seed 0]
"""

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import torch as th
from gymnasium.envs.mujoco import MujocoEnv

from sb3_hmp import HMP
from sb3_hmp.hmp.critic import mean_over_critics

MIXTURE = None
"""``first`` or ``then`` of a rollout: act with the whole mixture rather than with one member."""

_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass
class PhysicsSnapshot:
    """Everything a MuJoCo env needs to replay from a state: the integration state and the sensor readings."""

    state: np.ndarray
    sensordata: np.ndarray


def mujoco_env(env: gym.Env) -> MujocoEnv:
    """:return: The env under its wrappers, which must be a Gymnasium ``MujocoEnv``: the rollouts restore its physics."""
    unwrapped = env.unwrapped
    if not isinstance(unwrapped, MujocoEnv):
        raise ValueError(
            f"--env {env.spec.id if env.spec else env}: not a Gymnasium MujocoEnv, so its state cannot be saved and "
            "restored. Use ANYmal (sb3_hmp/anymal-*) or a Gymnasium MuJoCo task."
        )
    return unwrapped


# Gymnasium has no API to save and restore an env's state; MuJoCo's mj_getState/mj_setState cover the physics, and the
# sensors are copied because a user sensor (ANYmal's last action) is state that MuJoCo never recomputes.
def save_physics(env: MujocoEnv) -> PhysicsSnapshot:
    """:return: A copy of ``env``'s physics state."""
    state = np.empty(mujoco.mj_stateSize(env.model, _STATE_SPEC))
    mujoco.mj_getState(env.model, env.data, state, _STATE_SPEC)
    return PhysicsSnapshot(state, env.data.sensordata.copy())


def restore_physics(env: MujocoEnv, snapshot: PhysicsSnapshot) -> None:
    """Put ``env`` (the saved one or another instance of the same env id) back into ``snapshot``'s state."""
    mujoco.mj_setState(env.model, env.data, snapshot.state, _STATE_SPEC)
    # The position and velocity stages of the restored state, which ANYmal's step starts from (it runs mj_step2 first);
    # with mj_forward instead, its replays differed in the last bit of the reward.
    mujoco.mj_step1(env.model, env.data)
    env.data.sensordata[:] = snapshot.sensordata


def current_observation(env: MujocoEnv) -> np.ndarray:
    """:return: What ``env`` observes in its current state (Gymnasium's MuJoCo envs and ANYmal name it ``_get_obs``)."""
    return env._get_obs()  # type: ignore[attr-defined]


def _actions(model: HMP, observations: np.ndarray, component: int | None) -> th.Tensor:
    observation_tensor, _ = model.policy.obs_to_tensor(observations)
    mixture = model.actor(observation_tensor)
    if component is MIXTURE:
        return model.actor.sample(mixture, 1)[0][0]
    return model.actor.component_samples(mixture, 1)[component, 0]


@dataclass
class Rollouts:
    """Rollouts from one state: the critic's value of each first action and what followed."""

    first_q: np.ndarray  # [R]
    returns: np.ndarray  # [R], discounted, over the horizon
    terminal_returns: np.ndarray  # [R], the discounted reward of the terminating step (0 without termination)
    lengths: np.ndarray  # [R], env steps until termination or the horizon
    terminated: np.ndarray  # [R]


def rollouts(
    model: HMP, envs: list[MujocoEnv], snapshot: PhysicsSnapshot, first: int | None, then: int | None, horizon: int
) -> Rollouts:
    """
    :param envs: One env per rollout, all of the env id the snapshot comes from; they are stepped side by side.
    :param first: The component (index) whose sample is the first action, or ``MIXTURE``.
    :param then: The component that acts after the first action, or ``MIXTURE``.
    :param horizon: Most env steps per rollout.
    """
    n_rollouts = len(envs)
    for env in envs:
        restore_physics(env, snapshot)
    observations = np.stack([current_observation(env) for env in envs])
    returns, terminal_returns, lengths = np.zeros(n_rollouts), np.zeros(n_rollouts), np.zeros(n_rollouts, dtype=int)
    terminated, active = np.zeros(n_rollouts, dtype=bool), np.ones(n_rollouts, dtype=bool)
    with th.no_grad():
        actions = _actions(model, observations, first).clamp(-1.0, 1.0)
        observation_tensor, _ = model.policy.obs_to_tensor(observations)
        first_q = mean_over_critics(th.cat(model.critic(observation_tensor, actions), dim=-1).T).numpy()
        for step in range(horizon):
            if step > 0:
                actions = _actions(model, observations[active], then).clamp(-1.0, 1.0)
            env_actions = model.policy.unscale_action(actions.numpy())
            for row, index in enumerate(np.flatnonzero(active)):
                observation, reward, done, _, _ = envs[index].step(env_actions[row])
                observations[index] = observation
                returns[index] += model.gamma**step * float(reward)
                lengths[index] += 1
                terminated[index] = done
                if done:
                    terminal_returns[index] = model.gamma**step * float(reward)
            active &= ~terminated
            if not active.any():
                break
    return Rollouts(first_q, returns, terminal_returns, lengths, terminated)


def visited_states(model: HMP, env_id: str, n_states: int, every: int, seed: int) -> list[PhysicsSnapshot]:
    """
    :return: The physics state every ``every`` steps of the mixture's stochastic episodes, from reset seeds ``seed``,
        ``seed + 1``, ... (a new episode where one terminates or reaches its time limit).
    """
    env = gym.make(env_id)
    mujoco_env(env)
    snapshots, episode = [], 0
    while len(snapshots) < n_states:
        observation, _ = env.reset(seed=seed + episode)
        model.set_random_seed(seed + episode)
        for step in range(env.spec.max_episode_steps or 1000):  # type: ignore[union-attr]
            if step % every == 0:
                snapshots.append(save_physics(mujoco_env(env)))
                if len(snapshots) == n_states:
                    break
            action, _ = model.predict(observation, deterministic=False)
            observation, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        episode += 1
    return snapshots


def member_values(
    model: HMP, env_id: str, n_states: int, every: int, n_rollouts: int, horizon: int, seed: int
) -> tuple[str, dict[tuple[str, str], Rollouts]]:
    """
    :return: A markdown table, and per (first action's source, what acts then) the rollouts pooled over all states.
    """
    snapshots = visited_states(model, env_id, n_states, every, seed)
    envs = [mujoco_env(gym.make(env_id)) for _ in range(n_rollouts)]
    for index, env in enumerate(envs):
        env.reset(seed=seed + 1000 + index)
    names = model.actor.component_names()
    cases: list[tuple[int | None, int | None]] = [(MIXTURE, MIXTURE)]
    cases += [case for index in range(len(names)) for case in ((index, MIXTURE), (index, index))]
    pooled: dict[tuple[str, str], list[Rollouts]] = {}
    for snapshot in snapshots:
        for first, then in cases:
            key = ("mixture" if first is MIXTURE else names[first], "mixture" if then is MIXTURE else f"{names[then]} alone")
            pooled.setdefault(key, []).append(rollouts(model, envs, snapshot, first, then, horizon))
    merged = {
        key: Rollouts(*(np.concatenate([getattr(part, field) for part in parts]) for field in Rollouts.__dataclass_fields__))
        for key, parts in pooled.items()
    }
    lines = [
        "| first action from | then | critic Q(s, a) | discounted return (s.e. over states) | Q - return |"
        " of the return: terminating steps | terminated within the horizon | mean steps |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for (first_name, then_name), result in merged.items():
        q_value, mean_return = result.first_q.mean(), result.returns.mean()
        # Rollouts from one state are correlated; the states are the independent draws.
        state_means = result.returns.reshape(len(snapshots), n_rollouts).mean(1)
        standard_error = state_means.std(ddof=1) / np.sqrt(len(snapshots)) if len(snapshots) > 1 else float("nan")
        lines.append(
            f"| {first_name} | {then_name} | {q_value:.2f} | {mean_return:.2f} ({standard_error:.2f}) |"
            f" {q_value - mean_return:.2f} | {result.terminal_returns.mean():.2f} | {result.terminated.mean():.2f} |"
            f" {result.lengths.mean():.0f} |"
        )
    return "\n".join(lines) + "\n", merged


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=Path)
    parser.add_argument("--env", required=True, help="Gymnasium id of a MujocoEnv (sb3_hmp.envs is imported)")
    parser.add_argument("--states", type=int, default=20, help="states from the mixture's episodes")
    parser.add_argument("--every", type=int, default=25, help="env steps between two of those states")
    parser.add_argument("--rollouts", type=int, default=8, help="rollouts per state and per row")
    parser.add_argument("--horizon", type=int, default=500, help="most env steps per rollout")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not args.model.is_file():
        parser.error(f"{args.model}: no such model file. Pass the .zip of a trained HMP run.")
    for name in ("states", "every", "rollouts", "horizon"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} {getattr(args, name)}: must be at least 1.")
    import sb3_hmp.envs  # noqa: F401

    try:
        mujoco_env(gym.make(args.env))
    except ValueError as error:
        parser.error(str(error))
    th.set_num_threads(1)
    model = HMP.load(args.model, device="cpu")
    table, _ = member_values(model, args.env, args.states, args.every, args.rollouts, args.horizon, args.seed)
    print(
        f"{args.model} on {args.env}: {args.states} states of the mixture's stochastic episodes (seed {args.seed}, every "
        f"{args.every} steps), {args.rollouts} rollouts per state and row, horizon {args.horizon}, gamma {model.gamma} "
        f"(the part beyond the horizon is at most {model.gamma**args.horizon / (1 - model.gamma):.3g} x max|r|)\n"
    )
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
