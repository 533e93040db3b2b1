"""scripts/soak.py: a short run writes the samples and a summary; the memory verdict detects growth."""

import json

import pytest

from tests.script_module import load_script

soak = load_script("soak")


def test_short_soak_run_reports_duals_memory_and_no_non_finite_values(tmp_path):
    status = soak.main(["--steps", "1500", "--buffer-size", "200", "--sample-every", "250", "--log-dir", str(tmp_path)])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert status == 0 and summary["error"] is None and summary["non_finite"] == {}
    assert summary["steps"] == 1500 and summary["gradient_steps"] > 0
    assert {"temperature", "penalty_temperature", "lambda[selector]", "lambda[0_gaussian/mean]"} <= set(summary["duals"])
    assert all(0 < dual["min"] <= dual["max"] for dual in summary["duals"].values())
    assert summary["memory"]["buffer_full_at"] == 400  # 200 rows of 2 squashed steps
    rows = (tmp_path / "soak.csv").read_text().splitlines()
    # A header, samples at the first rollout start past 0, 250, ..., 1250 (rollouts of 4 steps), and the end at 1500.
    assert rows[0].startswith("timesteps,elapsed_s,rss_mb") and len(rows) == 1 + 6 + 1
    assert rows[-1].startswith("1500,")


def test_memory_verdict_flags_growth_after_the_buffer_is_full():
    samples = [{"timesteps": step, "rss_mb": 300.0 + (step > 1000) * step / 100} for step in range(0, 5001, 500)]
    summary = soak.memory_summary(samples, buffer_full_at=1000, max_growth_mb=20.0)
    assert summary["flat"] is False and summary["rss_growth_after_full_mb"] == pytest.approx(50.0)
    flat = soak.memory_summary([{**sample, "rss_mb": 300.0} for sample in samples], 1000, 20.0)
    assert flat["flat"] is True and flat["rss_trend_after_full_mb_per_100k_steps"] == 0.0
    assert soak.memory_summary(samples, None, 20.0)["flat"] is None


def test_bad_steps_argument_is_rejected(capsys):
    with pytest.raises(SystemExit):
        soak.parse_args(["--steps", "0"])
    assert "--steps must be a positive integer, got 0" in capsys.readouterr().err
