"""
Resume an rl-zoo training run, in its own run folder, from the newest crash-safe checkpoint its
``CrashSafeCheckpoint`` callback wrote (``-params "callback:[{'sb3_hmp.common.checkpoints.CrashSafeCheckpoint':
{'save_freq': 10000, 'save_path': ...}}]"``, or ``scripts/run_benchmark.py --checkpoint-freq``).

rl-zoo3's own ``--trained-agent`` starts a new run from a saved model: a new folder, ``num_timesteps`` and the
evaluation schedule from 0, ``learning_starts`` random steps again and fresh RNG states. Here the run goes on where it
stopped: the same folder, step counter, evaluation grid, ``evaluations.npz`` history, monitor file, replay buffer and
RNG states, so the training is the uninterrupted run's (see ``docs/reliability.md`` for when that holds exactly).
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import rl_zoo3
import yaml
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from sb3_hmp.common.checkpoints import (
    CHECKPOINT_PREFIX,
    CrashSafeCheckpoint,
    checkpoint_steps,
    latest_checkpoint,
    load_checkpoint,
)
from sb3_hmp.zoo.experiment_manager import FixedEvaluationExperimentManager
from sb3_hmp.zoo.experiments import CHECKPOINT_CALLBACK
from sb3_hmp.zoo.results import WALL_TIME_FILE, read_zoo_file

RESUMES_FILE = "resumes.json"


def _zoo_file(run_folder: Path, name: str) -> Path:
    files = sorted(run_folder.glob(f"*/{name}"))
    if not files:
        raise FileNotFoundError(
            f"resume: {run_folder} has no */{name}; pass the run folder rl-zoo printed as 'Log path:', "
            "e.g. logs/hmp_nc2/sb3_hmp-dmc-finger-spin-v0_1."
        )
    return files[0]


def saved_arguments(run_folder: str | os.PathLike[str]) -> argparse.Namespace:
    """:return: The rl-zoo command-line arguments the run was started with (its ``args.yml``)."""
    run_folder = Path(run_folder)
    _zoo_file(run_folder, "args.yml")  # a clear error when it is missing
    return argparse.Namespace(**read_zoo_file(run_folder, "args.yml"))


def checkpoint_folder_of(hyperparams: dict[str, Any]) -> Path | None:
    """:return: The ``save_path`` of the run's ``CrashSafeCheckpoint`` callback, None if it has none."""
    callbacks = hyperparams.get("callback") or []
    for entry in callbacks if isinstance(callbacks, list) else [callbacks]:
        if isinstance(entry, dict) and CHECKPOINT_CALLBACK in entry:
            return Path(entry[CHECKPOINT_CALLBACK]["save_path"])
    return None


def _experiment_manager(args: argparse.Namespace, run_folder: Path) -> FixedEvaluationExperimentManager:
    # The arguments rl_zoo3.train passes, from the run's args.yml, with the run's own folder as the save path.
    manager = FixedEvaluationExperimentManager(
        args,
        args.algo,
        args.env,
        args.log_folder,
        args.tensorboard_log,
        args.n_timesteps,
        args.eval_freq,
        args.eval_episodes,
        args.save_freq,
        args.hyperparams,
        args.env_kwargs,
        args.eval_env_kwargs,
        "",
        False,
        seed=args.seed,
        log_interval=args.log_interval,
        save_replay_buffer=args.save_replay_buffer,
        verbose=args.verbose,
        vec_env_type=args.vec_env,
        n_eval_envs=args.n_eval_envs,
        device=args.device,
        config=args.conf_file,
        show_progress=args.progress,
    )
    manager.save_path = str(run_folder)
    manager.params_path = str(run_folder / manager.env_name)
    return manager


def _restore_evaluations(callback: EvalCallback, run_folder: Path, steps: int) -> int:
    """
    Put the run's evaluations up to the checkpoint back into the callback, so that it goes on appending to the same
    ``evaluations.npz`` and compares new returns with the run's best so far.

    :return: The number of evaluations kept (later ones were made after the checkpoint and will be made again).
    """
    path = run_folder / "evaluations.npz"
    if not path.is_file():
        return 0
    with np.load(path) as data:
        kept = data["timesteps"] <= steps
        callback.evaluations_timesteps = [int(value) for value in data["timesteps"][kept]]
        callback.evaluations_results = [list(row) for row in data["results"][kept]]
        callback.evaluations_length = [list(row) for row in data["ep_lengths"][kept]]
        if "successes" in data:
            callback.evaluations_successes = [list(row) for row in data["successes"][kept]]
    if callback.evaluations_results:
        callback.best_mean_reward = float(max(np.mean(row) for row in callback.evaluations_results))
        callback.last_mean_reward = float(np.mean(callback.evaluations_results[-1]))
    return len(callback.evaluations_timesteps)


def _truncate_monitor_files(run_folder: Path, steps_per_env: int) -> float | None:
    """
    Cut each ``<rank>.monitor.csv`` back to the episodes finished by the checkpoint (the stopped process went on
    writing rows that the resumed run will write again).

    :return: The first file's ``t_start``, so the resumed monitors count their ``t`` from the run's start.
    """
    t_start = None
    for path in sorted(run_folder.glob("*.monitor.csv")):
        lines = path.read_text().splitlines(keepends=True)
        if len(lines) < 2:  # created, but killed before its column line
            continue
        header, columns, *rows = lines
        kept, steps = [], 0
        for row in rows:
            steps += int(row.split(",")[1])
            if steps > steps_per_env:
                break
            kept.append(row)
        path.write_text(header + columns + "".join(kept))
        if t_start is None:
            t_start = float(json.loads(header.lstrip("#"))["t_start"])
    return t_start


def resume_run(run_folder: str | os.PathLike[str], checkpoints: str | os.PathLike[str] | None = None) -> Path:
    """
    Continue an interrupted rl-zoo run to its ``n_timesteps`` from its newest complete checkpoint, then save the final
    model as rl-zoo does. Run it from the directory the run was started in (its ``-conf`` path is relative to that).

    The run folder keeps its history: evaluations and monitor rows up to the checkpoint (later ones are made again),
    ``resumes.json`` (each resume's checkpoint and the time the run lay stopped) and, at the end, ``wall_time.json``,
    the training time without those pauses.

    :param run_folder: The run's folder, ``<log_folder>/<algo>/<env>_<id>``.
    :param checkpoints: The checkpoint folder (default: the ``save_path`` of the run's ``CrashSafeCheckpoint``); the
        resumed run saves its checkpoints there too, so a copied run folder does not write into the original's.
    :return: The checkpoint that was resumed.
    :raises FileNotFoundError: If the run folder or a checkpoint is missing.
    :raises ValueError: If the checkpoint is already at the run's ``n_timesteps``.
    """
    run_folder = Path(run_folder)
    args_file = _zoo_file(run_folder, "args.yml")
    args = saved_arguments(run_folder)
    _zoo_file(run_folder, "config.yml")
    saved_hyperparams = read_zoo_file(run_folder, "config.yml")
    folder = Path(checkpoints) if checkpoints is not None else checkpoint_folder_of(saved_hyperparams)
    if folder is None:
        raise FileNotFoundError(
            f"resume: the run in {run_folder} saved no checkpoints (no {CHECKPOINT_CALLBACK} in its callbacks). Pass "
            "checkpoints= (--checkpoints) if they are elsewhere; otherwise the run must be started again."
        )
    checkpoint = folder if checkpoint_steps(folder) is not None else latest_checkpoint(folder)
    if checkpoint is None:
        raise FileNotFoundError(f"resume: no complete {CHECKPOINT_PREFIX}<steps> folder in {folder}.")
    steps = checkpoint_steps(checkpoint)
    assert steps is not None

    algorithm = rl_zoo3.ALGOS.get(args.algo)
    if algorithm is None or not issubclass(algorithm, OffPolicyAlgorithm):
        raise ValueError(
            f"resume: --algo {args.algo} is not a registered off-policy algorithm, the only kind with checkpoints here."
        )
    manager = _experiment_manager(args, run_folder)
    hyperparams, current = manager.read_hyperparameters()
    # rl-zoo reads the -conf file again, which may have been edited since the run started; the run's own config.yml
    # (written the same way, so compared after the same YAML round trip) is what it trained with.
    current = dict(yaml.load(yaml.dump(current), Loader=yaml.UnsafeLoader))
    changed = sorted(key for key in {*current, *saved_hyperparams} if current.get(key) != saved_hyperparams.get(key))
    if changed:
        raise ValueError(
            f"resume: {args.conf_file} (with the run's -params and variant) no longer gives the run's config.yml: "
            f"{changed} differ. Restore the config the run started with, or start a new run."
        )
    _, manager.env_wrapper, manager.callbacks, manager.vec_env_wrapper = manager._preprocess_hyperparams(hyperparams)
    if steps >= manager.n_timesteps:
        raise ValueError(f"resume: {checkpoint} is at {steps} steps, already the run's n_timesteps ({manager.n_timesteps}).")

    resumed_at = time.time()
    resumes_file = run_folder / RESUMES_FILE
    resumes = json.loads(resumes_file.read_text()) if resumes_file.is_file() else []
    resumes.append({"checkpoint_steps": steps, "checkpoint_time": checkpoint.stat().st_mtime, "resumed_at": resumed_at})
    resumes_file.write_text(json.dumps(resumes, indent=1) + "\n")

    manager.create_callbacks()
    t_start = _truncate_monitor_files(run_folder, steps // manager.n_envs)
    # Append to the run's monitor files (SB3's Monitor starts new ones by default).
    manager.monitor_kwargs = {**manager.monitor_kwargs, "override_existing": False}
    env = manager.create_envs(manager.n_envs, no_log=False)
    if t_start is not None:
        env.env_method("set_wrapper_attr", "t_start", t_start)
    if isinstance(env, VecNormalize):
        env = env.venv  # load_checkpoint puts the checkpoint's own statistics around the env
    model = load_checkpoint(algorithm, checkpoint, env=env, device=args.device, verbose=args.verbose)

    for callback in manager.callbacks:
        # Env steps per env so far: evaluations and saves stay on the grid of the uninterrupted run.
        callback.n_calls = model.num_timesteps // model.n_envs
        if isinstance(callback, CrashSafeCheckpoint):
            callback.save_path = checkpoint.parent
        if isinstance(callback, EvalCallback):
            kept = _restore_evaluations(callback, run_folder, model.num_timesteps)
            print(f"Resuming {run_folder} at {model.num_timesteps} steps from {checkpoint}, {kept} evaluations so far")

    learn_kwargs: dict[str, Any] = {"callback": manager.callbacks, "reset_num_timesteps": False}
    if args.log_interval > -1:
        learn_kwargs["log_interval"] = args.log_interval
    elif args.log_interval < -1:
        learn_kwargs["log_interval"] = None
    model.learn(manager.n_timesteps - model.num_timesteps, **learn_kwargs)
    manager.save_trained_model(model)
    pauses = sum(resume["resumed_at"] - resume["checkpoint_time"] for resume in resumes)
    wall_time_s = time.time() - args_file.stat().st_mtime - pauses
    (run_folder / WALL_TIME_FILE).write_text(json.dumps({"wall_time_s": wall_time_s}) + "\n")
    assert model.env is not None
    model.env.close()
    return checkpoint


def unfinished_runs(log_folder: str | os.PathLike[str]) -> list[Path]:
    """
    :param log_folder: An rl-zoo ``-f`` folder.
    :return: Its run folders (``<algo>/<env>_<id>``) without a final model that have a complete checkpoint to resume.
    """
    found = []
    for args_file in sorted(Path(log_folder).glob("*/*/*/args.yml")):
        run_folder = args_file.parent.parent
        env_name = str(saved_arguments(run_folder).env).replace("/", "-")
        if (run_folder / f"{env_name}.zip").is_file():
            continue
        folder = checkpoint_folder_of(read_zoo_file(run_folder, "config.yml"))
        if folder is not None and latest_checkpoint(folder) is not None:
            found.append(run_folder)
    return found


def resume_command(run_folder: Path, python: str = sys.executable) -> list[str]:
    """:return: The ``python -m sb3_hmp.resume`` command line that continues ``run_folder``."""
    return [python, "-m", "sb3_hmp.resume", str(run_folder)]
