"""scripts/results_table.py: small files copied without models, the table's numbers, the anchors, the markers."""

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("results_table", ROOT / "scripts" / "results_table.py")
assert spec is not None and spec.loader is not None
results_table = importlib.util.module_from_spec(spec)
spec.loader.exec_module(results_table)

ENV_ID = "sb3_hmp/dmc-cartpole-swingup-v0"


def make_run(
    logs: Path, algo: str, returns: list[list[float]], training_s: float | None, gradient_steps: int = 1, started: float = 0.0
) -> Path:
    run = logs / algo / "sb3_hmp-dmc-cartpole-swingup-v0_1"
    (run / "sb3_hmp-dmc-cartpole-swingup-v0").mkdir(parents=True)
    np.savez(run / "evaluations.npz", timesteps=np.array([10_000, 20_000]), results=np.array(returns))
    args_file = run / "sb3_hmp-dmc-cartpole-swingup-v0" / "args.yml"
    args_file.write_text(yaml.dump({"env": ENV_ID, "seed": 3}))
    config = {"gradient_steps": gradient_steps, "train_freq": 1}
    (run / "sb3_hmp-dmc-cartpole-swingup-v0" / "config.yml").write_text(yaml.dump(config))
    (run / "0.monitor.csv").write_text(f'#{{"t_start": {started}, "env_id": "{ENV_ID}"}}\nr,l,t\n')
    if training_s is not None:
        model = run / "sb3_hmp-dmc-cartpole-swingup-v0.zip"
        model.write_bytes(b"model")
        started = args_file.stat().st_mtime
        os.utime(model, (started + training_s, started + training_s))
    return run


def test_runs_are_copied_without_models_and_tabled_with_their_anchors(tmp_path):
    logs, results = tmp_path / "logs", tmp_path / "results"
    make_run(logs, "hmp_nc2", [[100.0, 120.0], [400.0, 420.0]], training_s=1800.0)
    make_run(logs, "sac", [[50.0, 60.0], [10.0, 30.0]], training_s=None)  # still training
    document = tmp_path / "results.md"
    document.write_text(f"# Results\n\n{results_table.BEGIN}\nold\n{results_table.END}\n\nAfter.\n")

    assert results_table.main(["-f", str(logs), "--results", str(results), "--doc", str(document), "--no-plot"]) == 0

    copied = results / "hmp_nc2" / "sb3_hmp-dmc-cartpole-swingup-v0_1"
    assert (copied / "evaluations.npz").is_file() and (copied / "sb3_hmp-dmc-cartpole-swingup-v0" / "args.yml").is_file()
    assert not list(results.rglob("*.zip"))
    text = document.read_text()
    assert "old" not in text and text.endswith("\n\nAfter.\n")
    # final = mean of the last evaluation, best = the best mean, 1800 s = 30 min, cartpole's anchors.
    assert "| cartpole-swingup | hmp_nc2 | 1 | 3 | 20000 | 410 | 410 | 30 | 829 | 792 |" in text
    # A run without its final model is kept with its evaluations so far, and said to be unfinished.
    assert "| cartpole-swingup | sac | 1 | 3 | 20000 | 20 | 55 | unfinished | 829 | 792 |" in text


def test_a_run_of_another_log_folder_with_the_same_name_is_kept_beside_the_first(tmp_path):
    first, second, results = tmp_path / "logs_a", tmp_path / "logs_b", tmp_path / "results"
    make_run(first, "hmp_nc2", [[100.0, 120.0], [400.0, 420.0]], training_s=1800.0, gradient_steps=1, started=1.0)
    make_run(second, "hmp_nc2", [[200.0, 220.0], [700.0, 720.0]], training_s=3000.0, gradient_steps=2, started=2.0)
    document = tmp_path / "results.md"
    document.write_text(f"{results_table.BEGIN}\n{results_table.END}\n")
    arguments = ["--results", str(results), "--doc", str(document), "--no-plot"]

    assert results_table.main(["-f", str(first), "-f", str(second), *arguments]) == 0
    # Copying the same runs again updates them in place rather than adding a third folder.
    assert results_table.main(["-f", str(second), *arguments]) == 0

    assert sorted(path.name for path in (results / "hmp_nc2").iterdir()) == [
        "sb3_hmp-dmc-cartpole-swingup-v0_1",
        "sb3_hmp-dmc-cartpole-swingup-v0_2",
    ]
    rows = [line for line in document.read_text().splitlines() if line.startswith("| cartpole-swingup |")]
    # One row per run, with its gradient steps per env step, ordered by it.
    assert rows == [
        "| cartpole-swingup | hmp_nc2 | 1 | 3 | 20000 | 410 | 410 | 30 | 829 | 792 |",
        "| cartpole-swingup | hmp_nc2 | 2 | 3 | 20000 | 710 | 710 | 50 | 829 | 792 |",
    ]


def test_a_document_without_markers_is_refused_and_left_unchanged(tmp_path):
    logs, results = tmp_path / "logs", tmp_path / "results"
    make_run(logs, "hmp_nc2", [[100.0], [200.0]], training_s=60.0)
    document = tmp_path / "results.md"
    document.write_text("no markers here\n")
    with pytest.raises(SystemExit, match="markers"):
        results_table.main(["-f", str(logs), "--results", str(results), "--doc", str(document), "--no-plot"])
    assert document.read_text() == "no markers here\n"
    assert not results.exists()
