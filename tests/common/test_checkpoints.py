"""Crash-safe checkpoints: atomic writes, full state on resume, SIGKILL fault injection, exact interrupted resumes."""

import ast
import errno
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_hmp import HMP
from sb3_hmp.common.checkpoints import (
    CrashSafeCheckpoint,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    save_checkpoint,
)
from tests.common.checkpoint_worker import EPISODE_STEPS, SAVE_FREQ, make_env, make_model

REPO_ROOT = Path(__file__).resolve().parents[2]


def _assert_same_parameters(first, second) -> None:
    a, b = first.policy.state_dict(), second.policy.state_dict()
    assert a.keys() == b.keys()
    different = [key for key in a if not th.equal(a[key], b[key])]
    assert not different, f"{len(different)} of {len(a)} tensors differ, e.g. {different[:3]}"
    for name in ("log_temperature", "log_penalty_temperature", "log_multipliers"):
        assert th.equal(getattr(first.duals, name), getattr(second.duals, name)), name


def _optimizer_tensors(optimizer: th.optim.Optimizer) -> list[th.Tensor]:
    return [value for state in optimizer.state_dict()["state"].values() for value in state.values()]


def test_checkpoint_restores_every_piece_of_state(tmp_path):
    model = make_model(make_env())
    # Ends on an episode end, where the callback resets the envs of the live run the way a resume does.
    model.learn(2 * EPISODE_STEPS, callback=CrashSafeCheckpoint(SAVE_FREQ, tmp_path))
    path = latest_checkpoint(tmp_path)
    rng = (random.getstate(), np.random.get_state(), th.get_rng_state(), model.action_space.np_random.bit_generator.state)
    random.random(), np.random.rand(), th.rand(1)  # what happens between a crash and a resume

    resumed = load_checkpoint(HMP, path, make_env())
    _assert_same_parameters(model, resumed)  # actor, critic and both target networks are in the policy
    assert th.equal(next(model.actor_target.parameters()), next(resumed.actor_target.parameters()))
    for optimizer in (lambda m: m.actor.optimizer, lambda m: m.critic.optimizer, lambda m: m.dual_optimizer):
        saved, loaded = _optimizer_tensors(optimizer(model)), _optimizer_tensors(optimizer(resumed))
        assert saved and all(th.equal(a, b) for a, b in zip(saved, loaded, strict=True))
    for name in ("num_timesteps", "_n_updates", "_episode_num"):
        assert getattr(resumed, name) == getattr(model, name), name
    for name in ("observations", "actions", "rewards", "dones", "discounts", "behaviour_log_probs"):
        np.testing.assert_array_equal(getattr(resumed.replay_buffer, name), getattr(model.replay_buffer, name))
    assert resumed.replay_buffer.pos == model.replay_buffer.pos
    assert np.isfinite(resumed.replay_buffer.behaviour_log_probs[: resumed.replay_buffer.pos]).all()
    assert random.getstate() == rng[0]
    assert all(np.array_equal(a, b) for a, b in zip(np.random.get_state()[1:3], rng[1][1:3], strict=True))
    assert th.equal(th.get_rng_state(), rng[2])
    assert resumed.action_space.np_random.bit_generator.state == rng[3]
    np.testing.assert_array_equal(resumed._last_obs, model._last_obs)  # the envs' generators were restored too


@pytest.mark.parametrize("normalize", [False, True], ids=["plain", "vecnormalize"])
def test_interrupted_run_matches_uninterrupted_run_exactly(tmp_path, normalize):
    uninterrupted = make_model(make_env(), normalize)
    uninterrupted.learn(3 * SAVE_FREQ, callback=CrashSafeCheckpoint(SAVE_FREQ, tmp_path / "a"))

    interrupted = make_model(make_env(), normalize)
    interrupted.learn(2 * SAVE_FREQ, callback=CrashSafeCheckpoint(SAVE_FREQ, tmp_path / "b"))
    del interrupted
    random.random(), np.random.rand(), th.rand(1)
    resumed = load_checkpoint(HMP, tmp_path / "b", make_env())
    assert resumed.num_timesteps == 2 * SAVE_FREQ
    resumed.learn(SAVE_FREQ, reset_num_timesteps=False, callback=CrashSafeCheckpoint(SAVE_FREQ, tmp_path / "b"))

    assert resumed.num_timesteps == uninterrupted.num_timesteps and resumed._n_updates == uninterrupted._n_updates
    _assert_same_parameters(uninterrupted, resumed)
    np.testing.assert_array_equal(uninterrupted.replay_buffer.observations, resumed.replay_buffer.observations)
    if normalize:
        np.testing.assert_array_equal(
            uninterrupted.get_vec_normalize_env().obs_rms.mean, resumed.get_vec_normalize_env().obs_rms.mean
        )


def test_sigkill_mid_run_then_resume_continues_and_matches_uninterrupted_run(tmp_path):
    save_path = tmp_path / "checkpoints"
    child_env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO_ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-m", "tests.common.checkpoint_worker", str(save_path), "100000"],
        cwd=REPO_ROOT,
        env=child_env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 120
        while (latest_checkpoint(save_path) is None or len(list_checkpoints(save_path)) < 2) and child.poll() is None:
            assert time.monotonic() < deadline, "the child wrote no second checkpoint in 120 s"
            time.sleep(0.05)
        assert child.poll() is None, f"the child exited early: {child.stderr.read().decode()[-2000:]}"
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL

    checkpoint = latest_checkpoint(save_path)
    assert checkpoint is not None
    resumed = load_checkpoint(HMP, save_path, make_env())
    steps_at_kill = resumed.num_timesteps
    assert steps_at_kill >= 2 * SAVE_FREQ and steps_at_kill % SAVE_FREQ == 0
    resumed.learn(SAVE_FREQ, reset_num_timesteps=False, callback=CrashSafeCheckpoint(SAVE_FREQ, save_path))
    assert resumed.num_timesteps == steps_at_kill + SAVE_FREQ
    assert all(th.isfinite(p).all() for p in resumed.policy.parameters())

    uninterrupted = make_model(make_env())
    uninterrupted.learn(steps_at_kill + SAVE_FREQ, callback=CrashSafeCheckpoint(SAVE_FREQ, tmp_path / "reference"))
    _assert_same_parameters(uninterrupted, resumed)


def test_failed_save_leaves_previous_checkpoint_intact_and_no_partial_files(tmp_path, monkeypatch):
    model = make_model(make_env())
    model.learn(EPISODE_STEPS)
    previous = save_checkpoint(model, tmp_path)
    previous_files = {path.name: path.read_bytes() for path in previous.iterdir()}
    model.learn(EPISODE_STEPS, reset_num_timesteps=False)

    def disk_full(path):
        Path(path).write_bytes(b"half a buffer")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(model, "save_replay_buffer", disk_full)
    with pytest.raises(OSError, match=rf"No space left on device.*intact checkpoint is {previous}\. Free disk space") as error:
        save_checkpoint(model, tmp_path)
    assert error.value.errno == errno.ENOSPC
    assert sorted(path.name for path in tmp_path.iterdir()) == [previous.name]
    assert {path.name: path.read_bytes() for path in previous.iterdir()} == previous_files
    assert load_checkpoint(HMP, tmp_path, make_env()).num_timesteps == EPISODE_STEPS


def test_leftovers_of_a_killed_save_are_ignored_and_cleaned(tmp_path):
    model = make_model(make_env())
    complete = save_checkpoint(model, tmp_path)
    leftover = tmp_path / ".checkpoint_000000000100.tmp-12345"
    leftover.mkdir()
    (leftover / "model.zip").write_bytes(b"truncated")
    assert latest_checkpoint(tmp_path) == complete
    CrashSafeCheckpoint(SAVE_FREQ, tmp_path).init_callback(model)
    assert not leftover.exists() and complete.exists()


def test_only_the_newest_checkpoints_are_kept(tmp_path):
    model = make_model(make_env())
    model.learn(3 * SAVE_FREQ, callback=CrashSafeCheckpoint(SAVE_FREQ, tmp_path, keep_last=2))
    assert [path.name for path in list_checkpoints(tmp_path)] == ["checkpoint_000000000100", "checkpoint_000000000150"]
    assert not [path for path in tmp_path.iterdir() if path.name.startswith(".")]


@pytest.mark.parametrize(
    "make_call, error, match",
    [
        (lambda tmp: CrashSafeCheckpoint(0, tmp), ValueError, "save_freq must be a positive integer"),
        (lambda tmp: CrashSafeCheckpoint(10, tmp, keep_last=0), ValueError, "keep_last must be an integer >= 1"),
        (lambda tmp: load_checkpoint(HMP, tmp, make_env()), FileNotFoundError, "neither a checkpoint folder"),
        (lambda tmp: load_checkpoint(HMP, tmp / "missing", make_env()), FileNotFoundError, "neither a checkpoint folder"),
        (lambda tmp: load_checkpoint(tmp, make_env()), TypeError, r"model_class must be .* load_checkpoint\(HMP, path, env\)"),
        (lambda tmp: load_checkpoint(dict, tmp, make_env()), TypeError, "model_class must be the off-policy algorithm class"),
    ],
    ids=["save_freq", "keep_last", "empty-folder", "missing-folder", "path-first", "not-an-algorithm"],
)
def test_bad_checkpoint_arguments_are_rejected(tmp_path, make_call, error, match):
    with pytest.raises(error, match=match):
        make_call(tmp_path)


def test_resuming_with_another_number_of_envs_is_rejected(tmp_path):
    save_checkpoint(make_model(make_env()), tmp_path)
    with pytest.raises(ValueError, match="holds 1 envs, the given env has 2"):
        load_checkpoint(HMP, tmp_path, make_env(n_envs=2))


def test_a_folder_without_the_checkpoint_files_is_rejected(tmp_path):
    (tmp_path / "checkpoint_000000000050").mkdir()
    with pytest.raises(FileNotFoundError, match=r"lacks \['model.zip', 'replay_buffer.pkl', 'rng_states.pkl'\]"):
        load_checkpoint(HMP, tmp_path, make_env())


CHECKPOINT_WITHOUT_THE_LEARNER = """
import sys
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from sb3_hmp.common.checkpoints import latest_checkpoint, load_checkpoint, save_checkpoint
import sb3_hmp.common.model_files  # noqa: F401  (the other half of the former cycle)

env = make_vec_env("Pendulum-v1", n_envs=1, seed=0)
model = SAC("MlpPolicy", env, learning_starts=10, batch_size=8, buffer_size=100, seed=0)
model.learn(20)
save_checkpoint(model, sys.argv[1])
resumed = load_checkpoint(SAC, latest_checkpoint(sys.argv[1]), make_vec_env("Pendulum-v1", n_envs=1))
assert isinstance(resumed, SAC) and resumed.num_timesteps == 20 and resumed.replay_buffer.pos == 20
"""


def test_checkpoints_neither_import_nor_need_the_learner(tmp_path):
    # A fresh interpreter that imports the checkpoint mechanics first: the former cycle through model_files failed here.
    result = subprocess.run(
        [sys.executable, "-c", CHECKPOINT_WITHOUT_THE_LEARNER, str(tmp_path)],
        cwd=REPO_ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    # The module itself names no learner: the algorithm class comes in as an argument.
    source = ast.parse((REPO_ROOT / "sb3_hmp" / "common" / "checkpoints.py").read_text())
    imported = [node.module for node in ast.walk(source) if isinstance(node, ast.ImportFrom)]
    imported += [alias.name for node in ast.walk(source) if isinstance(node, ast.Import) for alias in node.names]
    assert not [name for name in imported if name and (name == "sb3_hmp" or name.startswith("sb3_hmp.hmp"))]
