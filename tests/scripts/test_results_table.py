"""scripts/results_table.py: small files copied without models, the table's numbers, the anchors, the markers."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from sb3_hmp.zoo.results import read_run
from tests.script_module import load_script

results_table = load_script("results_table")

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
    assert "| cartpole-swingup | hmp_nc2 | 1 | 20 | 3 | 20000 | 410 | 410 | 30 | 829 | 792 |" in text
    # A run without its final model is kept with its evaluations so far, and said to be unfinished.
    assert "| cartpole-swingup | sac | 1 | - | 3 | 20000 | 20 | 55 | unfinished | 829 | 792 |" in text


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
        "| cartpole-swingup | hmp_nc2 | 1 | 20 | 3 | 20000 | 410 | 410 | 30 | 829 | 792 |",
        "| cartpole-swingup | hmp_nc2 | 2 | 20 | 3 | 20000 | 710 | 710 | 50 | 829 | 792 |",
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


def test_time_to_return_is_the_first_evaluation_at_the_threshold_and_the_clock_there():
    timesteps = np.array([10_000, 20_000, 30_000, 40_000])
    returns = np.array([100.0, 500.0, 400.0, 900.0])
    clock_steps, clock_s = np.array([0, 10_000, 20_000, 30_000, 40_000]), np.array([0.0, 60.0, 180.0, 240.0, 300.0])
    # 500 at 20k is the first at or above 450 (the later 900 does not count); the clock reads 180 s there.
    assert results_table.time_to_return(timesteps, returns, 450.0, clock_steps, clock_s) == (20_000, 180.0)
    assert results_table.time_to_return(timesteps, returns, 500.0, clock_steps, clock_s) == (20_000, 180.0)
    steps, seconds = results_table.time_to_return(timesteps, returns, 901.0, clock_steps, clock_s)
    assert steps is None and np.isnan(seconds)
    # A total alone (2400 s over 40k steps) is spread linearly: the first at or above 450 is at 20k, 1200 s.
    assert results_table.time_to_return(timesteps, returns, 450.0, np.array([0, 40_000]), np.array([0.0, 2400.0])) == (
        20_000,
        1200.0,
    )
    # No clock (an unfinished run without a monitor): the steps, but no time.
    steps, seconds = results_table.time_to_return(timesteps, returns, 450.0, np.array([]), np.array([]))
    assert steps == 20_000 and np.isnan(seconds)


def write_monitor(run: Path, t_start: float, episodes: list[tuple[int, float]]) -> None:
    rows = "".join(f"0.0,{length},{t}\n" for length, t in episodes)
    (run / "0.monitor.csv").write_text(f'#{{"t_start": {t_start}, "env_id": "{ENV_ID}"}}\nr,l,t\n{rows}')


def test_the_training_clock_leaves_out_the_time_a_resumed_run_lay_stopped(tmp_path):
    run = make_run(tmp_path, "hmp_mpo", [[1.0], [2.0]], training_s=None)
    # Stopped after its checkpoint at 10k steps (saved at t = 100 s), resumed 500 s later, at t = 600 s.
    write_monitor(run, 1000.0, [(10_000, 100.0), (10_000, 700.0)])
    (run / "resumes.json").write_text(
        json.dumps([{"checkpoint_steps": 10_000, "checkpoint_time": 1100.0, "resumed_at": 1600.0}])
    )
    record = read_run(run)

    steps, seconds, linear = results_table.training_clock(record)
    assert steps.tolist() == [0, 10_000, 20_000] and seconds.tolist() == [0.0, 100.0, 200.0] and not linear
    assert results_table.running_spans(record) == [(1000.0, 1100.0), (1600.0, 1700.0)]


def test_sessions_join_runs_whose_spans_overlap():
    spans = [[(100.0, 110.0)], [(0.0, 10.0)], [(5.0, 20.0)], [], [(50.0, 60.0), (90.0, 95.0)]]
    # Runs 1 and 2 overlap (session 0, the earliest); run 0 falls in no span of run 4 (stopped 60-90, ended at 95).
    assert results_table.sessions(spans) == [2, 0, 0, None, 1]
    # A run overlapping both joins their sessions.
    assert results_table.sessions([[(0.0, 10.0)], [(20.0, 30.0)], [(5.0, 25.0)]]) == [0, 0, 0]


def test_the_time_to_return_table_is_written_between_its_markers(tmp_path):
    logs, results = tmp_path / "logs", tmp_path / "results"
    hmp = make_run(logs, "hmp_nc2", [[100.0, 120.0], [400.0, 420.0]], training_s=1800.0)
    write_monitor(hmp, 1797323648.0, [(10_000, 600.0), (10_000, 1500.0)])  # 2026-12-15 08:34:08 UTC
    make_run(logs, "sac", [[50.0, 60.0], [10.0, 30.0]], training_s=1200.0)  # no monitor rows: 1200 s spread linearly
    make_run(logs, "hmp_mpo", [[10.0, 12.0], [14.0, 16.0]], training_s=60.0)
    document = tmp_path / "results.md"
    document.write_text(
        f"{results_table.BEGIN}\n{results_table.END}\n\n{results_table.TIME_BEGIN}\nstale rows\n"
        f"{results_table.TIME_END}\nAfter.\n"
    )

    assert results_table.main(["-f", str(logs), "--results", str(results), "--doc", str(document), "--no-plot"]) == 0

    text = document.read_text()
    assert "stale rows" not in text and text.endswith(f"{results_table.TIME_END}\nAfter.\n")
    # SAC's final is 20, so the threshold is 18; NC2's 110 at 10k reaches it, 600 s = 10 min into its training.
    threshold = "18 = 0.9 x 20 (SAC seed 3, final)"
    assert f"| cartpole-swingup | {threshold} | hmp_nc2 | 1 | 20 | 3 | 1: 2026-12-15 08:34 to 08:59 | 10000 | 10 |" in text
    # SAC's 55 at 10k reaches it too: half of its 20k steps, so about half of its 20 min.
    assert f"| cartpole-swingup | {threshold} | sac | 1 | - | 3 | unknown | 10000 | ≈10 |" in text
    assert f"| cartpole-swingup | {threshold} | hmp_mpo | 1 | 20 | 3 | unknown | not reached (best 15) |  |" in text
    assert "≈ marks 1 run without a monitor file" in text
