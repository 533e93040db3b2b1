"""
Milliseconds per gradient step of HMP presets beside SB3's SAC, measured side by side in one process.

Every model gets the same replay data size, batch and critic width; rounds are interleaved so that a slowdown of the
machine hits all models alike, and the median over rounds is reported.

Usage: python scripts/bench_update.py [--env Pendulum-v1] [--rounds 7] [--steps-per-round 20]
"""

import argparse
import statistics
import time

import torch as th
from stable_baselines3 import SAC

from sb3_hmp import HMP


def build_models(env_id: str, batch_size: int, sequence_length: int, width: int) -> dict[str, object]:
    """:return: Models whose replay buffers already hold 2000 random transitions."""
    hmp_kwargs = dict(batch_size=batch_size, sequence_length=sequence_length, learning_starts=10_000, seed=0)
    net = [width, width]
    models: dict[str, object] = {}
    for preset in ("MPO", "NKCD", "random:10"):
        model = HMP("MlpPolicy", env_id, policy_kwargs=dict(components=preset, critic_net_arch=net), **hmp_kwargs)
        model.learn(2000)
        models[f"HMP {preset}"] = model
    # SAC sees as many states per gradient step as HMP (batch_size windows of sequence_length transitions).
    sac = SAC(
        "MlpPolicy",
        env_id,
        batch_size=batch_size * sequence_length,
        learning_starts=10_000,
        seed=0,
        policy_kwargs=dict(net_arch=net),
    )
    sac.learn(2000)
    models["SB3 SAC"] = sac
    return models


def build_acme_sized_mpo(env_id: str, sequence_length: int) -> object:
    """:return: HMP MPO at Acme's sizes: 256 windows and a 512-512-256 ELU critic (without LayerNorm)."""
    from torch import nn

    model = HMP(
        "MlpPolicy",
        env_id,
        batch_size=256,
        sequence_length=sequence_length,
        learning_starts=10_000,
        seed=0,
        policy_kwargs=dict(components="MPO", critic_net_arch=[512, 512, 256], critic_activation_fn=nn.ELU),
    )
    model.learn(2000)
    return model


def time_steps(model: object, n_steps: int) -> float:
    """:return: Milliseconds per gradient step over ``n_steps`` steps."""
    start = time.perf_counter()
    model.train(gradient_steps=n_steps, batch_size=model.batch_size)  # type: ignore[attr-defined]
    return (time.perf_counter() - start) / n_steps * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Pendulum-v1")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps-per-round", type=int, default=20)
    parser.add_argument("--batch-size", type=int, default=32, help="HMP sequences per step (SAC: x sequence length)")
    parser.add_argument("--sequence-length", type=int, default=10)
    parser.add_argument("--width", type=int, default=256, help="critic layer width (2 layers)")
    parser.add_argument("--acme-sizes", action="store_true", help="add HMP MPO at Acme's batch and critic sizes")
    args = parser.parse_args()
    th.set_num_threads(1)

    models = build_models(args.env, args.batch_size, args.sequence_length, args.width)
    if args.acme_sizes:
        models["HMP MPO, Acme sizes"] = build_acme_sized_mpo(args.env, args.sequence_length)
    for model in models.values():
        time_steps(model, 3)  # warm-up
    timings: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(args.rounds):
        for name, model in models.items():
            timings[name].append(time_steps(model, args.steps_per_round))

    medians = {name: statistics.median(values) for name, values in timings.items()}
    # Ratios are paired round by round, so a slowdown of the machine during one round cancels out.
    ratios = {
        name: statistics.median(value / base for value, base in zip(values, timings["HMP MPO"], strict=True))
        for name, values in timings.items()
    }
    targets = {"HMP NKCD": "<= 1.5", "HMP random:10": "<= 3.0"}
    print(
        f"\nms per gradient step, {args.env}, batch {args.batch_size} x {args.sequence_length}, critic {args.width}x2, "
        f"{args.rounds} rounds x {args.steps_per_round} steps, torch threads {th.get_num_threads()}\n"
    )
    print("| model | ms/step (median) | min | max | ratio to HMP MPO (median of per-round ratios) | target |")
    print("|---|---|---|---|---|---|")
    for name, median in medians.items():
        print(
            f"| {name} | {median:.1f} | {min(timings[name]):.1f} | {max(timings[name]):.1f} | "
            f"{ratios[name]:.2f} | {targets.get(name, '')} |"
        )


if __name__ == "__main__":
    main()
