"""scripts/plot_results.py on the logs of the shared tiny runs (HMP and SAC on Pendulum, 2 seeds each)."""

from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from sb3_hmp.zoo.results import RunRecord
from tests.script_module import load_script
from tests.zoo_runs import TASK, run_python, variants_file, zoo_logs  # noqa: F401


def _assert_non_trivial_png(path, min_width=400):
    image = matplotlib.image.imread(path)
    assert image.shape[1] >= min_width and image.shape[0] >= 200
    # A drawn figure has ink on a white background: its pixels vary.
    assert float(np.var(image[..., :3])) > 1e-3


@pytest.fixture(scope="module")
def plots(zoo_logs, variants_file, tmp_path_factory):  # noqa: F811
    output = tmp_path_factory.mktemp("plots")
    result = run_python(
        [
            *("scripts/plot_results.py", "-f", str(zoo_logs), "-o", str(output), "--episode-steps", "200"),
            *("--bootstrap-reps", "200", "--max-component-plots", "1"),
        ],
        variants_file,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return output


def test_every_plot_is_written_and_drawn(plots):
    stem = f"hmp_tiny_{TASK}"
    expected = ["learning_curves.png", "aggregate_iqm.png", f"components_{stem}.png", f"tsne_{stem}.png"]
    assert sorted(path.name for path in plots.glob("*.png")) == sorted(expected)
    for name in expected:
        _assert_non_trivial_png(plots / name)


def test_results_table_lists_both_algorithms_and_the_aggregate(plots):
    text = (plots / "results.md").read_text()
    final_rows = [line for line in text.splitlines() if line.startswith(f"| {TASK} |")]
    assert [row.split(" | ")[1] for row in final_rows] == ["hmp_tiny", "sac"]
    assert all(" | 2 | 300 | " in row for row in final_rows)
    assert "## Aggregate IQM of normalized final scores" in text
    assert "Pendulum-v1: (-1600.0, 0.0)" in text
    iqm_rows = [line for line in text.splitlines() if line.startswith("| hmp_tiny |") or line.startswith("| sac |")]
    for row in iqm_rows:
        iqm, low, high = (float(cell) for cell in row.strip("| ").split(" | ")[1:])
        # Pendulum's returns lie in about [-3260, 0], so a score normalized by (-1600, 0) lies in [-1.04, 1]: an
        # untrained 300-step agent can score below 0.
        assert -1.04 <= low <= iqm <= high <= 1.0


def test_an_empty_or_missing_folder_is_an_error(tmp_path, capsys):
    plot_results = load_script("plot_results")
    with pytest.raises(SystemExit) as stopped:
        plot_results.main(["-f", str(tmp_path)])
    assert "no runs with evaluations.npz" in str(stopped.value.code)
    with pytest.raises(SystemExit):
        plot_results.main(["-f", str(tmp_path / "missing")])
    assert "no such folder" in capsys.readouterr().err


def test_runs_of_one_algorithm_at_two_cadences_are_drawn_apart():
    plot_results = load_script("plot_results")

    def record(algo, env_id, seed, gradient_steps):
        steps, returns = np.array([10]), np.array([float(seed)])
        hyperparams = {"gradient_steps": gradient_steps, "train_freq": 1}
        return RunRecord(algo, env_id, seed, Path(f"{algo}_{seed}"), steps, returns, 1.0, hyperparams)

    records = [
        record("hmp_nkcd", "task-a", 0, 1),
        record("hmp_nkcd", "task-a", 1, 2),
        record("hmp_nkcd", "task-a", 2, 2),
        record("hmp_nkcd", "task-b", 0, 2),  # one cadence on this task, but two on task-a: the same label as there
        record("sac", "task-a", 0, 1),
        record("sac", "task-b", 0, 1),  # one cadence everywhere: the plain name
    ]
    grouped = plot_results.group_runs(records)
    seeds = {task: {label: [run.seed for run in runs] for label, runs in groups.items()} for task, groups in grouped.items()}
    assert seeds == {
        "task-a": {"hmp_nkcd x1": [0], "hmp_nkcd x2": [1, 2], "sac": [0]},
        "task-b": {"hmp_nkcd x2": [0], "sac": [0]},
    }
    scores, tasks = plot_results.normalized_final_scores(grouped)
    assert tasks == ["task-a", "task-b"]
    assert set(scores) == {"hmp_nkcd x2", "sac"}  # only the labels found on both tasks enter the aggregate
    text = plot_results.results_markdown(
        grouped, {"hmp_nkcd x2": 0.5, "sac": 0.4}, {"hmp_nkcd x2": (0.4, 0.6), "sac": (0.3, 0.5)}, tasks
    )
    assert "Left out, not run on every task: hmp_nkcd x1." in text
    colors = plot_results.curve_colors(grouped)
    assert sorted(colors) == ["hmp_nkcd x1", "hmp_nkcd x2", "sac"] and len(set(colors.values())) == 3


def test_runs_at_another_sample_count_get_their_own_label():
    plot_results = load_script("plot_results")

    def record(seed, gradient_steps, samples):
        hyperparams = {"gradient_steps": gradient_steps, "train_freq": 1, "n_action_samples": samples}
        return RunRecord("hmp_nkcd", "task-a", seed, Path(f"run_{seed}"), np.array([10]), np.array([0.0]), 1.0, hyperparams)

    grouped = plot_results.group_runs([record(0, 2, 20), record(1, 1, 20), record(2, 1, 10)])
    assert {label: [run.seed for run in runs] for label, runs in grouped["task-a"].items()} == {
        "hmp_nkcd x2 N20": [0],
        "hmp_nkcd x1 N20": [1],
        "hmp_nkcd x1 N10": [2],
    }
