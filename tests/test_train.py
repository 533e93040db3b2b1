"""Training through ``python -m sb3_hmp.train``: from the YAML files, continued from a saved agent, -optimize, bad input."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from sb3_hmp import HMP
from sb3_hmp.train import main
from tests.zoo_runs import (  # noqa: F401
    EVAL_FREQ,
    STEPS,
    TASK,
    run_folders,
    run_python,
    tiny_variants_file,
    variants_file,
    zoo_logs,
)


def _saved_config(run_folder: Path) -> dict:
    with (run_folder / TASK / "config.yml").open() as file:
        return dict(yaml.load(file, Loader=yaml.UnsafeLoader))


def test_hmp_variant_and_sac_train_from_their_yaml(zoo_logs):  # noqa: F811
    for algo in ("hmp_tiny", "sac"):
        folders = run_folders(zoo_logs, algo)
        # Two seeds started together still get a folder each (rl-zoo numbers them _1, _2).
        assert [folder.name for folder in folders] == [f"{TASK}_1", f"{TASK}_2"]
        for folder in folders:
            assert (folder / f"{TASK}.zip").is_file()
            with np.load(folder / "evaluations.npz") as evaluations:
                assert list(evaluations["timesteps"]) == [EVAL_FREQ, STEPS]
    hmp_config = _saved_config(run_folders(zoo_logs, "hmp_tiny")[0])
    # hmp.yml's Pendulum entry, overridden by the variant where it sets a key.
    assert hmp_config["learning_rate"] == 1e-3
    assert hmp_config["target_update_interval"] == 10
    assert hmp_config["policy_kwargs"]["critic_net_arch"] == [16]
    assert [spec["type"] for spec in hmp_config["policy_kwargs"]["components"]] == ["gaussian", "categorical"]
    assert _saved_config(run_folders(zoo_logs, "sac")[0])["learning_rate"] == 1e-3
    model = HMP.load(run_folders(zoo_logs, "hmp_tiny")[0] / f"{TASK}.zip", device="cpu")
    assert model.actor.n_components == 2
    assert model.num_timesteps == STEPS


def test_continue_training_from_a_saved_agent(zoo_logs, variants_file, tmp_path):  # noqa: F811
    saved = run_folders(zoo_logs, "hmp_tiny")[0] / f"{TASK}.zip"
    result = run_python(
        [
            *("-m", "sb3_hmp.train", "--algo", "hmp_tiny", "--env", TASK, "-conf", "zoo_configs/hmp.yml"),
            *("--gym-packages", "sb3_hmp.envs", "-f", str(tmp_path), "-n", "200", "--eval-freq", "-1"),
            *("--trained-agent", str(saved), "--seed", "3"),
        ],
        variants_file,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Loading pretrained agent" in result.stdout
    before = HMP.load(saved, device="cpu")
    after = HMP.load(tmp_path / "hmp_tiny" / f"{TASK}_1" / f"{TASK}.zip", device="cpu")
    # The gradient-step counter is saved with the agent, so it keeps counting from the first run.
    assert after._n_updates > before._n_updates + 50


def test_optimize_runs_two_trials_of_the_hmp_sampler(variants_file, tmp_path):  # noqa: F811
    result = run_python(
        [
            *("-m", "sb3_hmp.train", "--algo", "hmp_tiny", "--env", TASK, "-conf", "zoo_configs/hmp.yml"),
            *("--gym-packages", "sb3_hmp.envs", "-f", str(tmp_path), "-optimize", "--n-trials", "2", "--n-jobs", "1"),
            *("--sampler", "random", "--pruner", "none", "-n", "200", "--n-evaluations", "1", "--eval-episodes", "1"),
            *("--seed", "0"),
        ],
        variants_file,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    reports = list((tmp_path / "hmp_tiny").glob(f"report_{TASK}_2-trials-200-random-none_*.csv"))
    assert len(reports) == 1
    trials = pd.read_csv(reports[0])
    assert len(trials) == 2
    assert set(trials["state"]) == {"COMPLETE"}
    for parameter in ("learning_rate", "retrace_lambda", "epsilon", "sequence_length", "critic_net_arch"):
        assert f"params_{parameter}" in trials
    # A variant keeps its own components: they are not searched.
    assert "params_components" not in trials


def test_a_bad_key_stops_training_before_anything_is_built(tmp_path, monkeypatch):
    config = tmp_path / "bad.yml"
    config.write_text("Pendulum-v1:\n  n_timesteps: 1000\n  policy: 'MlpPolicy'\n  learning_rat: 0.001\n")
    logs = tmp_path / "logs"
    monkeypatch.delenv("SB3_HMP_VARIANTS", raising=False)
    with pytest.raises(SystemExit) as stopped:
        main(["--algo", "hmp", "--env", TASK, "-conf", str(config), "-f", str(logs)])
    assert "unknown key 'learning_rat'" in str(stopped.value.code)
    assert "Did you mean 'learning_rate'?" in str(stopped.value.code)
    assert not logs.exists()


def test_an_unknown_variant_names_the_known_ones(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_HMP_VARIANTS", str(tiny_variants_file(tmp_path)))
    with pytest.raises(SystemExit) as stopped:
        main(["--algo", "hmp_nope", "--env", TASK, "-conf", "zoo_configs/hmp.yml", "-f", str(tmp_path / "logs")])
    assert "no variant 'nope'" in str(stopped.value.code)
    assert "['tiny']" in str(stopped.value.code)
    assert not (tmp_path / "logs").exists()


def test_hmp_without_a_config_file_says_which_to_pass(monkeypatch):
    monkeypatch.delenv("SB3_HMP_VARIANTS", raising=False)
    with pytest.raises(SystemExit) as stopped:
        main(["--algo", "hmp", "--env", TASK])
    assert "-conf zoo_configs/hmp.yml" in str(stopped.value.code)
