import numpy as np
import pandas as pd
import pytest
import yaml

from sb3_hmp.zoo.results import find_runs, markdown_table, read_run, summary_table
from tests.zoo_runs import STEPS, TASK, zoo_logs  # noqa: F401


def test_runs_are_read_from_rl_zoo_folders(zoo_logs):  # noqa: F811
    records = find_runs([zoo_logs])
    assert [(record.algo, record.seed) for record in records] == [("hmp_tiny", 0), ("hmp_tiny", 1), ("sac", 0), ("sac", 1)]
    for record in records:
        assert record.env_id == TASK
        assert record.model_path.is_file()
        assert record.wall_time_s > 0
        assert np.all(record.mean_returns < 0)  # Pendulum returns
    table = summary_table(records)
    assert list(table["timesteps"]) == [STEPS] * 4
    for record, final in zip(records, table["final_return"], strict=True):
        with np.load(record.path / "evaluations.npz") as evaluations:
            assert final == pytest.approx(evaluations["results"][-1].mean())


def test_runs_without_evaluations_are_skipped(tmp_path):
    (tmp_path / "sac" / "Pendulum-v1_1").mkdir(parents=True)
    assert find_runs([tmp_path]) == []


def test_markdown_table_formats_floats():
    text = markdown_table(pd.DataFrame({"algo": ["a", "b"], "score": [1.234, 5.0]}))
    assert text.splitlines() == ["| algo | score |", "|---|---|", "| a | 1.2 |", "| b | 5.0 |"]


def _run_with_config(folder, algo: str, config: dict, results=((-1000.0,),)):
    run = folder / algo / "Pendulum-v1_1"
    (run / "Pendulum-v1").mkdir(parents=True)
    timesteps = 100 * np.arange(1, len(results) + 1)
    np.savez(run / "evaluations.npz", timesteps=timesteps, results=np.array(results))
    (run / "Pendulum-v1" / "args.yml").write_text(yaml.dump({"env": "Pendulum-v1", "seed": 0}))
    (run / "Pendulum-v1" / "config.yml").write_text(yaml.dump(config))
    return read_run(run)


@pytest.mark.parametrize(
    "algo, config, expected",
    [
        ("hmp_mpo", {"gradient_steps": 4, "train_freq": 2}, 2.0),
        ("sac", {"gradient_steps": 8, "train_freq": [8, "step"]}, 1.0),
        ("sac", {"gradient_steps": -1, "train_freq": 4}, 1.0),  # SB3: as many gradient steps as env steps
        # Left out of the configuration: the class defaults, HMP's two gradient steps and SB3's one per env step.
        ("hmp_mpo", {"batch_size": 32}, 2.0),
        ("sac", {"batch_size": 256}, 1.0),
    ],
)
def test_the_cadence_is_read_from_the_runs_configuration(tmp_path, algo, config, expected):
    assert _run_with_config(tmp_path, algo, config).updates_per_env_step == expected


def test_a_cadence_counted_in_episodes_has_no_fixed_rate(tmp_path):
    assert np.isnan(_run_with_config(tmp_path, "sac", {"train_freq": [1, "episode"]}).updates_per_env_step)


def test_final_and_best_are_means_over_each_evaluations_episodes(tmp_path):
    # Three evaluations of two episodes: means -900, -400 and -650.
    results = ((-1000.0, -800.0), (-500.0, -300.0), (-600.0, -700.0))
    row = summary_table([_run_with_config(tmp_path, "sac", {}, results)]).iloc[0]
    assert (row["timesteps"], row["final_return"], row["best_return"]) == (300, -650.0, -400.0)


@pytest.mark.parametrize(
    "algo, config, expected",
    [("hmp_nkcd", {"n_action_samples": 10}, 10), ("sac", {"batch_size": 256}, None)],
)
def test_the_action_samples_are_read_from_the_runs_configuration(tmp_path, algo, config, expected):
    assert _run_with_config(tmp_path, algo, config).action_samples == expected


def test_success_rates_and_the_steps_to_a_rate_come_from_the_evaluations_successes(tmp_path):
    folder = tmp_path / "hmp" / "sb3_hmp-metaworld-drawer-close-v3_1"
    folder.mkdir(parents=True)
    # Four evaluations of five episodes: 0/5, 2/5, 4/5 and 3/5 succeeded.
    successes = np.array([[0, 0, 0, 0, 0], [1, 0, 1, 0, 0], [1, 1, 1, 0, 1], [1, 1, 0, 1, 0]], dtype=bool)
    np.savez(folder / "evaluations.npz", timesteps=np.array([10, 20, 30, 40]), results=np.zeros((4, 5)), successes=successes)
    record = read_run(folder)
    np.testing.assert_allclose(record.success_rates, [0.0, 0.4, 0.8, 0.6])
    assert record.steps_to_success(0.8) == 30 and record.steps_to_success(0.4) == 20 and record.steps_to_success(0.9) is None
    # A task without success (the Control Suite) has none.
    np.savez(folder / "evaluations.npz", timesteps=np.array([10]), results=np.zeros((1, 5)), successes=np.zeros((0,)))
    assert read_run(folder).success_rates is None and read_run(folder).steps_to_success(0.8) is None
