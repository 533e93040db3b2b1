import numpy as np
import pandas as pd

from sb3_hmp.zoo.results import find_runs, markdown_table, summary_table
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
    assert table["final_return"].tolist() == [record.mean_returns[-1] for record in records]


def test_runs_without_evaluations_are_skipped(tmp_path):
    (tmp_path / "sac" / "Pendulum-v1_1").mkdir(parents=True)
    assert find_runs([tmp_path]) == []


def test_markdown_table_formats_floats():
    text = markdown_table(pd.DataFrame({"algo": ["a", "b"], "score": [1.234, 5.0]}))
    assert text.splitlines() == ["| algo | score |", "|---|---|", "| a | 1.2 |", "| b | 5.0 |"]
