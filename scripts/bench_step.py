"""
Wall-clock milliseconds per env step of HMP (NKCD and MPO presets) beside SB3's SAC, at their rl-zoo settings.

What a user waits for: ``learn()`` time per env step, acting, storing and training included. Each learner reads its
entry for the task from ``zoo_configs/hmp.yml`` or ``zoo_configs/sac.yml`` (with the package's own rl-zoo parser);
HMP MPO is the NKCD entry with ``policy_kwargs["components"] = "MPO"``. Every learner gets the same (small)
``learning_starts``, so that the warm-up already trains. After the warm-up, rounds are interleaved in one process (the
order rotates from round to round), so that a slowdown of a shared machine hits all learners alike; medians over
rounds are reported.

In the same rounds, one HMP gradient step alone (``model.train(gradient_steps=1)``) is timed beside its FLOP floor:
the dense matmuls of the step at the shapes of the built networks (target actor on states and next states, target
critic on the B*T*(1 + N) state-action pairs, online critic and online actor forward and backward on B*T rows, each
backward as its two matmuls), run as bare ``th.addmm``/``th.mm`` calls. "x floor" is their ratio.

``--hmp-variants "gradient_steps:1,n_action_samples:10" ...`` adds, for each HMP preset of ``--learners``, a learner
at its entry with those constructor arguments replaced (the cadences and sample counts that issue 26 weighs), timed in
the same rounds; its key and label carry the overrides (``hmp_nkcd+gradient_steps:1,n_action_samples:10``).

Usage: ``python scripts/bench_step.py [--tasks ...] [--learners hmp_nkcd hmp_mpo sac] [--hmp-variants ...]
[--warmup-steps 1500] [--rounds 3] [--steps-per-round 100] [--device cpu] [--out logs/bench_step]``;
``python scripts/bench_step.py --profile [--profile-task ...] [--profile-learner hmp_nkcd] [--profile-steps 6]``;
``python scripts/bench_step.py --compile-time [--tasks ...]``: the first compiled step, with an empty and a warm
inductor cache.
"""

import argparse
import functools
import gc
import hashlib
import inspect
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

os.environ.setdefault("MUJOCO_GL", "egl")

import rl_zoo3.utils
import torch as th
import yaml
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFreq
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

import sb3_hmp
import sb3_hmp.envs  # registers the sb3_hmp/... ids
from sb3_hmp import HMP
from sb3_hmp.hmp.policies import HMPPolicy
from sb3_hmp.zoo.hyperparams_file import ZOO_KEYS, evaluate_kwargs, find_entry, load_hyperparams_file, validate_hmp_entry

ROOT = Path(__file__).resolve().parents[1]
CONFIG_FOLDER = ROOT / "zoo_configs"
DEFAULT_TASKS = ["sb3_hmp/dmc-cartpole-swingup-v0", "sb3_hmp/dmc-walker-walk-v0", "sb3_hmp/anymal-walk-v0"]
LEARNERS = {"hmp_nkcd": "HMP NKCD", "hmp_mpo": "HMP MPO", "sac": "SB3 SAC"}
PRESETS = {"hmp_nkcd": "NKCD", "hmp_mpo": "MPO"}
# --tiny: networks and batches small enough for a test to run every part of the script in seconds.
TINY_HMP: dict[str, Any] = {
    "batch_size": 4,
    "policy_kwargs": {"net_arch": [16], "critic_net_arch": [32, 32], "selector_net_arch": [16]},
}
TINY_SAC: dict[str, Any] = {"batch_size": 32, "policy_kwargs": {"net_arch": [32, 32]}}
# Zoo keys that change what the environment is (and therefore its cost), applied here as rl-zoo3 applies them.
APPLIED_ZOO_KEYS = {"n_timesteps", "n_envs", "policy", "normalize", "env_kwargs"}


class ZooSettings(NamedTuple):
    """An rl-zoo entry split into what the algorithm's constructor takes and what makes the environment."""

    kwargs: dict[str, Any]
    policy: str
    n_envs: int
    env_kwargs: dict[str, Any]
    normalize: dict[str, Any] | None
    notes: list[str]


class Matmul(NamedTuple):
    """One ``nn.Linear`` applied to ``rows`` inputs, with (``backward``) or without its two backward matmuls."""

    rows: int
    inputs: int
    outputs: int
    backward: bool


@dataclass
class Timings:
    """Per-round milliseconds of one learner on one task."""

    env_step: list[float] = field(default_factory=list)
    gradient_step: list[float] = field(default_factory=list)
    floor: list[float] = field(default_factory=list)


def zoo_settings(algo: str, task: str) -> ZooSettings:
    """
    Read the rl-zoo entry of ``task`` from ``zoo_configs/<algo>.yml`` as rl-zoo3 would: its own entry, else
    ``default``; SAC without either falls back to SB3's defaults (and says so in ``notes``).

    :param algo: ``"hmp"`` or ``"sac"``.
    :param task: Gymnasium id.
    :return: The constructor's keyword arguments and the environment's settings.
    """
    source = f"zoo_configs/{algo}.yml"
    notes: list[str] = []
    try:
        entry = find_entry(load_hyperparams_file(CONFIG_FOLDER / f"{algo}.yml"), task, source)
    except ValueError:
        if algo != "sac":
            raise
        entry = {}
        notes.append(f"{source} has no entry for {task}: SAC runs at SB3's defaults.")
    if algo == "hmp":
        validate_hmp_entry(entry, f"{source}[{task}]")
    kwargs = {key: value for key, value in entry.items() if key not in ZOO_KEYS}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = evaluate_kwargs(kwargs["policy_kwargs"], f"{source}[{task}].policy_kwargs")
    learning_rate = kwargs.get("learning_rate")
    if isinstance(learning_rate, str) and learning_rate.startswith("lin_"):
        kwargs["learning_rate"] = rl_zoo3.utils.linear_schedule(float(learning_rate[len("lin_") :]))
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    normalize = entry.get("normalize", False)
    if isinstance(normalize, str):
        normalize = evaluate_kwargs(normalize, f"{source}[{task}].normalize")
    elif normalize:
        normalize = {}
    env_kwargs = entry.get("env_kwargs") or {}
    if isinstance(env_kwargs, str):
        env_kwargs = evaluate_kwargs(env_kwargs, f"{source}[{task}].env_kwargs")
    ignored = sorted(set(entry) & (ZOO_KEYS - APPLIED_ZOO_KEYS))
    if ignored:
        notes.append(f"{source}[{task}]: {', '.join(ignored)} not applied (no effect on the cost per step measured here).")
    return ZooSettings(
        kwargs,
        entry.get("policy", "MlpPolicy"),
        entry.get("n_envs", 1),
        env_kwargs,
        normalize if isinstance(normalize, dict) else None,
        notes,
    )


def parse_variant(variant: str) -> dict[str, Any]:
    """
    :param variant: HMP constructor arguments as ``key:value`` pairs joined by commas, e.g.
        ``"gradient_steps:1,n_action_samples:10"``; values are read as YAML. A key ``policy.<name>`` sets the policy
        keyword argument ``<name>``, e.g. ``"policy.optimizer_kwargs:{fused: false}"`` (torch's loop Adam).
    :return: The arguments, the policy's under ``policy_kwargs``.
    :raises ValueError: For a pair without a colon or a key that ``HMP`` (or ``HMPPolicy``) does not take, before any
        learner is built.
    """
    # The presets already fix the components.
    accepted = set(inspect.signature(HMP.__init__).parameters) - {"self", "policy", "env", "policy_kwargs"}
    accepted_by_policy = set(inspect.signature(HMPPolicy.__init__).parameters) - {
        "self",
        "observation_space",
        "action_space",
        "lr_schedule",
        "components",
    }
    overrides: dict[str, Any] = {}
    for pair in variant.split(","):
        key, colon, value = pair.strip().partition(":")
        if not colon or not key:
            raise ValueError(f"--hmp-variants {variant!r}: {pair!r} is not key:value (e.g. gradient_steps:1).")
        policy_key = key.removeprefix("policy.")
        if key.startswith("policy.") and policy_key in accepted_by_policy:
            overrides.setdefault("policy_kwargs", {})[policy_key] = yaml.safe_load(value)
        elif key in accepted:
            overrides[key] = yaml.safe_load(value)
        else:
            raise ValueError(
                f"--hmp-variants {variant!r}: HMP takes no argument {key!r}; use one of {sorted(accepted)}, or "
                f"policy.<name> for one of {sorted(accepted_by_policy)}."
            )
    return overrides


def split_learner(learner: str) -> tuple[str, dict[str, Any]]:
    """:return: The base learner of a key (``hmp_nkcd+gradient_steps:1`` -> ``hmp_nkcd``) and its overrides."""
    base, _, variant = learner.partition("+")
    return base, parse_variant(variant) if variant else {}


def learner_label(learner: str) -> str:
    """:return: E.g. ``HMP NKCD`` or ``HMP NKCD (gradient_steps 1, n_action_samples 10)``."""
    base, overrides = split_learner(learner)
    if not overrides:
        return LEARNERS[base]
    policy_overrides = overrides.pop("policy_kwargs", {})
    arguments = {**overrides, **policy_overrides}
    return f"{LEARNERS[base]} ({', '.join(f'{key} {value}' for key, value in arguments.items())})"


def build_learner(
    learner: str, task: str, learning_starts: int, device: str, seed: int = 0, tiny: bool = False
) -> tuple[OffPolicyAlgorithm, list[str]]:
    """
    :param learner: A key of ``LEARNERS``, for HMP with ``+`` and the overrides of a variant (``split_learner``).
    :param task: Gymnasium id.
    :param learning_starts: Replaces the zoo value, the same for every learner.
    :param device: Torch device of the networks.
    :param seed: Seed of the model and of its environment.
    :param tiny: Replace networks and batch sizes by ``TINY_HMP`` / ``TINY_SAC`` (tests).
    :return: The model and notes on its settings.
    """
    learner, overrides = split_learner(learner)
    algo = "sac" if learner == "sac" else "hmp"
    settings = zoo_settings(algo, task)
    policy_overrides = overrides.pop("policy_kwargs", {})
    kwargs = {**settings.kwargs, **overrides, "learning_starts": learning_starts}
    policy_kwargs = {**kwargs.get("policy_kwargs", {}), **policy_overrides}
    if learner in PRESETS:
        policy_kwargs["components"] = PRESETS[learner]
    if tiny:
        overrides = TINY_SAC if algo == "sac" else TINY_HMP
        kwargs["batch_size"] = overrides["batch_size"]
        policy_kwargs.update(overrides["policy_kwargs"])
    kwargs["policy_kwargs"] = policy_kwargs
    env = make_vec_env(task, n_envs=settings.n_envs, seed=seed, env_kwargs=settings.env_kwargs)
    if settings.normalize is not None:
        env = VecNormalize(env, gamma=kwargs.get("gamma", 0.99), **settings.normalize)
    algorithm_class = SAC if algo == "sac" else HMP
    model = algorithm_class(settings.policy, env, seed=seed, device=device, **kwargs)
    return model, settings.notes


def linear_layers(module: nn.Module) -> list[nn.Linear]:
    """:return: Every ``nn.Linear`` of ``module`` (the members of a component group each count: same FLOPs)."""
    return [layer for layer in module.modules() if isinstance(layer, nn.Linear)]


def floor_matmuls(model: HMP) -> list[Matmul]:
    """
    The dense matmuls of one HMP gradient step, at the shapes of ``model``'s networks.

    :param model: A built HMP model.
    :return: Target actor forward on the B*T states and B*T next states, target critic forward on B*T*(1 + N)
        state-action pairs, then online critic (on (s, a)) and online actor (on s') forward and backward on B*T rows.
    """
    rows = model.batch_size * model.sequence_length
    target_pairs = rows * (1 + model.n_action_samples)

    def on(module: nn.Module, n_rows: int, backward: bool) -> list[Matmul]:
        return [Matmul(n_rows, layer.in_features, layer.out_features, backward) for layer in linear_layers(module)]

    return [
        *on(model.actor_target, 2 * rows, False),
        *on(model.critic_target, target_pairs, False),
        *on(model.critic, rows, True),
        *on(model.actor, rows, True),
    ]


def floor_flops(matmuls: list[Matmul]) -> int:
    """:return: Multiply-adds x 2 of ``matmuls``, each backward counted as twice its forward."""
    return sum(2 * m.rows * m.inputs * m.outputs * (3 if m.backward else 1) for m in matmuls)


def floor_step(matmuls: list[Matmul], device: th.device) -> Callable[[], None]:
    """
    :param matmuls: The shapes to run.
    :param device: Where the tensors live.
    :return: A function that runs every matmul once: ``addmm`` forward, and for a backward the input gradient
        ``g @ W`` and the weight gradient ``g.T @ x``.
    """
    generator = th.Generator().manual_seed(0)

    def tensor(*shape: int) -> th.Tensor:
        return th.randn(*shape, generator=generator).to(device)

    calls: list[Callable[[], th.Tensor]] = []
    for matmul in matmuls:
        inputs, weight = tensor(matmul.rows, matmul.inputs), tensor(matmul.outputs, matmul.inputs)
        bias = tensor(matmul.outputs)
        calls.append(functools.partial(th.addmm, bias, inputs, weight.t()))
        if matmul.backward:
            grad = tensor(matmul.rows, matmul.outputs)
            calls.append(functools.partial(th.mm, grad, weight))
            calls.append(functools.partial(th.mm, grad.t(), inputs))

    def run() -> None:
        for call in calls:
            call()

    return run


def synchronize(device: th.device) -> None:
    if device.type == "cuda":
        th.cuda.synchronize(device)


def milliseconds_per_call(function: Callable[[], Any], n_calls: int, device: th.device) -> float:
    """:return: Wall-clock milliseconds per call of ``function`` over ``n_calls`` calls."""
    synchronize(device)
    start = time.perf_counter()
    for _ in range(n_calls):
        function()
    synchronize(device)
    return (time.perf_counter() - start) / n_calls * 1000


def milliseconds_per_env_step(model: OffPolicyAlgorithm, steps: int, device: th.device) -> float:
    """:return: Wall-clock milliseconds per env step of ``model.learn`` continuing for ``steps`` env steps."""
    synchronize(device)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    synchronize(device)
    return (time.perf_counter() - start) / steps * 1000


def one_gradient_step(model: OffPolicyAlgorithm) -> Callable[[], None]:
    def step() -> None:
        model.train(gradient_steps=1, batch_size=model.batch_size)

    return step


def rotated(items: list[str], shift: int) -> list[str]:
    shift %= len(items)
    return items[shift:] + items[:shift]


def code_version() -> str:
    """
    :return: The git commit, ``+dirty`` when ``sb3_hmp/`` differs from it, and a hash of the ``sb3_hmp`` sources as
        imported, so that a "before" and an "after" table name the code they measured even in a shared working tree.
    """
    # The package as imported, which PYTHONPATH can point at another checkout than this script's (a "before" tree).
    package = Path(sb3_hmp.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.read_bytes())
    try:
        git = functools.partial(subprocess.run, cwd=package.parent, capture_output=True, text=True)
        commit = git(["git", "rev-parse", "--short", "HEAD"], check=True)
        status = git(["git", "status", "--porcelain", "--", "sb3_hmp"])
        version = commit.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        version = "no git"
    return f"{version}, sources {digest.hexdigest()[:12]}"


def device_description(device: th.device) -> dict[str, Any]:
    """:return: CPU model, core count, torch version and threads, GPU name on CUDA, and the load average."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            cpu = next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    description: dict[str, Any] = {
        "device": str(device),
        "cpu": cpu,
        "logical_cpus": os.cpu_count(),
        "torch": th.__version__,
        "torch_threads": th.get_num_threads(),
        "load_average": os.getloadavg(),
        "code": code_version(),
    }
    if device.type == "cuda":
        description["gpu"] = th.cuda.get_device_name(device)
    return description


def describe(description: dict[str, Any]) -> str:
    gpu = f", GPU {description['gpu']}" if "gpu" in description else ""
    load = "/".join(f"{value:.1f}" for value in description["load_average"])
    return (
        f"Device {description['device']}{gpu}; CPU {description['cpu']} ({description['logical_cpus']} logical CPUs); "
        f"torch {description['torch']}, {description['torch_threads']} thread(s); load average (1/5/15 min) {load}; "
        f"code {description['code']}"
    )


def measure_task(task: str, learners: list[str], arguments: argparse.Namespace, device: th.device) -> list[dict[str, Any]]:
    """
    Build the learners, warm them up, then time them in interleaved rounds.

    :return: One record per learner (JSON-ready).
    """
    models: dict[str, OffPolicyAlgorithm] = {}
    notes: dict[str, list[str]] = {}
    warmup_updates: dict[str, int] = {}
    for learner in learners:
        models[learner], notes[learner] = build_learner(
            learner, task, arguments.learning_starts, arguments.device, arguments.seed, arguments.tiny
        )
        models[learner].learn(arguments.warmup_steps)
        warmup_updates[learner] = models[learner]._n_updates
    floors = {learner: floor_step(floor_matmuls(model), device) for learner, model in models.items() if isinstance(model, HMP)}
    for floor in floors.values():
        floor()
    timings = {learner: Timings() for learner in learners}
    lone_steps = arguments.gradient_steps_per_round
    for round_index in range(arguments.rounds):
        order = rotated(learners, round_index)
        for learner in order:
            timings[learner].env_step.append(milliseconds_per_env_step(models[learner], arguments.steps_per_round, device))
        for learner in order:
            step = one_gradient_step(models[learner])
            timings[learner].gradient_step.append(milliseconds_per_call(step, lone_steps, device))
            if learner in floors:
                timings[learner].floor.append(milliseconds_per_call(floors[learner], lone_steps, device))

    sac = timings.get("sac")
    sac_median = statistics.median(sac.env_step) if sac else None
    records = []
    for learner, model in models.items():
        timing = timings[learner]
        env_median = statistics.median(timing.env_step)
        gradient_median = statistics.median(timing.gradient_step)
        floor_median = statistics.median(timing.floor) if timing.floor else None
        record: dict[str, Any] = {
            "task": task,
            "action_dim": int(model.action_space.shape[0]),  # type: ignore[index]
            "learner": learner,
            "label": learner_label(learner),
            "settings": {
                "learning_starts": model.learning_starts,
                "batch_size": model.batch_size,
                "train_freq": (
                    [model.train_freq.frequency, model.train_freq.unit.value]
                    if isinstance(model.train_freq, TrainFreq)
                    else model.train_freq
                ),
                "gradient_steps": model.gradient_steps,
                "policy_kwargs": model.policy_kwargs,
            },
            "notes": notes[learner],
            "gradient_steps_in_warmup": warmup_updates[learner],
            "env_step_ms": timing.env_step,
            "env_step_ms_median": env_median,
            # The ratio of medians, so that the table's ratio is its two printed times divided.
            "ratio_to_sac": env_median / sac_median if sac_median else None,
            # The median of per-round ratios, which cancels a slowdown that lasted one round.
            "ratio_to_sac_paired": (
                statistics.median(value / base for value, base in zip(timing.env_step, sac.env_step, strict=True))
                if sac
                else None
            ),
            "gradient_step_ms": timing.gradient_step,
            "gradient_step_ms_median": gradient_median,
            "floor_ms": timing.floor,
            "floor_ms_median": floor_median,
            "x_floor": gradient_median / floor_median if floor_median else None,
        }
        if isinstance(model, HMP):
            # The first (compiling) call's wall-clock, within the warm-up; None for an eager learner.
            record["compile_seconds"] = model._losses_of_step.compile_seconds
            matmuls = floor_matmuls(model)
            record["floor_gflop"] = floor_flops(matmuls) / 1e9
            record["floor_matmuls"] = len(matmuls)
        records.append(record)
    del models, floors
    gc.collect()
    return records


def first_step_compile_seconds(learner: str, task: str, arguments: argparse.Namespace) -> float | None:
    """
    :return: The wall-clock of the first (compiling) gradient step of ``learner`` (a ``+compile:true`` key) on
        ``task``, in a fresh process, so that only inductor's on-disk cache carries over from an earlier call.
    """
    model, _ = build_learner(learner, task, arguments.learning_starts, arguments.device, arguments.seed, arguments.tiny)
    model.learn(arguments.learning_starts + 2)
    assert isinstance(model, HMP)
    return model._losses_of_step.compile_seconds


def compile_times(arguments: argparse.Namespace) -> list[dict[str, Any]]:
    """
    Compile time of every HMP preset with ``compile:true`` on every task, cold (an empty inductor cache,
    ``TORCHINDUCTOR_CACHE_DIR`` in a new temporary folder) and then warm (a second process on the same cache).

    :return: One record per task and preset.
    """
    records = []
    for task in arguments.tasks:
        for preset in (learner for learner in arguments.learners if learner in PRESETS):
            learner = f"{preset}+compile:true"
            with tempfile.TemporaryDirectory() as cache:
                seconds = []
                for _ in ("cold", "warm"):
                    command = [sys.executable, __file__, "--first-step-compile-seconds", learner, "--tasks", task]
                    command += ["--learning-starts", str(arguments.learning_starts), "--device", arguments.device]
                    command += ["--tiny"] if arguments.tiny else []
                    environment = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": cache, "OMP_NUM_THREADS": "1"}
                    result = subprocess.run(command, capture_output=True, text=True, env=environment, check=True)
                    seconds.append(json.loads(result.stdout.strip().splitlines()[-1])["compile_seconds"])
            records.append({"task": task, "learner": learner, "cold_seconds": seconds[0], "warm_seconds": seconds[1]})
            print(f"{task} {learner}: compile {cell(seconds[0], 1)} s cold, {cell(seconds[1], 1)} s warm", flush=True)
    return records


def compile_table(records: list[dict[str, Any]]) -> str:
    lines = ["| task | learner | first step, empty cache (s) | first step, warm cache (s) |", "|---|---|---|---|"]
    lines += [
        f"| {r['task']} | {learner_label(r['learner'])} | {cell(r['cold_seconds'], 1)} | {cell(r['warm_seconds'], 1)} |"
        for r in records
    ]
    return "\n".join(lines)


def cell(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def markdown_tables(records: list[dict[str, Any]]) -> str:
    """:return: The per-learner table, and per task the NKCD/MPO ratios where both ran."""
    lines = [
        "| task | action dim | learner | ms per env step | ratio to SAC | gradient step ms | floor ms | x floor | compile s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for record in records:
        lines.append(
            f"| {record['task']} | {record['action_dim']} | {record['label']} | {cell(record['env_step_ms_median'])} | "
            f"{cell(record['ratio_to_sac'])} | {cell(record['gradient_step_ms_median'])} | "
            f"{cell(record['floor_ms_median'])} | {cell(record['x_floor'], 1)} | {cell(record.get('compile_seconds'), 0)} |"
        )
    by_task: dict[str, dict[str, dict[str, Any]]] = {}
    for record in records:
        by_task.setdefault(record["task"], {})[record["learner"]] = record
    ratio_lines = []
    for task, learners in by_task.items():
        if "hmp_nkcd" in learners and "hmp_mpo" in learners:
            nkcd, mpo = learners["hmp_nkcd"], learners["hmp_mpo"]
            ratio_lines.append(
                f"| {task} | {nkcd['env_step_ms_median'] / mpo['env_step_ms_median']:.2f} | "
                f"{nkcd['gradient_step_ms_median'] / mpo['gradient_step_ms_median']:.2f} | "
                f"{nkcd['floor_ms_median'] / mpo['floor_ms_median']:.2f} |"
            )
    if ratio_lines:
        lines += ["", "| task | NKCD/MPO per env step | NKCD/MPO gradient step | NKCD/MPO floor |", "|---|---|---|---|"]
        lines += ratio_lines
    return "\n".join(lines)


def profile_gradient_steps(arguments: argparse.Namespace, device: th.device) -> tuple[list[dict[str, Any]], float, float]:
    """
    Run ``--profile-steps`` gradient steps of one learner under ``torch.profiler``.

    :return: The top ``--profile-top`` ops by self CPU time (name, calls, self CPU ms, share of all self CPU time),
        the wall-clock milliseconds per profiled step, and the aten op calls per step.
    """
    task = arguments.profile_task or arguments.tasks[0]
    model, _ = build_learner(
        arguments.profile_learner, task, arguments.learning_starts, arguments.device, arguments.seed, arguments.tiny
    )
    model.learn(arguments.warmup_steps)
    model.train(gradient_steps=2, batch_size=model.batch_size)
    activities = [th.profiler.ProfilerActivity.CPU]
    if device.type == "cuda":
        activities.append(th.profiler.ProfilerActivity.CUDA)
    with th.profiler.profile(activities=activities) as profiler:
        start = time.perf_counter()
        model.train(gradient_steps=arguments.profile_steps, batch_size=model.batch_size)
        synchronize(device)
        wall_ms = (time.perf_counter() - start) / arguments.profile_steps * 1000
    events = list(profiler.key_averages())
    # Every aten op the profiler saw, nested calls included, per gradient step: what a compiler removes or fuses.
    aten_calls = sum(event.count for event in events if event.key.startswith("aten::")) / arguments.profile_steps
    total = sum(event.self_cpu_time_total for event in events)
    top = sorted(events, key=lambda event: event.self_cpu_time_total, reverse=True)[: arguments.profile_top]
    rows = [
        {
            "op": event.key,
            "calls": event.count,
            "self_cpu_ms": event.self_cpu_time_total / 1000,
            "self_cpu_ms_per_step": event.self_cpu_time_total / 1000 / arguments.profile_steps,
            "share": event.self_cpu_time_total / total,
        }
        for event in top
    ]
    return rows, wall_ms, aten_calls


def profile_table(rows: list[dict[str, Any]]) -> str:
    lines = ["| op | calls | self CPU ms per step | share of self CPU |", "|---|---|---|---|"]
    lines += [f"| {r['op']} | {r['calls']} | {r['self_cpu_ms_per_step']:.2f} | {r['share']:.1%} |" for r in rows]
    return "\n".join(lines)


def parse_arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=DEFAULT_TASKS)
    parser.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=list(LEARNERS))
    parser.add_argument(
        "--hmp-variants",
        nargs="+",
        default=[],
        help='HMP arguments per variant, e.g. "gradient_steps:1,n_action_samples:10": one more learner per HMP preset',
    )
    parser.add_argument("--warmup-steps", type=int, default=1500, help="env steps of learn() before timing")
    parser.add_argument("--learning-starts", type=int, default=500, help="the same for every learner")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps-per-round", type=int, default=100, help="env steps per learner per round")
    parser.add_argument("--gradient-steps-per-round", type=int, default=10, help="lone gradient steps (and floors)")
    parser.add_argument("--device", default="cpu", help='"cpu" or "cuda"')
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these sizes on CPU)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tiny", action="store_true", help="tiny networks and batches (tests)")
    parser.add_argument("--out", type=Path, help="folder for bench_step.md and bench_step.json (profile_step.*)")
    parser.add_argument("--profile", action="store_true", help="only profile gradient steps of one learner")
    parser.add_argument(
        "--compile-time", action="store_true", help="only time the first compiled step, with an empty and a warm cache"
    )
    parser.add_argument("--first-step-compile-seconds", metavar="LEARNER", help=argparse.SUPPRESS)
    parser.add_argument("--profile-task", help="default: the first of --tasks")
    parser.add_argument("--profile-learner", default="hmp_nkcd", help="a learner key, e.g. hmp_nkcd or hmp_nkcd+compile:true")
    parser.add_argument("--profile-steps", type=int, default=6)
    parser.add_argument("--profile-top", type=int, default=15)
    arguments = parser.parse_args()
    try:
        for variant in arguments.hmp_variants:
            parse_variant(variant)
        if split_learner(arguments.profile_learner)[0] not in LEARNERS:
            parser.error(f"--profile-learner {arguments.profile_learner!r}: start with one of {list(LEARNERS)}.")
    except ValueError as error:
        parser.error(str(error))
    hmp_presets = [learner for learner in arguments.learners if learner in PRESETS]
    variants = [f"{preset}+{variant}" for variant in arguments.hmp_variants for preset in hmp_presets]
    if arguments.hmp_variants and not hmp_presets:
        parser.error("--hmp-variants needs an HMP preset among --learners (hmp_nkcd or hmp_mpo).")
    arguments.learners = [*hmp_presets, *variants, *(learner for learner in arguments.learners if learner not in PRESETS)]
    if arguments.warmup_steps <= arguments.learning_starts:
        parser.error(f"--warmup-steps ({arguments.warmup_steps}) must exceed --learning-starts, so that the warm-up trains.")
    if min(arguments.rounds, arguments.steps_per_round, arguments.gradient_steps_per_round, arguments.profile_steps) < 1:
        parser.error("--rounds, --steps-per-round, --gradient-steps-per-round and --profile-steps must be positive.")
    return arguments


def write_outputs(out: Path | None, stem: str, markdown: str, content: dict[str, Any]) -> None:
    if out is None:
        return
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.md").write_text(markdown + "\n")
    (out / f"{stem}.json").write_text(json.dumps(content, indent=2, default=repr) + "\n")
    print(f"\nWrote {out / f'{stem}.md'} and {out / f'{stem}.json'}")


def main() -> None:
    arguments = parse_arguments()
    th.set_num_threads(arguments.threads)
    device = th.device(arguments.device)
    if device.type == "cuda" and not th.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device is available here.")
    if arguments.first_step_compile_seconds:
        seconds = first_step_compile_seconds(arguments.first_step_compile_seconds, arguments.tasks[0], arguments)
        print(json.dumps({"compile_seconds": seconds}))
        return
    start_description = device_description(device)
    print(describe(start_description), flush=True)

    if arguments.compile_time:
        records = compile_times(arguments)
        markdown = f"{describe(start_description)}\n\n{compile_table(records)}"
        print(f"\n{compile_table(records)}")
        write_outputs(arguments.out, "compile_time", markdown, {"device": start_description, "results": records})
        return

    if arguments.profile:
        rows, wall_ms, aten_calls = profile_gradient_steps(arguments, device)
        task = arguments.profile_task or arguments.tasks[0]
        header = (
            f"torch.profiler, {learner_label(arguments.profile_learner)} on {task}: {arguments.profile_steps} gradient "
            f"steps, {wall_ms:.1f} ms per step under the profiler, {aten_calls:.0f} aten op calls per step (nested calls "
            f"included); top {len(rows)} ops by self CPU time"
        )
        markdown = f"{describe(start_description)}\n\n{header}\n\n{profile_table(rows)}"
        print(f"\n{header}\n\n{profile_table(rows)}")
        content = {
            "device": start_description,
            "arguments": vars(arguments),
            "wall_ms_per_step": wall_ms,
            "aten_calls_per_step": aten_calls,
            "top": rows,
        }
        write_outputs(arguments.out, "profile_step", markdown, content)
        return

    records = []
    for task in arguments.tasks:
        print(f"{task}: building {', '.join(arguments.learners)}, warm-up of {arguments.warmup_steps} env steps", flush=True)
        started = time.perf_counter()
        records += measure_task(task, list(arguments.learners), arguments, device)
        print(f"{task}: done in {time.perf_counter() - started:.0f} s", flush=True)
    end_description = device_description(device)
    notes = sorted({note for record in records for note in record["notes"]})
    settings = (
        f"learning_starts {arguments.learning_starts} for every learner (instead of the zoo's), warm-up "
        f"{arguments.warmup_steps} env steps, {arguments.rounds} rounds of {arguments.steps_per_round} env steps and "
        f"{arguments.gradient_steps_per_round} lone gradient steps per learner; medians over rounds"
        + (", tiny networks (--tiny)" if arguments.tiny else "")
    )
    load_end = "/".join(f"{value:.1f}" for value in end_description["load_average"])
    markdown = "\n".join(
        [
            describe(start_description) + f" (at the end: {load_end})",
            "",
            settings + ".",
            *(f"Note: {note}" for note in notes),
            "",
            markdown_tables(records),
        ]
    )
    print("\n" + markdown)
    content = {"device": start_description, "load_average_end": end_description["load_average"], "arguments": vars(arguments)}
    write_outputs(arguments.out, "bench_step", markdown, {**content, "notes": notes, "results": records})


if __name__ == "__main__":
    main()
