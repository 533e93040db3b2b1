"""scripts/sweep.py on a local Ray instance with 2 tiny trials."""

import pandas as pd
import pytest

from tests.script_module import load_script
from tests.zoo_runs import TASK, run_python, tiny_variants_file


def test_local_sweep_runs_each_trial_through_rl_zoo_and_gathers_one_table(tmp_path):
    logs = tmp_path / "sweep"
    result = run_python(
        [
            *("scripts/sweep.py", "--algos", "hmp_tiny", "--tasks", TASK, "--seeds", "0", "1", "--steps", "200"),
            *("--eval-freq", "200", "--eval-episodes", "1", "--num-cpus", "2", "-f", str(logs)),
        ],
        tiny_variants_file(tmp_path),
        timeout=800,  # Ray's local start alone took almost 4 min beside the HOOF smoke and the other worker
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "[1/2" in result.stdout and "[2/2" in result.stdout
    table = pd.read_csv(logs / "sweep_results.csv")
    assert sorted(table["seed"]) == [0, 1]
    assert set(table["status"]) == {0}
    assert (table["timesteps"] == 200).all()
    # Each trial is an rl-zoo run with its own numbered folder, even when both start at once.
    assert sorted(path.name for path in (logs / "hmp_tiny").iterdir()) == [f"{TASK}_1", f"{TASK}_2"]
    assert sorted(table["path"].map(lambda path: path.rsplit("/", 1)[-1])) == [f"{TASK}_1", f"{TASK}_2"]
    assert "| hmp_tiny |" in (logs / "sweep_results.md").read_text()


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--algos", "tqc", "--tasks", TASK], "no config file zoo_configs/tqc.yml"),
        (["--algos", "sac", "--tasks", TASK, "--address", "auto", "--num-cpus", "2"], "only applies to a local Ray"),
    ],
)
def test_bad_arguments_are_refused_before_ray_starts(arguments, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stopped:
        load_script("sweep").main([*arguments, "-f", str(tmp_path)])
    assert message in str(stopped.value.code) + capsys.readouterr().err
    assert not (tmp_path / "sweep_results.csv").exists()
