"""scripts/manipulation_table.py: success rates at chosen steps, steps to a rate, per task, learner and seed."""

import numpy as np
import pytest
import yaml

from tests.script_module import load_script

manipulation_table = load_script("manipulation_table")
TASK = "sb3_hmp/metaworld-drawer-close-v3"


def _run(logs, algo, seed, successes):
    """A finished zoo run of ``algo`` with evaluations every 10k steps; ``successes`` are per-evaluation counts of 10."""
    folder = logs / algo / f"{TASK.replace('/', '-')}_{seed + 1}"
    (folder / TASK.replace("/", "-")).mkdir(parents=True)
    (folder / TASK.replace("/", "-") / "args.yml").write_text(yaml.safe_dump({"env": TASK, "seed": seed}))
    per_episode = np.array([[episode < count for episode in range(10)] for count in successes])
    timesteps = 10_000 * np.arange(1, len(successes) + 1)
    results = np.full((len(successes), 10), 100.0 * seed) + per_episode * 1000.0
    np.savez(folder / "evaluations.npz", timesteps=timesteps, results=results, successes=per_episode)


@pytest.fixture
def document(tmp_path):
    doc = tmp_path / "results.md"
    doc.write_text("# Results\n\n<!-- manipulation-table -->\nold\n<!-- /manipulation-table -->\n\nafter\n")
    return doc


def test_the_table_gives_each_seed_and_the_mean_over_seeds(tmp_path, document):
    logs = tmp_path / "logs"
    _run(logs, "hmp", 0, [0, 3, 6, 8, 9, 9, 10, 10, 10, 10])
    _run(logs, "hmp", 1, [0, 0, 2, 5, 9, 10, 10, 10, 10, 10])
    _run(logs, "sac", 0, [1, 9, 10, 10, 10])  # unfinished: five evaluations so far
    results = tmp_path / "results"
    args = ["-f", str(logs), "--results", str(results), "--doc", str(document)]
    assert manipulation_table.main(args) == 0
    text = document.read_text()
    rows = {line.split(" | ")[1]: line for line in text.splitlines() if line.startswith("| drawer-close-v3")}
    assert set(rows) == {"hmp", "sac"}
    # Success at 10k, 50k, 100k; the first evaluation at 0.8 or above; the final return (mean of each last evaluation).
    assert (
        "| 0, 1 | 0.00 (0.00, 0.00) | 0.90 (0.90, 0.90) | 1.00 (1.00, 1.00) | 40k, 50k | 1050.0 (1000.0, 1100.0) |"
        in (rows["hmp"])
    )
    assert "| 0 | 0.10 | 1.00 | n/a | 20k | 1000.0 |" in rows["sac"]
    assert text.startswith("# Results\n\n<!-- manipulation-table -->\n| task |") and text.endswith(
        "<!-- /manipulation-table -->\n\nafter\n"
    )
    assert (results / "success_rates.png").stat().st_size > 10_000
    # Redrawn from the copied files alone, the table is the same.
    document.write_text(text.replace("| drawer-close-v3", "| edited"))
    assert manipulation_table.main(["--results", str(results), "--doc", str(document), "--no-plot"]) == 0
    assert document.read_text() == text


def test_a_rate_that_no_run_reaches_is_said_so(tmp_path, document):
    _run(tmp_path / "logs", "hmp", 0, [0, 1, 2])
    args = ["-f", str(tmp_path / "logs"), "--results", str(tmp_path / "r"), "--doc", str(document), "--no-plot"]
    manipulation_table.main([*args, "--rate", "0.9"])
    assert "| not reached |" in document.read_text()


def test_bad_input_is_refused_before_anything_is_copied(tmp_path, document):
    with pytest.raises(SystemExit):
        manipulation_table.main(["--results", str(tmp_path / "r"), "--doc", str(document), "--rate", "1.5"])
    with pytest.raises(SystemExit):
        manipulation_table.main(["-f", str(tmp_path / "missing"), "--results", str(tmp_path / "r"), "--doc", str(document)])
    assert not (tmp_path / "r").exists()
