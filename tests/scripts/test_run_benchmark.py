"""scripts/run_benchmark.py and the Makefile's benchmark targets (the shared tiny runs use the script itself)."""

import os
import subprocess

import pytest

from tests.script_module import load_script
from tests.zoo_runs import REPO, TASK, zoo_environment, zoo_logs  # noqa: F401


def test_the_grid_is_summarized_in_one_table(zoo_logs):  # noqa: F811
    lines = (zoo_logs / "results.md").read_text().splitlines()
    assert lines[0].startswith("| algo | env | seed | timesteps | final_return |")
    assert sorted(line.split(" | ")[0].strip("| ") for line in lines[2:]) == ["hmp_tiny", "hmp_tiny", "sac", "sac"]
    assert len(list((zoo_logs / "stdout").glob("*.log"))) == 4


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--algos", "sac", "--tasks", TASK, "--jobs", "0"], "--jobs must be a positive integer"),
        (["--algos", "hmp", "--tasks", TASK, "--seeds"], "expected at least one argument"),
        (["--algos", "crossq", "--tasks", TASK], "no config file zoo_configs/crossq.yml"),
        (["--tasks", TASK], "--algos and --tasks are required (or --resume"),
        (["--resume", "--algos", "sac"], "--resume continues the runs in -f with their own settings"),
        (["--resume", "--checkpoint-freq", "100"], "drop --algos, --tasks, --checkpoint-freq"),
        (["--algos", "sac", "--tasks", TASK, "--checkpoint-freq", "0"], "checkpoint frequency must be a positive"),
        (["--algos", "sac", "--tasks", TASK, "--continue"], "--continue needs --checkpoint-freq"),
    ],
)
def test_bad_arguments_are_refused(arguments, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stopped:
        load_script("run_benchmark").main([*arguments, "-f", str(tmp_path)])
    assert message in str(stopped.value.code) + capsys.readouterr().err
    assert not (tmp_path / "results.md").exists()


def test_make_prints_the_figure_targets_with_overrides():
    # Under `make test` the outer make's MAKEFLAGS would make this one print "Entering/Leaving directory" lines.
    environment = {key: value for key, value in os.environ.items() if key not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS")}
    result = subprocess.run(
        ["make", "--no-print-directory", "-n", "benchmark-fig4", "TASKS=Pendulum-v1", "SEEDS=4 5", "STEPS=300", "JOBS=2"],
        cwd=REPO,
        env=environment,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    command = result.stdout.strip().splitlines()[-1]
    for part in ("--seeds 4 5", "--jobs 2", "--steps 300", "--tasks Pendulum-v1", "-f logs/fig4"):
        assert part in command
    assert "--algos hmp_nkcd hmp_n hmp_k hmp_c hmp_d hmp_rhpo ddpg" in command


@pytest.mark.slow
def test_make_benchmark_fig3_then_plots_end_to_end(tmp_path):
    # Runs in the repository: make's targets write under logs/fig3 (about 10 minutes on 2 cores).
    environment = {key: value for key, value in zoo_environment(tmp_path).items() if key != "SB3_HMP_VARIANTS"}
    benchmark = subprocess.run(
        ["make", "benchmark-fig3", "STEPS=2000", "SEEDS=0"], cwd=REPO, env=environment, capture_output=True, text=True
    )
    assert benchmark.returncode == 0, benchmark.stdout + benchmark.stderr
    for algo in ("hmp_nc2", "hmp_nc9", "hmp_n0.3", "hmp_c2", "hmp_c9"):
        assert (REPO / "logs/fig3" / algo).is_dir()
    plots = subprocess.run(
        ["make", "plots", "PLOT_FOLDERS=logs/fig3"], cwd=REPO, env=environment, capture_output=True, text=True
    )
    assert plots.returncode == 0, plots.stdout + plots.stderr
    assert (REPO / "logs/fig3/plots/learning_curves.png").is_file()
    assert (REPO / "logs/fig3/plots/results.md").is_file()


def _run_folder(log_folder, algo: str, seed: int, number: int, finished: bool, checkpoint_steps: int | None):
    """A run folder as rl-zoo leaves it, writing its checkpoints where ``TrainRun.checkpoint_folder`` says."""
    import yaml

    from sb3_hmp.common.checkpoints import CHECKPOINT_PREFIX
    from sb3_hmp.zoo.experiments import CHECKPOINT_CALLBACK, TrainRun

    env_name = TASK.replace("/", "-")
    run = log_folder / algo / f"{env_name}_{number}"
    (run / env_name).mkdir(parents=True)
    checkpoints = TrainRun(algo, TASK, seed, log_folder).checkpoint_folder
    (run / env_name / "args.yml").write_text(yaml.dump({"env": TASK, "seed": seed, "algo": algo}))
    config = {"callback": [{CHECKPOINT_CALLBACK: {"save_freq": 100, "save_path": str(checkpoints)}}]}
    (run / env_name / "config.yml").write_text(yaml.dump(config))
    if finished:
        (run / f"{env_name}.zip").write_bytes(b"model")
    if checkpoint_steps is not None:
        (checkpoints / f"{CHECKPOINT_PREFIX}{checkpoint_steps:012d}").mkdir(parents=True)
    return run


def test_a_continued_grid_skips_finished_runs_resumes_interrupted_ones_and_starts_the_rest(tmp_path):
    from sb3_hmp.zoo.experiments import make_grid

    run_benchmark = load_script("run_benchmark")
    _run_folder(tmp_path, "sac", 0, 1, finished=True, checkpoint_steps=200)
    interrupted = _run_folder(tmp_path, "sac", 1, 2, finished=False, checkpoint_steps=100)
    _run_folder(tmp_path, "sac", 2, 3, finished=False, checkpoint_steps=None)  # stopped before its first checkpoint
    runs = make_grid(["sac"], [TASK], [0, 1, 2, 3], tmp_path, 300, 100, 1, (), 100, require_free_checkpoints=False)

    finished, to_resume, to_start = run_benchmark.split_grid(runs, tmp_path)

    assert [run.seed for run in finished] == [0]
    assert [(run.seed, folder) for run, folder in to_resume] == [(1, interrupted)]
    assert [run.seed for run in to_start] == [2, 3]
    # Without --continue the same grid is refused, since seeds 0 and 1 left checkpoints in the log folder.
    with pytest.raises(ValueError, match="already holds an earlier run's checkpoints"):
        make_grid(["sac"], [TASK], [0, 1, 2, 3], tmp_path, 300, 100, 1, (), 100)
