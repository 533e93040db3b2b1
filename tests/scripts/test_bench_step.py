"""scripts/bench_step.py: a row per learner, positive times, and ratios that are the printed times divided."""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch as th

from tests.inductor import needs_cpp_compiler
from tests.script_module import load_script

ROOT = Path(__file__).resolve().parents[2]
bench_step = load_script("bench_step")

TASK = "sb3_hmp/dmc-cartpole-swingup-v0"


def table(stdout: str, header: str) -> list[list[str]]:
    """:return: The cells of the rows of the markdown table whose header line starts with ``header``."""
    lines = stdout.splitlines()
    start = next(index for index, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows


def rounding_slack(quotient: float, numerator: float, denominator: float, digits: int) -> float:
    """:return: How far ``quotient`` printed at ``digits`` can be from the ratio of its two printed (2-digit) parts."""
    return 0.5 * 10**-digits + quotient * (0.005 / numerator + 0.005 / denominator) + 1e-9


def run_bench_step(*arguments: str) -> subprocess.CompletedProcess:
    """:return: ``scripts/bench_step.py`` run with ``arguments`` on one thread, after checking that it succeeded."""
    result = subprocess.run(
        [sys.executable, "scripts/bench_step.py", *arguments],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert result.returncode == 0, result.stderr[-4000:]
    return result


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict]:
    out = tmp_path_factory.mktemp("bench_step")
    result = run_bench_step(
        *("--tasks", TASK, "--warmup-steps", "200", "--learning-starts", "100", "--rounds", "2"),
        *("--steps-per-round", "10", "--gradient-steps-per-round", "2", "--tiny", "--hmp-variants", "gradient_steps:1"),
        *("--out", str(out)),
    )
    assert (out / "bench_step.md").read_text().strip() in result.stdout
    return result.stdout, json.loads((out / "bench_step.json").read_text())


def test_table_has_a_row_per_learner_and_ratios_are_the_printed_times_divided(tiny_run):
    stdout, _ = tiny_run
    assert stdout.startswith("Device cpu; CPU ") and "torch " in stdout and "1 thread(s)" in stdout and "; code " in stdout
    rows = table(stdout, "| task | action dim | learner |")
    assert [row[:3] for row in rows] == [
        [TASK, "1", "HMP NKCD"],
        [TASK, "1", "HMP MPO"],
        [TASK, "1", "HMP NKCD (gradient_steps 1)"],
        [TASK, "1", "HMP MPO (gradient_steps 1)"],
        [TASK, "1", "SB3 SAC"],
    ]
    sac_ms = float(rows[-1][3])
    assert rows[-1][4] == "1.00" and rows[-1][6:] == ["-", "-", "-"]
    assert all(row[8] == "-" for row in rows)  # no learner of this run compiles
    for row in rows:
        ms, ratio, gradient_ms = float(row[3]), float(row[4]), float(row[5])
        assert min(ms, ratio, gradient_ms) > 0
        assert abs(ratio - ms / sac_ms) <= rounding_slack(ratio, ms, sac_ms, 2)
    for row in rows[:-1]:
        gradient_ms, floor_ms, x_floor = float(row[5]), float(row[6]), float(row[7])
        assert floor_ms > 0
        assert abs(x_floor - gradient_ms / floor_ms) <= rounding_slack(x_floor, gradient_ms, floor_ms, 1)
    (ratios,) = table(stdout, "| task | NKCD/MPO per env step |")
    assert ratios[0] == TASK and all(float(value) > 0 for value in ratios[1:])
    nkcd_ms, mpo_ms = float(rows[0][3]), float(rows[1][3])
    assert abs(float(ratios[1]) - nkcd_ms / mpo_ms) <= rounding_slack(float(ratios[1]), nkcd_ms, mpo_ms, 2)


def test_json_holds_every_round_and_the_settings_each_learner_ran_with(tiny_run):
    _, content = tiny_run
    records = {record["learner"]: record for record in content["results"]}
    assert list(records) == ["hmp_nkcd", "hmp_mpo", "hmp_nkcd+gradient_steps:1", "hmp_mpo+gradient_steps:1", "sac"]
    sac_median = records["sac"]["env_step_ms_median"]
    for learner, record in records.items():
        assert len(record["env_step_ms"]) == len(record["gradient_step_ms"]) == 2
        assert min(record["env_step_ms"] + record["gradient_step_ms"]) > 0
        assert record["ratio_to_sac"] == pytest.approx(record["env_step_ms_median"] / sac_median)
        assert record["ratio_to_sac_paired"] > 0
        # The same learning_starts for everyone, and the warm-up past it has already trained.
        assert record["settings"]["learning_starts"] == 100
        assert record["gradient_steps_in_warmup"] > 0
        if learner != "sac":
            assert len(record["floor_ms"]) == 2 and record["floor_gflop"] > 0
            assert record["x_floor"] == pytest.approx(record["gradient_step_ms_median"] / record["floor_ms_median"])
    # HMP at the zoo entry's cadence (two gradient steps per env step) with each preset; SAC at its own entry.
    assert records["hmp_nkcd"]["settings"]["gradient_steps"] == records["hmp_mpo"]["settings"]["gradient_steps"] == 2
    assert records["hmp_nkcd"]["settings"]["policy_kwargs"]["components"] == "NKCD"
    assert records["hmp_mpo"]["settings"]["policy_kwargs"]["components"] == "MPO"
    assert records["sac"]["settings"]["gradient_steps"] == 1 and records["sac"]["notes"] == []
    # A variant is its preset at the same entry with the named argument replaced.
    for preset in ("hmp_nkcd", "hmp_mpo"):
        variant = records[f"{preset}+gradient_steps:1"]["settings"]
        assert variant["gradient_steps"] == 1 and variant["policy_kwargs"] == records[preset]["settings"]["policy_kwargs"]


def test_zoo_settings_reads_the_entries_and_falls_back_to_sac_defaults_with_a_note():
    hmp = bench_step.zoo_settings("hmp", TASK)
    assert hmp.kwargs["gradient_steps"] == 2 and hmp.kwargs["policy_kwargs"]["components"] == "NKCD"
    assert "n_timesteps" not in hmp.kwargs and hmp.policy == "MlpPolicy" and hmp.n_envs == 1
    missing = bench_step.zoo_settings("sac", "MountainCarContinuous-v0")
    assert missing.kwargs == {} and missing.policy == "MlpPolicy"
    assert missing.notes == ["zoo_configs/sac.yml has no entry for MountainCarContinuous-v0: SAC runs at SB3's defaults."]


def test_floor_matmuls_follow_the_batches_of_the_gradient_step():
    model, _ = bench_step.build_learner("hmp_mpo", "Pendulum-v1", learning_starts=100, device="cpu", tiny=True)
    rows = model.batch_size * model.sequence_length
    matmuls = bench_step.floor_matmuls(model)
    actor = [(layer.in_features, layer.out_features) for layer in bench_step.linear_layers(model.actor)]
    # Pendulum: 3-D states and a 1-D action into the tiny 32-32 critic.
    critic = [(4, 32), (32, 32), (32, 1)]
    assert [(m.inputs, m.outputs) for m in matmuls] == actor + critic + critic + actor
    assert [m.rows for m in matmuls] == (
        [2 * rows] * len(actor) + [rows * (1 + model.n_action_samples)] * 3 + [rows] * (3 + len(actor))
    )
    assert [m.backward for m in matmuls] == [False] * (len(actor) + 3) + [True] * (3 + len(actor))
    flops = bench_step.floor_flops([bench_step.Matmul(10, 3, 4, True), bench_step.Matmul(5, 2, 2, False)])
    assert flops == 2 * 10 * 3 * 4 * 3 + 2 * 5 * 2 * 2


def test_profile_lists_the_top_ops_by_self_cpu_time_with_their_shares():
    arguments = argparse.Namespace(
        tasks=["Pendulum-v1"],
        profile_task=None,
        profile_learner="hmp_nkcd",
        profile_steps=2,
        profile_top=15,
        warmup_steps=150,
        learning_starts=100,
        device="cpu",
        seed=0,
        tiny=True,
    )
    rows, wall_ms, aten_calls = bench_step.profile_gradient_steps(arguments, th.device("cpu"))
    assert wall_ms > 0 and len(rows) == 15
    assert aten_calls >= sum(row["calls"] for row in rows if row["op"].startswith("aten::")) / 2
    times = [row["self_cpu_ms"] for row in rows]
    assert times == sorted(times, reverse=True) and times[-1] >= 0
    assert all(row["calls"] > 0 for row in rows) and 0 < sum(row["share"] for row in rows) <= 1 + 1e-9
    assert bench_step.profile_table(rows).count("\n") == 16


def test_a_variant_is_the_preset_with_its_arguments_replaced():
    model, _ = bench_step.build_learner(
        "hmp_nkcd+gradient_steps:1,n_action_samples:10", "Pendulum-v1", learning_starts=100, device="cpu", tiny=True
    )
    assert model.gradient_steps == 1 and model.n_action_samples == 10 and model.learning_starts == 100
    assert model.policy_kwargs["components"] == "NKCD" and model.batch_size == bench_step.TINY_HMP["batch_size"]
    assert bench_step.learner_label("hmp_mpo+gradient_steps:1,target_update_interval:50") == (
        "HMP MPO (gradient_steps 1, target_update_interval 50)"
    )
    assert bench_step.learner_label("sac") == "SB3 SAC"


def test_a_policy_variant_reaches_the_policy_and_keeps_the_zoo_policy_kwargs():
    # Not tiny: the tiny networks would replace the zoo's critic_net_arch, which the variant must keep.
    model, _ = bench_step.build_learner(
        "hmp_nkcd+policy.optimizer_kwargs:{fused: false}", "Pendulum-v1", learning_starts=100, device="cpu"
    )
    zoo_policy_kwargs = bench_step.zoo_settings("hmp", "Pendulum-v1").kwargs["policy_kwargs"]
    assert "critic_net_arch" in zoo_policy_kwargs
    assert model.policy_kwargs["critic_net_arch"] == zoo_policy_kwargs["critic_net_arch"]
    assert model.policy_kwargs["components"] == "NKCD"
    assert [group["fused"] for group in model.critic.optimizer.param_groups] == [False]
    assert bench_step.learner_label("hmp_mpo+policy.optimizer_kwargs:{fused: false}") == (
        "HMP MPO (optimizer_kwargs {'fused': False})"
    )


@pytest.mark.parametrize(
    ("variant", "message"),
    [
        ("gradient_steps=1", "is not key:value"),
        ("gradient_step:1", "HMP takes no argument 'gradient_step'"),
        ("policy.optimiser_kwargs:{}", "policy.<name> for one of"),
    ],
)
def test_a_malformed_variant_is_refused_before_any_learner_is_built(variant, message):
    result = subprocess.run(
        [sys.executable, "scripts/bench_step.py", "--tasks", "Pendulum-v1", "--hmp-variants", variant],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 2 and message in result.stderr and "building" not in result.stdout


@needs_cpp_compiler
def test_compile_time_is_measured_cold_and_then_from_inductors_cache(tmp_path):
    run_bench_step(
        *("--compile-time", "--tiny", "--learners", "hmp_mpo", "--tasks", "Pendulum-v1", "--learning-starts", "100"),
        *("--out", str(tmp_path)),
    )
    (record,) = json.loads((tmp_path / "compile_time.json").read_text())["results"]
    # The second process finds the compiled kernels on disk: it still traces the step, but builds nothing.
    assert record["learner"] == "hmp_mpo+compile:true" and 0 < record["warm_seconds"] < record["cold_seconds"] / 2
