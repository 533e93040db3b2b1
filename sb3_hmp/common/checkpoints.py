"""
Crash-safe checkpoints of an off-policy model (HMP): model, replay buffer (behaviour log-probs included), VecNormalize
statistics and every RNG state, written atomically, and the helper that resumes from them.

The mechanics take the model, or the algorithm class to load with, as an argument and never import a learner, so that
``sb3_hmp.hmp`` can depend on this module (through ``model_files``) without an import cycle.

A checkpoint is a folder ``checkpoint_<num_timesteps>`` written under a temporary name and renamed when complete, so a
crash (SIGKILL, full disk) during a save leaves the previous checkpoints as they were. Resuming at a checkpoint that
falls on an episode end of every env continues exactly like the uninterrupted run; see ``docs/reliability.md``.
"""

import os
import pickle
import random
import shutil
from copy import deepcopy
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

SelfOffPolicyAlgorithm = TypeVar("SelfOffPolicyAlgorithm", bound=OffPolicyAlgorithm)

CHECKPOINT_PREFIX = "checkpoint_"
MODEL_FILE = "model.zip"
REPLAY_BUFFER_FILE = "replay_buffer.pkl"
RNG_STATES_FILE = "rng_states.pkl"
VEC_NORMALIZE_FILE = "vec_normalize.pkl"
_TEMPORARY_MARK = ".tmp-"


def checkpoint_steps(path: Path) -> int | None:
    """:return: The ``num_timesteps`` of a complete checkpoint folder, None for anything else (e.g. a temporary one)."""
    name = path.name
    if not path.is_dir() or not name.startswith(CHECKPOINT_PREFIX) or not name[len(CHECKPOINT_PREFIX) :].isdigit():
        return None
    return int(name[len(CHECKPOINT_PREFIX) :])


def list_checkpoints(directory: str | os.PathLike[str]) -> list[Path]:
    """:return: The complete checkpoints in ``directory``, oldest first."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = [(steps, path) for path in directory.iterdir() if (steps := checkpoint_steps(path)) is not None]
    return [path for _, path in sorted(found)]


def latest_checkpoint(directory: str | os.PathLike[str]) -> Path | None:
    """:return: The newest complete checkpoint in ``directory``, or None."""
    checkpoints = list_checkpoints(directory)
    return checkpoints[-1] if checkpoints else None


def _fsync(path: Path) -> None:
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def _rng_states(model: BaseAlgorithm) -> dict[str, Any]:
    env = model.get_env()
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": th.get_rng_state(),
        "cuda": th.cuda.get_rng_state_all() if th.cuda.is_available() else None,
        "action_space": model.action_space.np_random.bit_generator.state,
        # The envs' own generators draw the initial states of the next episodes.
        "envs": None if env is None else env.get_attr("np_random"),
    }


def _restore_rng_states(model: BaseAlgorithm, states: dict[str, Any]) -> None:
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    th.set_rng_state(states["torch"])
    if states["cuda"] is not None and th.cuda.is_available() and len(states["cuda"]) == th.cuda.device_count():
        th.cuda.set_rng_state_all(states["cuda"])
    model.action_space.np_random.bit_generator.state = states["action_space"]
    env = model.get_env()
    if env is None or states["envs"] is None:
        return
    for index, generator in enumerate(states["envs"]):
        env.set_attr("np_random", generator, indices=[index])
    # SB3's VecEnv.seed() stores seeds for the next reset, which would replace the restored generators. It has no
    # public way to drop them, so the private reset of that list is used.
    env.unwrapped._reset_seeds()


def save_checkpoint(model: OffPolicyAlgorithm, directory: str | os.PathLike[str], keep_last: int = 2) -> Path:
    """
    Write ``<directory>/checkpoint_<num_timesteps>`` atomically and delete all but the ``keep_last`` newest.

    :param model: The model to save (with its replay buffer and, if any, VecNormalize statistics).
    :param directory: Folder of the checkpoints.
    :param keep_last: Number of complete checkpoints to keep (at least 1).
    :return: The checkpoint folder.
    :raises OSError: If writing fails (e.g. the disk is full); the partial files are removed first and the message names
        the newest intact checkpoint.
    """
    if isinstance(keep_last, bool) or not isinstance(keep_last, int) or keep_last < 1:
        raise ValueError(f"save_checkpoint: keep_last must be an integer >= 1, got {keep_last!r}.")
    directory = Path(directory)
    final = directory / f"{CHECKPOINT_PREFIX}{model.num_timesteps:012d}"
    temporary = directory / f".{final.name}{_TEMPORARY_MARK}{os.getpid()}"
    try:
        shutil.rmtree(temporary, ignore_errors=True)
        temporary.mkdir(parents=True)
        model.save(temporary / MODEL_FILE)
        model.save_replay_buffer(temporary / REPLAY_BUFFER_FILE)
        with open(temporary / RNG_STATES_FILE, "wb") as file:
            pickle.dump(_rng_states(model), file)
        vec_normalize = model.get_vec_normalize_env()
        if vec_normalize is not None:
            vec_normalize.save(str(temporary / VEC_NORMALIZE_FILE))
        for path in temporary.iterdir():
            _fsync(path)
        if final.exists():  # saved again at the same step: move the old one aside, it is replaced right after
            stale = directory / f".{final.name}.old{_TEMPORARY_MARK}{os.getpid()}"
            os.replace(final, stale)
            shutil.rmtree(stale)
        os.replace(temporary, final)
        _fsync(directory)
    except OSError as error:
        shutil.rmtree(temporary, ignore_errors=True)
        intact = latest_checkpoint(directory)
        raise OSError(
            error.errno,
            f"Could not write the checkpoint {final} ({error}); nothing of it was kept. The newest intact checkpoint is "
            f"{intact}. Free disk space or lower keep_last, then resume with load_checkpoint.",
        ) from error
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    for old in list_checkpoints(directory)[:-keep_last]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def remove_stale_temporaries(directory: str | os.PathLike[str]) -> None:
    """Delete the temporary folders that a process killed during a save left in ``directory``."""
    directory = Path(directory)
    if directory.is_dir():
        for path in directory.iterdir():
            if path.name.startswith(f".{CHECKPOINT_PREFIX}") and _TEMPORARY_MARK in path.name:
                shutil.rmtree(path, ignore_errors=True)


def load_checkpoint(
    model_class: type[SelfOffPolicyAlgorithm],
    path: str | os.PathLike[str],
    env: GymEnv | None = None,
    device: th.device | str = "auto",
    **kwargs: Any,
) -> SelfOffPolicyAlgorithm:
    """
    Load a checkpoint so that ``model.learn(remaining, reset_num_timesteps=False)`` continues the run: the same
    parameters, target networks, duals, optimizer states, step counters, replay buffer and RNG states.

    The envs are reset here (their simulator state is not part of a checkpoint), with the generators they had at the
    save, and the VecNormalize statistics are restored after that reset so it does not count the first observation twice.

    :param model_class: The algorithm class that saved the checkpoint, e.g. ``sb3_hmp.HMP``; its ``load`` reads the model.
    :param path: A checkpoint folder, or a folder of checkpoints (the newest complete one is used).
    :param env: The env to continue with, unnormalized (a saved VecNormalize is put around it) and with as many envs
        as at the save. None (as in SB3's ``load``) loads without an env, e.g. to inspect the model; pass one to resume.
    :param device: Device of the loaded model.
    :param kwargs: Passed on to ``model_class.load``.
    :return: The model.
    """
    if not (isinstance(model_class, type) and issubclass(model_class, OffPolicyAlgorithm)):
        raise TypeError(
            f"load_checkpoint: model_class must be the off-policy algorithm class that saved the checkpoint, got "
            f"{model_class!r}. Pass it first: load_checkpoint(HMP, path, env) with `from sb3_hmp import HMP`."
        )
    checkpoint = Path(path)
    if checkpoint_steps(checkpoint) is None:
        newest = latest_checkpoint(checkpoint)
        if newest is None:
            raise FileNotFoundError(
                f"load_checkpoint: {checkpoint} is neither a checkpoint folder ({CHECKPOINT_PREFIX}<steps>) nor a folder "
                "holding one. Pass the save_path of the CrashSafeCheckpoint callback or one of its checkpoint folders."
            )
        checkpoint = newest
    missing = [name for name in (MODEL_FILE, REPLAY_BUFFER_FILE, RNG_STATES_FILE) if not (checkpoint / name).is_file()]
    if missing:
        raise FileNotFoundError(f"load_checkpoint: {checkpoint} lacks {missing}; it was not written by save_checkpoint.")
    with open(checkpoint / RNG_STATES_FILE, "rb") as file:
        rng_states = pickle.load(file)
    n_envs = env.num_envs if isinstance(env, VecEnv) else 1
    if env is not None and rng_states["envs"] is not None and len(rng_states["envs"]) != n_envs:
        raise ValueError(
            f"load_checkpoint: the checkpoint holds {len(rng_states['envs'])} envs, the given env has {n_envs}. Pass an "
            f"env with the same number of envs to resume, or load the model alone with {model_class.__name__}.load."
        )
    vec_normalize: VecNormalize | None = None
    if env is not None and (checkpoint / VEC_NORMALIZE_FILE).is_file():
        if isinstance(env, VecNormalize):
            raise ValueError(
                "load_checkpoint: the checkpoint holds VecNormalize statistics, so pass the env without VecNormalize; "
                "it is wrapped with the saved statistics."
            )
        vec_env = env if isinstance(env, VecEnv) else DummyVecEnv([lambda: env])  # type: ignore[list-item, return-value]
        vec_normalize = VecNormalize.load(str(checkpoint / VEC_NORMALIZE_FILE), vec_env)
        env = vec_normalize
    model = model_class.load(checkpoint / MODEL_FILE, env=env, device=device, **kwargs)
    model.load_replay_buffer(checkpoint / REPLAY_BUFFER_FILE)
    _restore_rng_states(model, rng_states)
    if env is not None:
        _reset_envs(model, vec_normalize)
    return model


def _reset_envs(model: OffPolicyAlgorithm, vec_normalize: VecNormalize | None) -> None:
    # What SB3's _setup_learn does at a reset, done here so the VecNormalize statistics can be put back afterwards.
    env = model.get_env()
    assert env is not None
    saved_statistics = deepcopy(vec_normalize.obs_rms) if vec_normalize is not None else None
    model._last_obs = env.reset()  # type: ignore[assignment]
    if vec_normalize is not None:
        vec_normalize.obs_rms = saved_statistics  # type: ignore[assignment]
        model._last_original_obs = vec_normalize.get_original_obs()
        model._last_obs = vec_normalize.normalize_obs(model._last_original_obs)  # type: ignore[assignment, arg-type]
    model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
    drop_unfinished = getattr(model.replay_buffer, "drop_unfinished_transitions", None)
    if drop_unfinished is not None:
        drop_unfinished()


class CrashSafeCheckpoint(BaseCallback):
    """
    Save a crash-safe checkpoint (see ``save_checkpoint``) every ``save_freq`` env steps and at the end of training.

    SB3's CheckpointCallback cannot serve here: it saves from ``on_step``, before that step's transition is stored and
    trained on, so a resume from it repeats or skips work, and it writes the files in place, not atomically. This
    callback saves at the start of a rollout, after the previous rollout's gradient steps, where a resumed
    ``learn(..., reset_num_timesteps=False)`` picks up exactly.

    :param save_freq: Env steps (over all envs) between checkpoints; a multiple of the episode length makes resumes
        exact (the envs are reset on resume).
    :param save_path: Folder of the checkpoints.
    :param keep_last: Number of checkpoints to keep.
    :param verbose: 1 prints each saved path.
    """

    def __init__(self, save_freq: int, save_path: str | os.PathLike[str], keep_last: int = 2, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(save_freq, bool) or not isinstance(save_freq, int) or save_freq < 1:
            raise ValueError(f"CrashSafeCheckpoint: save_freq must be a positive integer (env steps), got {save_freq!r}.")
        if isinstance(keep_last, bool) or not isinstance(keep_last, int) or keep_last < 1:
            raise ValueError(f"CrashSafeCheckpoint: keep_last must be an integer >= 1, got {keep_last!r}.")
        self.save_freq, self.save_path, self.keep_last = save_freq, Path(save_path), keep_last
        self._last_saved_steps = 0

    def _init_callback(self) -> None:
        self.save_path.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.save_path)

    def _on_training_start(self) -> None:
        self._last_saved_steps = self.model.num_timesteps

    def _save(self) -> None:
        assert isinstance(self.model, OffPolicyAlgorithm)
        path = save_checkpoint(self.model, self.save_path, self.keep_last)
        self._last_saved_steps = self.model.num_timesteps
        if self.model.get_env() is not None and np.all(self.model._last_episode_starts):
            # Every env has just auto-reset, and its generator has moved past that reset. A resume can only reset
            # again from the saved generator, so this run does the same: the episodes (0 steps old) draw a new initial
            # state, and the resumed run matches this one exactly.
            _reset_envs(self.model, self.model.get_vec_normalize_env())
        if self.verbose >= 1:
            print(f"Saved checkpoint {path}")

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps // self.save_freq > self._last_saved_steps // self.save_freq:
            self._save()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self.model.num_timesteps != self._last_saved_steps:
            self._save()
