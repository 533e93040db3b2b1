"""scripts/bench_envs.py: one row per environment, with rates and an overhead that agree with each other."""

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("bench_envs", ROOT / "scripts" / "bench_envs.py")
assert spec is not None and spec.loader is not None
bench_envs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench_envs)


def test_ours_inside_stops_at_our_metaworld_wrapper_not_at_the_bare_sawyer_env():
    pytest.importorskip("metaworld")
    full = gym.make("sb3_hmp/metaworld-reach-v3")
    ours = bench_envs.ours_inside(full)
    assert type(ours).__module__ == "sb3_hmp.envs.metaworld"
    assert ours is not full and ours.unwrapped is full.unwrapped


@pytest.mark.timeout(300)
def test_anymal_row_reports_consistent_rates():
    result = subprocess.run(
        [sys.executable, "scripts/bench_envs.py", "--families", "anymal", "--rounds", "2", "--steps", "500"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    row = next(line for line in result.stdout.splitlines() if line.startswith("| anymal walk"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    raw_rate, ours_rate = (float(cell.replace(",", "")) for cell in cells[1:3])
    overhead_percent = float(re.match(r"-?[\d.]+", cells[3]).group())
    assert raw_rate > 0 and ours_rate > 0
    # With two rounds the median of per-round ratios is their mean; it must lie near the ratio of the median rates.
    assert overhead_percent == pytest.approx(100 * (raw_rate / ours_rate - 1), abs=15)
