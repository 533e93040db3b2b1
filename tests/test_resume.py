"""
``python -m sb3_hmp.resume`` (through ``scripts/run_benchmark.py --resume``): an rl-zoo run killed after a checkpoint
and resumed ends where the uninterrupted run ends, in its own folder, with its evaluation and monitor history whole;
and bad input is refused before any work.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch as th

from sb3_hmp import HMP
from tests.zoo_runs import REPO, TASK, run_python, tiny_variants_file

EPISODE = 200  # Pendulum-v1's time limit
SAVE_FREQ = 2 * EPISODE
EVAL_FREQ = 150
TOTAL = 4 * EPISODE
CRASH_AT = 650  # after the checkpoint at 400, the evaluations at 450 and 600 and the episode ending at 600


def _train(log_folder: Path, variants: Path, crash_marker: Path | None = None):
    # Through the benchmark runner, which adds the checkpoint callback to the user's -params callbacks.
    extra = []
    if crash_marker is not None:
        crash = {"tests.zoo.crash_callbacks.CrashOnce": {"at_steps": CRASH_AT, "marker": str(crash_marker)}}
        extra = ["--", "-params", f"callback:{[crash]!r}"]
    return run_python(
        [
            *("scripts/run_benchmark.py", "--algos", "hmp_tiny", "--tasks", TASK, "--seeds", "0", "--steps", str(TOTAL)),
            *("--eval-freq", str(EVAL_FREQ), "--eval-episodes", "1", "--checkpoint-freq", str(SAVE_FREQ)),
            *("-f", str(log_folder), *extra),
        ],
        variants,
    )


def _monitor(run_folder: Path) -> pd.DataFrame:
    return pd.read_csv(run_folder / "0.monitor.csv", skiprows=1)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An uninterrupted run, and the same run killed at 650 steps and resumed from its checkpoint at 400."""
    base = tmp_path_factory.mktemp("resume")
    variants = tiny_variants_file(base)
    uninterrupted = _train(base / "uninterrupted", variants)
    assert uninterrupted.returncode == 0, uninterrupted.stdout + uninterrupted.stderr
    crashed = _train(base / "crashed", variants, crash_marker=base / "crashed.marker")
    assert crashed.returncode != 0 and (base / "crashed.marker").exists(), crashed.stdout + crashed.stderr
    run_folder = base / "crashed" / "hmp_tiny" / f"{TASK}_1"
    assert not (run_folder / f"{TASK}.zip").exists()
    # A copy of the stopped run, with its checkpoints, for the --checkpoints test below.
    shutil.copytree(run_folder, base / "copy" / "run")
    shutil.copytree(base / "crashed" / "checkpoints", base / "copy" / "checkpoints")
    before_resume = {
        "evaluations": np.load(run_folder / "evaluations.npz")["timesteps"].tolist(),
        "episodes": len(_monitor(run_folder)),
    }
    resumed = run_python(["scripts/run_benchmark.py", "--resume", "-f", str(base / "crashed")], variants)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "1 interrupted runs with checkpoints" in resumed.stdout
    (resume_log,) = (base / "crashed" / "stdout").glob("resume_*.log")
    return {
        "uninterrupted": base / "uninterrupted" / "hmp_tiny" / f"{TASK}_1",
        "resumed": run_folder,
        "variants": variants,
        "copy": base / "copy",
        "before_resume": before_resume,  # type: ignore[dict-item]
        "output": resume_log.read_text(),  # type: ignore[dict-item]
    }


def test_the_crash_left_work_after_the_checkpoint_that_the_resume_redoes(runs):
    # Without these the test below would not check the truncation of the history.
    assert runs["before_resume"]["evaluations"] == [150, 300, 450, 600]
    assert runs["before_resume"]["episodes"] == 3
    assert f"at {SAVE_FREQ} steps" in runs["output"] and "2 evaluations so far" in runs["output"]


def test_a_resumed_run_ends_with_the_uninterrupted_runs_parameters(runs):
    uninterrupted = HMP.load(runs["uninterrupted"] / f"{TASK}.zip", device="cpu")
    resumed = HMP.load(runs["resumed"] / f"{TASK}.zip", device="cpu")
    assert resumed.num_timesteps == uninterrupted.num_timesteps == TOTAL
    assert resumed._n_updates == uninterrupted._n_updates > 0
    reference = uninterrupted.policy.state_dict()
    for name, value in resumed.policy.state_dict().items():
        assert th.equal(value, reference[name]), name


def test_a_resumed_run_keeps_one_history_of_training_episodes_and_evaluations(runs):
    uninterrupted, resumed = _monitor(runs["uninterrupted"]), _monitor(runs["resumed"])
    # Each episode once, and the same episodes as the uninterrupted run (the training is the same).
    assert resumed["l"].cumsum().tolist() == [200, 400, 600, 800]
    np.testing.assert_array_equal(resumed["r"].to_numpy(), uninterrupted["r"].to_numpy())
    assert (resumed["t"].diff().dropna() >= 0).all()  # times from the run's start, not the resume's
    header = (runs["resumed"] / "0.monitor.csv").read_text().splitlines()[0]
    assert header.startswith("#") and (runs["resumed"] / "0.monitor.csv").read_text().count("#{") == 1
    with np.load(runs["resumed"] / "evaluations.npz") as evaluations:
        timesteps, results = evaluations["timesteps"].tolist(), evaluations["results"]
    with np.load(runs["uninterrupted"] / "evaluations.npz") as reference:
        # On the uninterrupted run's grid (150 does not divide the checkpoint's 400), each evaluation once.
        assert timesteps == reference["timesteps"].tolist() == [150, 300, 450, 600, 750]
        # Up to the checkpoint these are the crashed process's own; after it the eval env starts from its seed again.
        np.testing.assert_array_equal(results[:2], reference["results"][:2])
    resumes = json.loads((runs["resumed"] / "resumes.json").read_text())
    assert [resume["checkpoint_steps"] for resume in resumes] == [SAVE_FREQ]
    assert resumes[0]["resumed_at"] >= resumes[0]["checkpoint_time"]
    wall_time = json.loads((runs["resumed"] / "wall_time.json").read_text())["wall_time_s"]
    started = next(runs["resumed"].glob("*/args.yml")).stat().st_mtime
    elapsed = (runs["resumed"] / f"{TASK}.zip").stat().st_mtime - started
    pause = resumes[0]["resumed_at"] - resumes[0]["checkpoint_time"]
    assert 0 < wall_time <= elapsed - pause + 1.0


def test_resuming_a_finished_run_is_refused_and_changes_nothing(runs):
    run_folder = runs["uninterrupted"]
    before = {path: path.stat().st_mtime for path in run_folder.rglob("*")}
    result = run_python(["-m", "sb3_hmp.resume", str(run_folder)], runs["variants"])
    assert result.returncode != 0
    assert "sb3_hmp.resume: error:" in result.stderr and f"at {TOTAL} steps" in result.stderr
    assert {path: path.stat().st_mtime for path in run_folder.rglob("*")} == before
    assert not (run_folder / "resumes.json").exists()


def test_a_run_without_checkpoints_is_refused_with_the_fix(tmp_path):
    from sb3_hmp.zoo.resume import resume_run

    (tmp_path / "run" / TASK).mkdir(parents=True)
    (tmp_path / "run" / TASK / "args.yml").write_text("algo: hmp\nenv: Pendulum-v1\n")
    (tmp_path / "run" / TASK / "config.yml").write_text("learning_rate: 0.001\n")
    with pytest.raises(FileNotFoundError, match=r"saved no checkpoints.*--checkpoints"):
        resume_run(tmp_path / "run")
    with pytest.raises(FileNotFoundError, match=r"no complete checkpoint_<steps> folder"):
        resume_run(tmp_path / "run", checkpoints=tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match=r"has no \*/args\.yml"):
        resume_run(tmp_path)


def test_a_run_whose_config_was_edited_since_it_started_is_refused_and_left_as_it_was(runs, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(runs["copy"], copy)
    # As if zoo_configs/hmp.yml had been edited after the run started: the run's -conf now names an edited copy.
    edited = tmp_path / "hmp.yml"
    original = (REPO / "zoo_configs" / "hmp.yml").read_text()
    edited.write_text(original.replace("learning_rate: !!float 1e-3", "learning_rate: !!float 5e-4", 1))
    assert edited.read_text() != original
    (args_file,) = (copy / "run").glob("*/args.yml")
    args_file.write_text(args_file.read_text().replace("zoo_configs/hmp.yml", str(edited)))
    before = {path: path.stat().st_mtime_ns for path in copy.rglob("*")}
    arguments = ["-m", "sb3_hmp.resume", str(copy / "run"), "--checkpoints", str(next((copy / "checkpoints").iterdir()))]
    result = run_python(arguments, runs["variants"])
    assert result.returncode != 0
    assert "no longer gives the run's config.yml: ['learning_rate'] differ" in result.stderr
    assert {path: path.stat().st_mtime_ns for path in copy.rglob("*")} == before


def test_a_copied_run_resumed_from_its_copied_checkpoints_saves_there_not_in_the_originals(runs):
    # By then the original checkpoint folder holds the resumed run's final checkpoint, at 800 steps.
    (original,) = list((runs["resumed"].parents[1] / "checkpoints").iterdir())
    before = {path: path.stat().st_mtime_ns for path in original.rglob("*")}
    copy = runs["copy"]
    copied_checkpoints = copy / "checkpoints" / original.name
    arguments = ["-m", "sb3_hmp.resume", str(copy / "run"), "--checkpoints", str(copied_checkpoints)]
    result = run_python(arguments, runs["variants"])
    assert result.returncode == 0, result.stdout + result.stderr
    assert {path: path.stat().st_mtime_ns for path in original.rglob("*")} == before
    expected = [f"checkpoint_{SAVE_FREQ:012d}", f"checkpoint_{TOTAL:012d}"]
    assert sorted(path.name for path in copied_checkpoints.iterdir()) == expected
    assert HMP.load(copy / "run" / f"{TASK}.zip", device="cpu").num_timesteps == TOTAL
