"""scripts/deterministic_eval.py on the shared tiny runs: both modes of every HMP model, on seeded episodes."""

import csv

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_hmp import HMP
from tests.script_module import load_script
from tests.zoo_runs import TASK, run_folders, zoo_logs  # noqa: F401

deterministic_eval = load_script("deterministic_eval")


def test_every_hmp_model_is_scored_in_both_modes_on_the_same_seeded_episodes(zoo_logs, tmp_path):  # noqa: F811
    out = tmp_path / "rule.csv"
    assert (
        deterministic_eval.main([str(zoo_logs), "--rule", "test", "--episodes", "2", "--seed", "1000", "--out", str(out)]) == 0
    )
    rows = list(csv.DictReader(out.open()))
    # The two hmp_tiny runs in both modes; the SAC runs of the same folder are left out.
    assert sorted((row["algo"], row["seed"], row["mode"]) for row in rows) == [
        ("hmp_tiny", seed, mode) for seed in ("0", "1") for mode in ("deterministic", "stochastic")
    ]
    for row in rows:
        returns = np.array(row["returns"].split(), dtype=float)
        assert len(returns) == 2 and float(row["mean"]) == pytest.approx(returns.mean(), abs=0.06)
    # Episode 0 is the episode SB3's evaluate_policy plays from an env seeded with --seed.
    model = HMP.load(run_folders(zoo_logs, "hmp_tiny")[0] / f"{TASK}.zip", device="cpu")
    (expected,), _ = evaluate_policy(model, make_vec_env(TASK, seed=1000), 1, deterministic=True, return_episode_rewards=True)
    first = next(row for row in rows if row["seed"] == "0" and row["mode"] == "deterministic")
    assert float(first["returns"].split()[0]) == pytest.approx(expected, abs=0.06)
    # A second run scores the same episodes the same way, stochastic mode included.
    again = tmp_path / "again.csv"
    deterministic_eval.main([str(zoo_logs), "--rule", "test", "--episodes", "2", "--seed", "1000", "--out", str(again)])
    assert again.read_text() == out.read_text()


def test_a_folder_without_finished_hmp_runs_is_refused(tmp_path):
    with pytest.raises(SystemExit):
        deterministic_eval.main([str(tmp_path), "--rule", "x", "--out", str(tmp_path / "x.csv")])


def test_the_comparison_puts_each_rules_deterministic_mean_beside_the_stochastic_one(tmp_path, capsys):
    header = "algo,env_id,seed,steps,rule,mode,mean,std,returns\n"
    former, new = tmp_path / "former.csv", tmp_path / "new.csv"
    former.write_text(
        header
        + "hmp_mpo,sb3_hmp/dmc-cartpole-swingup-v0,0,30000,former,deterministic,150.0,2.0,148 152\n"
        + "hmp_mpo,sb3_hmp/dmc-cartpole-swingup-v0,0,30000,former,stochastic,300.0,5.0,295 305\n"
    )
    new.write_text(
        header
        + "hmp_mpo,sb3_hmp/dmc-cartpole-swingup-v0,0,30000,point-action,deterministic,400.0,1.0,399 401\n"
        + "hmp_mpo,sb3_hmp/dmc-cartpole-swingup-v0,0,30000,point-action,stochastic,300.0,5.0,295 305\n"
    )
    assert deterministic_eval.main(["--compare", str(former), str(new)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert (
        lines[0] == "| task | learner | seed | env steps | deterministic, former | deterministic, point-action | stochastic |"
    )
    assert lines[2] == "| cartpole-swingup | hmp_mpo | 0 | 30000 | 150.0 ± 2.0 | 400.0 ± 1.0 | 300.0 ± 5.0 |"
