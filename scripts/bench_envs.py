"""
Steps per second of sb3_hmp's environments beside the raw environments they wrap, measured side by side.

Raw baselines: dm_control's own ``Environment.step`` (dict observations, actions already in the task's bounds), a
plain ``mujoco.mj_step`` loop on the unmodified ANYmal MJCF (same PD gains, same joint targets), and Metaworld's
bare ``SawyerXYZEnv``. Each pair replays the same action sequence from the same seed, every runner resetting its
environment every 500 steps (or when an episode ends). Runners keep their episodes across rounds: a round advances
the raw and the wrapped environments by a short chunk of steps each, in an order that alternates between rounds, so
that the machine's drifts (large on shared virtual machines) cancel within a round; overheads are medians of the
per-round ratios. Rates are CPU-time steps/s of this one process (about one core's worth), medians over rounds.

Usage: ``OMP_NUM_THREADS=1 python scripts/bench_envs.py [--steps 50] [--rounds 300] [--families dmc anymal metaworld]``
"""

import argparse
import importlib.util
import os
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np

import sb3_hmp.envs

DMC_TASKS = [("cartpole", "swingup"), ("cheetah", "run"), ("walker", "walk"), ("quadruped", "run")]
EPISODE = 500  # steps between resets in every runner, so that resets weigh the same on both sides

Runner = Callable[[int], None]
"""Advances its environment by the given number of steps, continuing where the previous call stopped."""


def cpu_seconds(run: Runner, n_steps: int) -> float:
    start = time.process_time()
    run(n_steps)
    return time.process_time() - start


def continuing_runner(step: Callable[[int], bool], reset: Callable[[], None]) -> Runner:
    """
    :param step: Takes the action (or control) of the given index; returns whether the episode ended.
    :param reset: Starts a new episode.
    :return: A runner cycling through the ``EPISODE`` actions, resetting after the last one and when an episode ends.
    """
    position = 0

    def run(n_steps: int) -> None:
        nonlocal position
        for _ in range(n_steps):
            ended = step(position)
            position = (position + 1) % EPISODE
            if ended or position == 0:
                reset()

    reset()
    return run


def ours_inside(env: gym.Env) -> gym.Env:
    """
    :return: The outermost layer of ``env`` written by sb3_hmp: ``.unwrapped`` would skip our Metaworld wrapper.
    """
    while not type(env).__module__.startswith("sb3_hmp"):
        env = env.env  # type: ignore[attr-defined]
    return env


def wrapped_runners(env_id: str, actions: np.ndarray, **make_kwargs: Any) -> tuple[Runner, Runner]:
    """
    :param make_kwargs: Keyword arguments of the environment.
    :return: Runners of our env alone and of the full ``gym.make`` stack, whose OrderEnforcing and PassiveEnvChecker
        are Gymnasium's.
    """
    full = gym.make(env_id, **make_kwargs)
    return wrapped_runner(ours_inside(full), actions), wrapped_runner(full, actions)


def wrapped_runner(env: gym.Env, actions: np.ndarray) -> Runner:
    # Seeded once, outside the timed runs: a seeded reset rebuilds a dm_control task (~80 ms), the raw side never does.
    env.reset(seed=0)

    def step(index: int) -> bool:
        _, _, terminated, truncated, _ = env.step(actions[index])
        return terminated or truncated

    return continuing_runner(step, env.reset)


Pair = tuple[str, Runner, Runner, Runner]


def dmc_pairs() -> list[Pair]:
    from dm_control import suite

    pairs = []
    for domain, task in DMC_TASKS:
        raw_env = suite.load(domain, task, task_kwargs={"random": 0})
        spec = raw_env.action_spec()
        actions = np.random.default_rng(0).uniform(-1, 1, size=(EPISODE, *spec.shape)).astype(np.float32)
        controls = spec.minimum + (actions.astype(np.float64) + 1.0) / 2.0 * (spec.maximum - spec.minimum)

        def raw_step(index: int, raw_env=raw_env, controls=controls) -> bool:
            return raw_env.step(controls[index]).last()

        raw = continuing_runner(raw_step, raw_env.reset)
        pairs.append((f"dmc {domain}-{task}", raw, *wrapped_runners(sb3_hmp.envs.dmc_env_id(domain, task), actions)))
    return pairs


def anymal_pairs() -> list[Pair]:
    import mujoco

    from sb3_hmp.envs.anymal import DEFAULT_JOINT_ANGLES, primitive_model_path

    # Small random targets around the stance: the robot stays up, so both sides simulate the same contacts.
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, size=(EPISODE, 12)).astype(np.float32)
    targets = DEFAULT_JOINT_ANGLES + 0.5 * actions.astype(np.float64)

    def raw_runner() -> Runner:
        model = mujoco.MjModel.from_xml_path(str(primitive_model_path()))
        data = mujoco.MjData(model)

        def raw_step(index: int) -> bool:
            data.ctrl[:] = targets[index]
            mujoco.mj_step(model, data, nstep=4)
            return False

        return continuing_runner(raw_step, lambda: mujoco.mj_resetDataKeyframe(model, data, 0))

    # Both ways of computing the step's arithmetic (AnymalEnv's use_numba), each against a raw loop of its own.
    kernels = [True, False] if importlib.util.find_spec("numba") else [False]
    return [
        (
            f"anymal walk ({'numba' if use_numba else 'numpy'})",
            raw_runner(),
            *wrapped_runners("sb3_hmp/anymal-walk-v0", actions, use_numba=use_numba),
        )
        for use_numba in kernels
    ]


def metaworld_pairs() -> list[Pair]:
    import metaworld

    benchmark = metaworld.MT1("reach-v3", seed=0)
    raw_env = benchmark.train_classes["reach-v3"]()
    raw_env.set_task(benchmark.train_tasks[0])
    actions = np.random.default_rng(0).uniform(-1, 1, size=(EPISODE, 4)).astype(np.float32)

    def raw_step(index: int) -> bool:
        raw_env.step(actions[index])
        return False

    raw = continuing_runner(raw_step, raw_env.reset)
    return [("metaworld reach-v3", raw, *wrapped_runners("sb3_hmp/metaworld-reach-v3", actions))]


def table_row(name: str, seconds: np.ndarray, n_steps: int) -> str:
    """
    :param seconds: CPU seconds per round (rows) of the raw, our and the ``gym.make`` runner (columns).
    :param n_steps: Steps per runner and round.
    :return: The markdown row: median rates, and overheads as medians of the per-round time ratios.
    """
    raw_rate, ours_rate, full_rate = n_steps / np.median(seconds, axis=0)
    ours_overhead = seconds[:, 1] / seconds[:, 0] - 1.0
    full_overhead = seconds[:, 2] / seconds[:, 0] - 1.0
    quartiles = np.percentile(ours_overhead, [25, 75])
    return (
        f"| {name} | {raw_rate:,.0f} | {ours_rate:,.0f} | {np.median(ours_overhead):.1%} "
        f"[{quartiles[0]:.1%}, {quartiles[1]:.1%}] | {full_rate:,.0f} | {np.median(full_overhead):.1%} |"
    )


FAMILIES = {"dmc": dmc_pairs, "anymal": anymal_pairs, "metaworld": metaworld_pairs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=50, help="steps per runner and round")
    parser.add_argument("--rounds", type=int, default=300, help="rounds of one raw and two wrapped chunks each")
    parser.add_argument("--families", nargs="+", choices=sorted(FAMILIES), default=list(FAMILIES))
    args = parser.parse_args()
    if args.steps < 1 or args.rounds < 1:
        parser.error("--steps and --rounds must be at least 1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass

    print(f"CPU-time steps/s, medians of {args.rounds} rounds of {args.steps} steps per runner")
    print("| environment | raw steps/s | ours steps/s | our overhead [IQR] | gym.make steps/s | overhead with gym.make |")
    print("|---|---:|---:|---:|---:|---:|")
    for family in args.families:
        for name, *runners in FAMILIES[family]():
            for run in runners:  # warm-up: first-call allocations and caches
                run(EPISODE)
            seconds = np.empty((args.rounds, len(runners)))
            for round_index in range(args.rounds):
                order = range(len(runners)) if round_index % 2 == 0 else reversed(range(len(runners)))
                for runner_index in order:
                    seconds[round_index, runner_index] = cpu_seconds(runners[runner_index], args.steps)
            print(table_row(name, seconds, args.steps), flush=True)
    print(
        "overhead = median over rounds of (wrapper time / raw time - 1); 'ours' is the env alone, 'gym.make' adds "
        "Gymnasium's OrderEnforcing and PassiveEnvChecker; targets: ours <= 10 %, ANYmal >= 5,000 steps/s"
    )


if __name__ == "__main__":
    main()
