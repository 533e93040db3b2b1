"""scripts/bench_envs.py: one row per environment, with rates and an overhead that agree with each other."""

import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from tests.script_module import load_script

ROOT = Path(__file__).resolve().parents[2]
bench_envs = load_script("bench_envs")


def test_ours_inside_stops_at_our_metaworld_wrapper_not_at_the_bare_sawyer_env():
    pytest.importorskip("metaworld")
    full = gym.make("sb3_hmp/metaworld-reach-v3")
    ours = bench_envs.ours_inside(full)
    assert type(ours).__module__ == "sb3_hmp.envs.metaworld"
    assert ours is not full and ours.unwrapped is full.unwrapped


def test_table_row_pairs_each_round_and_takes_medians():
    # Rounds of 1000 steps per runner; round 3 ran on a machine twice as slow for everyone, which paired ratios cancel.
    seconds = np.array([[0.10, 0.11, 0.12], [0.10, 0.12, 0.13], [0.20, 0.22, 0.24], [0.10, 0.14, 0.11]])
    row = bench_envs.table_row("demo", seconds, 1000)
    # Median times 0.10, 0.13, 0.125 s; per-round overheads 10 %, 20 %, 10 %, 40 % (median 15 %, quartiles 10 %, 25 %);
    # with gym.make 20 %, 30 %, 20 %, 10 % (median 20 %), although its median time is below ours.
    assert row == "| demo | 10,000 | 7,692 | 15.0% [10.0%, 25.0%] | 8,000 | 20.0% |"


def test_continuing_runner_resumes_its_episode_and_resets_on_ends_and_every_episode_length():
    taken, resets = [], []
    run = bench_envs.continuing_runner(lambda index: taken.append(index) or index == 7, lambda: resets.append(len(taken)))
    run(5)
    run(5)  # resumes at action 5; the episode ends after action 7
    assert taken == list(range(10)) and resets == [0, 8]
    run(bench_envs.EPISODE)  # after action EPISODE - 1 the actions start over with a reset, and 7 ends again
    episode = bench_envs.EPISODE
    assert taken == list(range(episode)) + list(range(10))
    assert resets == [0, 8, episode, episode + 8]


def test_anymal_row_reports_positive_rates():
    result = subprocess.run(
        [sys.executable, "scripts/bench_envs.py", "--families", "anymal", "--rounds", "4", "--steps", "20"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    rows = [line for line in result.stdout.splitlines() if line.startswith("| anymal walk (")]
    assert rows[-1].startswith("| anymal walk (numpy)")
    row = rows[0]
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    raw_rate, ours_rate, full_rate = (float(cells[index].replace(",", "")) for index in (1, 2, 4))
    assert min(raw_rate, ours_rate, full_rate) > 0
    assert re.fullmatch(r"-?[\d.]+% \[-?[\d.]+%, -?[\d.]+%\]", cells[3])
