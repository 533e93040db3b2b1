import sys
from pathlib import Path

import pytest

from sb3_hmp.zoo.experiments import TrainRun, config_file_for, launch_run, make_grid


def test_each_algorithm_uses_its_config_file():
    assert config_file_for("hmp") == Path("zoo_configs/hmp.yml")
    assert config_file_for("hmp_std0.3") == Path("zoo_configs/hmp.yml")
    assert config_file_for("ddpg") == Path("zoo_configs/ddpg.yml")


def test_grid_is_task_major_and_commands_are_rl_zoo_runs():
    runs = make_grid(["hmp_nc2", "sac"], ["Pendulum-v1", "Hopper-v5"], [0, 1], Path("logs/x"), 500, 100, 2, ("-P",))
    assert [(run.env_id, run.algo, run.seed) for run in runs[:3]] == [
        ("Pendulum-v1", "hmp_nc2", 0),
        ("Pendulum-v1", "hmp_nc2", 1),
        ("Pendulum-v1", "sac", 0),
    ]
    assert len(runs) == 8
    command = runs[0].command("python")
    assert command[:3] == ["python", "-m", "sb3_hmp.train"]
    for option, value in (("--algo", "hmp_nc2"), ("-conf", "zoo_configs/hmp.yml"), ("-f", "logs/x"), ("-n", "500")):
        assert command[command.index(option) + 1] == value
    assert command[-1] == "-P"
    assert "-n" not in TrainRun("sac", "Pendulum-v1", 0, Path("logs")).command()


@pytest.mark.parametrize(
    ("algos", "tasks", "seeds", "message"),
    [([], ["Pendulum-v1"], [0], "at least one"), (["tqc"], ["Pendulum-v1"], [0], "no config file zoo_configs/tqc.yml")],
)
def test_bad_grids_are_refused(algos, tasks, seeds, message):
    with pytest.raises(ValueError, match=message):
        make_grid(algos, tasks, seeds, Path("logs"))


def test_launch_returns_no_folder_when_the_run_fails_early(tmp_path):
    run = TrainRun("hmp_missing_variant", "Pendulum-v1", 0, tmp_path)
    process, folder = launch_run(run, tmp_path / "out.log", cwd=Path.cwd())
    assert process.wait() != 0
    assert folder is None
    assert "no variant 'missing_variant'" in (tmp_path / "out.log").read_text()
    assert sys.executable in run.command()


def _params_items(command: list[str]) -> list[str]:
    assert command.count("-params") == 1  # rl-zoo would keep only the last
    items = command[command.index("-params") + 1 :]
    return items[: next((i for i, item in enumerate(items) if item.startswith("-")), len(items))]


def test_a_checkpointed_run_adds_its_checkpoint_callback_to_the_users_callbacks():
    import ast

    checkpoint = {
        "sb3_hmp.common.checkpoints.CrashSafeCheckpoint": {
            "save_freq": 1000,
            "save_path": "logs/x/checkpoints/hmp_nc2_sb3_hmp-dmc-finger-spin-v0_seed3",
        }
    }
    run = TrainRun("hmp_nc2", "sb3_hmp/dmc-finger-spin-v0", 3, Path("logs/x"), checkpoint_freq=1000)
    assert run.checkpoint_folder == Path("logs/x/checkpoints/hmp_nc2_sb3_hmp-dmc-finger-spin-v0_seed3")
    assert [ast.literal_eval(item[len("callback:") :]) for item in _params_items(run.command())] == [[checkpoint]]

    own = {"rl_zoo3.callbacks.RawStatisticsCallback": {}}
    for given, expected in ((own, [own, checkpoint]), ([own, "my.Callback"], [own, "my.Callback", checkpoint])):
        extra = ("-params", "learning_starts:10", f"callback:{given!r}", "-P")
        run = TrainRun("hmp_nc2", "sb3_hmp/dmc-finger-spin-v0", 3, Path("logs/x"), extra_args=extra, checkpoint_freq=1000)
        command = run.command()
        items = _params_items(command)
        assert items[0] == "learning_starts:10" and len(items) == 2
        assert ast.literal_eval(items[1][len("callback:") :]) == expected
        assert command[-1] == "-P"
    extra = ("-params", "learning_starts:10")
    command = TrainRun("sac", "Pendulum-v1", 0, Path("logs/x"), extra_args=extra, checkpoint_freq=1000).command()
    assert _params_items(command)[0] == "learning_starts:10"
    sac_checkpoint = {"save_freq": 1000, "save_path": "logs/x/checkpoints/sac_Pendulum-v1_seed0"}
    assert ast.literal_eval(_params_items(command)[1][len("callback:") :]) == [
        {"sb3_hmp.common.checkpoints.CrashSafeCheckpoint": sac_checkpoint}
    ]
    assert "callback" not in " ".join(TrainRun("sac", "Pendulum-v1", 0, Path("logs/x")).command())


def test_a_grid_refuses_a_checkpoint_frequency_below_one_or_callbacks_it_cannot_join():
    with pytest.raises(ValueError, match="checkpoint frequency must be a positive integer"):
        make_grid(["sac"], ["Pendulum-v1"], [0], Path("logs"), checkpoint_freq=0)
    with pytest.raises(ValueError, match="give your callbacks as a Python literal list"):
        make_grid(["sac"], ["Pendulum-v1"], [0], Path("logs"), extra_args=("-params", "callback:make()"), checkpoint_freq=10)
    assert make_grid(["sac"], ["Pendulum-v1"], [0], Path("logs"), extra_args=("-params", "callback:make()"))


def test_a_checkpointed_grid_refuses_runs_that_would_share_a_checkpoint_folder(tmp_path):
    with pytest.raises(ValueError, match="repeat a run"):
        make_grid(["sac"], ["Pendulum-v1"], [0, 0], tmp_path, checkpoint_freq=10)
    assert len(make_grid(["sac"], ["Pendulum-v1"], [0, 0], tmp_path)) == 2  # without checkpoints nothing is shared

    earlier = make_grid(["sac"], ["Pendulum-v1"], [0, 1], tmp_path, checkpoint_freq=10)
    earlier[1].checkpoint_folder.mkdir(parents=True)
    assert make_grid(["sac"], ["Pendulum-v1"], [0, 1], tmp_path, checkpoint_freq=10)  # an empty folder holds no run
    (earlier[1].checkpoint_folder / "checkpoint_000000000010").mkdir()
    with pytest.raises(
        ValueError,
        match=r"Pendulum-v1_seed1 already holds an earlier run's checkpoints. If that run stopped, continue it with --resume",
    ):
        make_grid(["sac"], ["Pendulum-v1"], [0, 1], tmp_path, checkpoint_freq=10)
    assert make_grid(["sac"], ["Pendulum-v1"], [0], tmp_path, checkpoint_freq=10)
    assert make_grid(["sac"], ["Pendulum-v1"], [0, 1], tmp_path / "other", checkpoint_freq=10)
