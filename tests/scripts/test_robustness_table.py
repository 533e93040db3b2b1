"""scripts/robustness_table.py: final, best and AUC per run, selector activations from the logs, the mixture checks."""

import json
from pathlib import Path

import matplotlib.image as plt_image
import numpy as np
import pytest
import yaml

from tests.script_module import load_script

robustness_table = load_script("robustness_table")

FINGER = "sb3_hmp/dmc-finger-spin-v0"
ANYMAL = "sb3_hmp/anymal-walk-v0"


def make_run(
    logs: Path,
    algo: str,
    env_id: str,
    returns: list[float],
    seed: int = 0,
    finished: bool = True,
    config: dict | None = None,
    run_id: int = 1,
) -> Path:
    """A run folder as rl-zoo leaves it, with one evaluation per 50k steps (each the mean of two episodes)."""
    name = env_id.replace("/", "-")
    run = logs / algo / f"{name}_{run_id}"
    (run / name).mkdir(parents=True)
    timesteps = 50_000 * np.arange(1, len(returns) + 1)
    results = np.array([[value - 1.0, value + 1.0] for value in returns])
    np.savez(run / "evaluations.npz", timesteps=timesteps, results=results, ep_lengths=np.full_like(results, 1000))
    (run / name / "args.yml").write_text(yaml.dump({"env": env_id, "seed": seed}))
    (run / name / "config.yml").write_text(yaml.dump(config or {"gradient_steps": 1}))
    (run / "0.monitor.csv").write_text(f'#{{"t_start": 0.0, "env_id": "{env_id}"}}\nr,l,t\n')
    if finished:
        (run / f"{name}.zip").write_bytes(b"model")
    return run


def sb3_table(steps: int, activations: dict[str, float], estep_shares: dict[str, float] | None = None) -> str:
    rows = [f"|    total_timesteps | {steps} |"] + [f"|    selector_activation/{k} | {v} |" for k, v in activations.items()]
    rows += [f"|    estep_share/{k} | {v} |" for k, v in (estep_shares or {}).items()]
    return "\n".join(["-" * 20, "| time/ |  |", rows[0], "| train/ |  |", *rows[1:], "-" * 20])


def test_tables_give_final_best_auc_and_the_activations_logged_by_each_step(tmp_path):
    logs = tmp_path / "logs"
    make_run(logs, "hmp_nc2", FINGER, [100.0, 500.0])
    (logs / "stdout").mkdir()
    log = "\n".join(
        [
            sb3_table(9_000, {"0_gaussian": 0.9, "1_categorical": 0.1}),
            sb3_table(10_000, {"0_gaussian": 0.8, "1_categorical": 0.2}),
            sb3_table(49_000, {"0_gaussian": 0.3, "1_categorical": 0.7}),
            sb3_table(100_000, {"0_gaussian": 0.6, "1_categorical": 0.4}),
        ]
    )
    name = FINGER.replace("/", "-")
    # The output of an earlier start of the same learner, task and seed, in another run folder, is not this run's.
    (logs / "stdout" / f"000_hmp_nc2_{name}_0.log").write_text(f"Log path: {logs}/hmp_nc2/{name}_1\n{log}")
    stale = sb3_table(10_000, {"0_gaussian": 0.5, "1_categorical": 0.5})
    (logs / "stdout" / f"003_hmp_nc2_{name}_0.log").write_text(f"Log path: {logs}/hmp_nc2/{name}_2\n{stale}")
    document = tmp_path / "results.md"
    document.write_text(f"# R\n\n{robustness_table.BEGIN}\nold\n{robustness_table.END}\n")
    results = tmp_path / "results"

    assert robustness_table.main(["-f", str(logs), "--results", str(results), "--doc", str(document)]) == 0

    text = document.read_text()
    assert "old" not in text
    # final 500, best 500, AUC the mean of 100 and 500; at 50k the last table at or before it (49k, said so).
    assert (
        "| hmp_nc2 | 0 | 100000 | 500.0 | 500.0 | 300.0 | gaussian 0.80 / categorical 0.20 | "
        "gaussian 0.30 / categorical 0.70 (at 49000) | gaussian 0.60 / categorical 0.40 |" in text
    )
    saved = json.loads((results / "hmp_nc2" / f"{FINGER.replace('/', '-')}_1" / robustness_table.SELECTOR_FILE).read_text())
    assert saved["50000"] == {"logged_at": 49000, "activation": {"0_gaussian": 0.3, "1_categorical": 0.7}}
    assert not list(results.rglob("*.zip"))


def test_a_mixture_is_checked_against_its_best_member_and_the_midpoint_of_a_failing_one(tmp_path):
    results = tmp_path / "results"
    make_run(results, "hmp_nc2", FINGER, [300.0, 560.0])
    make_run(results, "hmp_n0.3", FINGER, [300.0, 600.0])
    make_run(results, "hmp_c2", FINGER, [50.0, 200.0])  # below 0.5 x 600: fails
    make_run(results, "hmp_std_mix", FINGER, [100.0, 350.0])
    make_run(results, "hmp_mpo", FINGER, [100.0, 400.0], finished=False)
    document = tmp_path / "results.md"
    document.write_text(f"{robustness_table.BEGIN}\n{robustness_table.END}\n")
    for run in results.glob("*/*"):  # copied runs keep their training time in a small file, None while running
        wall_time = None if run.parent.name == "hmp_mpo" else 60.0
        (run / "wall_time.json").write_text(json.dumps({"wall_time_s": wall_time}))

    assert robustness_table.main(["--results", str(results), "--doc", str(document), "--steps", "100000"]) == 0

    text = document.read_text()
    # 560 / 600 = 0.93 >= 0.9; the midpoint of 200 and 600 is 400, and 560 lies above it.
    assert (
        "- hmp_nc2, seed 0: final 560.0; best member hmp_n0.3 600.0 (ratio 0.93; target >= 0.9: met); worst member "
        "hmp_c2 200.0 (ratio 2.80); hmp_c2 fails (final 200 < 0.5 x best 600): midpoint 400.0, mixture above: met." in text
    )
    # The sigma mixture waits for its members, but its finished member hmp_n0.3 (= hmp_std0.3) already decides the 0.9
    # target: 350 < 0.9 x 600. The unfinished run is listed as such.
    assert (
        "- hmp_std_mix, seed 0: members not finished yet (hmp_mpo, hmp_std3.0); target >= 0.9 already missed: finished "
        "member hmp_n0.3 ends at 600.0, so the mixture (350.0) needs at least 540.0, a gap of 190.0 or more." in text
    )
    assert "| hmp_mpo (= hmp_std1.0) | 0 | 100000 | 400.0 |" not in text
    assert "| hmp_mpo (= hmp_std1.0) | 0 | 100000 (unfinished) | 400.0 | 400.0 | 250.0 |" in text


def test_a_finished_member_can_decide_the_09_target_before_the_others_finish(tmp_path):
    results = tmp_path / "results"
    make_run(results, "hmp_nc2", FINGER, [300.0, 400.0])
    make_run(results, "hmp_n0.3", FINGER, [300.0, 500.0])  # 400 < 0.9 x 500 = 450: missed, whatever hmp_c2 ends at
    make_run(results, "hmp_c2", FINGER, [300.0, 900.0], finished=False)
    make_run(results, "hmp_std_mix", FINGER, [300.0, 460.0])
    make_run(results, "hmp_std3.0", FINGER, [300.0, 500.0])  # its members' best so far 500: 460 >= 450, still open
    make_run(results, "hmp_nc2", FINGER, [-9.0, -6.0], seed=1, run_id=2)
    make_run(results, "hmp_n0.3", FINGER, [-9.0, -5.0], seed=1, run_id=2)  # no positive bound: open
    document = tmp_path / "results.md"
    document.write_text(f"{robustness_table.BEGIN}\n{robustness_table.END}\n")

    assert robustness_table.main(["--results", str(results), "--doc", str(document), "--steps", "100000"]) == 0

    text = document.read_text()
    assert (
        "- hmp_nc2, seed 0: members not finished yet (hmp_c2); target >= 0.9 already missed: finished member hmp_n0.3 "
        "ends at 500.0, so the mixture (400.0) needs at least 450.0, a gap of 50.0 or more." in text
    )
    assert "- hmp_std_mix, seed 0: members not finished yet (hmp_mpo)." in text
    assert "- hmp_nc2, seed 1: members not finished yet (hmp_c2)." in text


def test_on_anymal_falling_or_walking_slowly_fails_a_member():
    def row(final: float, lengths: list[int], speeds: list[float]) -> dict:
        record = robustness_table.RunRecord("hmp_c2", ANYMAL, 0, Path("."), np.array([100_000]), np.array([final]), 1.0)
        return {"record": record, "final": final, "final_policy": {"lengths": lengths, "forward_speeds": speeds}}

    assert robustness_table.fails(row(90.0, [1000, 1000], [0.6, 0.7]), best_final=100.0) == []
    assert robustness_table.fails(row(90.0, [1000, 400], [0.6, 0.7]), best_final=100.0) == [
        "falls (shortest episode 400 steps)"
    ]
    assert robustness_table.fails(row(90.0, [1000, 1000], [0.2, 0.3]), best_final=100.0) == ["walks at 0.25 m/s < 0.3"]


def test_on_anymal_each_finished_hmp_run_is_checked_for_walking_and_against_sac_of_its_seed(tmp_path):
    results = tmp_path / "results"
    episodes = {
        ("hmp_nc2", 0): ([1000, 1000, 1000], [0.6, 0.7, 0.8]),  # walks: 0.70 m/s
        ("hmp_n0.3", 0): ([1000, 1000, 1000], [0.4, 0.5, 0.5]),  # full episodes, but 0.47 m/s is not > 0.5
        ("hmp_nc2", 1): ([1000, 999, 1000], [0.9, 0.9, 0.9]),  # falls one step early
        ("sac", 0): ([1000, 1000, 1000], [1.0, 1.0, 1.0]),
    }
    finals = {("hmp_nc2", 0): 40.0, ("hmp_n0.3", 0): 20.0, ("hmp_nc2", 1): 50.0, ("sac", 0): 30.0}
    for (algo, seed), (lengths, speeds) in episodes.items():
        run = make_run(results, algo, ANYMAL, [0.0, finals[algo, seed]], seed=seed, run_id=seed + 1)
        (run / "wall_time.json").write_text(json.dumps({"wall_time_s": 60.0}))
        final_policy = {"episodes": 3, "seed": 123, "returns": [0.0] * 3, "lengths": lengths, "forward_speeds": speeds}
        (run / robustness_table.FINAL_POLICY_FILE).write_text(json.dumps(final_policy))
    document = tmp_path / "results.md"
    document.write_text(f"{robustness_table.BEGIN}\n{robustness_table.END}\n")

    assert robustness_table.main(["--results", str(results), "--doc", str(document), "--steps", "100000"]) == 0

    lines = [line for line in document.read_text().splitlines() if ": walks " in line]
    assert lines == [
        "- hmp_n0.3, seed 0: walks missed (shortest of 3 deterministic episodes 1000 steps, 0.47 m/s; the bar is 1000 "
        "steps and > 0.5 m/s); final 20.0 against SAC's 30.0 of that seed (>=: missed).",
        "- hmp_nc2, seed 0: walks met (shortest of 3 deterministic episodes 1000 steps, 0.70 m/s; the bar is 1000 steps "
        "and > 0.5 m/s); final 40.0 against SAC's 30.0 of that seed (>=: met).",
        "- hmp_nc2, seed 1: walks missed (shortest of 3 deterministic episodes 999 steps, 0.90 m/s; the bar is 1000 steps "
        "and > 0.5 m/s); no finished SAC run of that seed to compare with.",
    ]


def test_components_of_one_type_keep_their_index_in_the_activation_cell():
    logged = {"10000": {"logged_at": 10000, "activation": {"0_gaussian": 0.04, "1_gaussian": 0.84, "2_gaussian": 0.12}}}
    assert robustness_table.activation_cell(logged, 10_000) == "0_gaussian 0.04 / 1_gaussian 0.84 / 2_gaussian 0.12"
    mixed = {"10000": {"logged_at": 9000, "activation": {"0_gaussian": 0.3, "1_categorical": 0.7}}}
    assert robustness_table.activation_cell(mixed, 10_000) == "gaussian 0.30 / categorical 0.70 (at 9000)"


def test_a_folder_that_is_not_a_grid_is_refused_before_anything_is_written(tmp_path):
    document = tmp_path / "results.md"
    document.write_text(f"{robustness_table.BEGIN}\n{robustness_table.END}\n")
    with pytest.raises(SystemExit):
        robustness_table.main(["-f", str(tmp_path / "nowhere"), "--results", str(tmp_path / "r"), "--doc", str(document)])
    assert not (tmp_path / "r").exists()


def test_the_e_step_shares_logged_with_an_activation_are_shown_beside_it(tmp_path):
    log = tmp_path / "out.log"
    log.write_text(
        "\n".join(
            [
                sb3_table(10_000, {"0_gaussian": 0.8, "1_categorical": 0.2}, {"0_gaussian": 0.75, "1_categorical": 0.25}),
                sb3_table(50_000, {"0_gaussian": 0.6, "1_categorical": 0.4}),  # a run from before the shares were logged
            ]
        )
    )
    activations = robustness_table.selector_activations([log], last_step=50_000)
    assert activations["10000"]["estep_share"] == {"0_gaussian": 0.75, "1_categorical": 0.25}
    assert "estep_share" not in activations["50000"]
    assert (
        robustness_table.activation_cell(activations, 10_000) == "gaussian 0.80 (E-step 0.75) / categorical 0.20 (E-step 0.25)"
    )
    assert robustness_table.activation_cell(activations, 50_000) == "gaussian 0.60 / categorical 0.40"


def test_activations_stop_at_the_runs_last_evaluation(tmp_path):
    log = tmp_path / "000_run.log"
    log.write_text("\n".join([sb3_table(8_000, {"0_gaussian": 0.9}), sb3_table(52_000, {"0_gaussian": 0.4})]))
    activations = robustness_table.selector_activations([log], last_step=50_000)
    # 10k: the table at 8k; 50k: the 8k table too (52k is after it); 100k: not reached.
    assert activations == {
        "10000": {"logged_at": 8000, "activation": {"0_gaussian": 0.9}},
        "50000": {"logged_at": 8000, "activation": {"0_gaussian": 0.9}},
    }


def test_earlier_runs_that_are_cells_of_the_grid_join_its_tables_with_their_logged_activations(tmp_path):
    results, earlier = tmp_path / "results", tmp_path / "earlier"
    make_run(results, "hmp_n0.3", FINGER, [300.0, 600.0])
    # zoo_configs/hmp.yml gives finger-spin two gradient steps per env step of 20 action samples.
    grid_cadence = {"gradient_steps": 2, "train_freq": 1, "n_action_samples": 20}
    nc2 = make_run(earlier, "hmp_nc2", FINGER, [200.0, 560.0], config=grid_cadence)
    (nc2 / robustness_table.TRAINING_LOG_FILE).write_text(
        "time/total_timesteps,rollout/ep_rew_mean,train/selector_activation/0_gaussian,train/selector_activation/1_categorical\n"
        "4000,1.0,,\n"  # a dump without the training keys
        "9000,2.0,0.75,0.25\n"
        "48000,3.0,0.4,0.6\n"
        "99000,4.0,0.2,0.8\n"
    )
    # Not cells: another cadence, a learner outside the grid, a task the grid has not run, other evaluation steps.
    make_run(earlier, "hmp_nc2", FINGER, [100.0, 900.0], seed=1, config={"gradient_steps": 1}, run_id=2)
    make_run(earlier, "hmp_nkcd", FINGER, [100.0, 900.0], config=grid_cadence)
    make_run(earlier, "hmp_c2", "sb3_hmp/dmc-cartpole-swingup-v0", [100.0, 900.0], config=grid_cadence)
    make_run(earlier, "hmp_c2", FINGER, [100.0, 900.0, 950.0], config=grid_cadence)  # 50k, 100k, 150k
    document = tmp_path / "results.md"
    document.write_text(f"{robustness_table.BEGIN}\n{robustness_table.END}\n")
    arguments = ["--results", str(results), "--earlier", str(earlier), "--doc", str(document), "--eval-freq", "50000"]

    assert robustness_table.main([*arguments, "--eval-episodes", "2"]) == 0

    text = document.read_text()
    name = FINGER.replace("/", "-")
    assert (
        "| hmp_nc2 | 0 | 100000 | 560.0 | 560.0 | 380.0 | gaussian 0.75 / categorical 0.25 (at 9000) | "
        "gaussian 0.40 / categorical 0.60 (at 48000) | gaussian 0.20 / categorical 0.80 (at 99000) | "
        f"earlier/hmp_nc2/{name}_1 |"
    ) in text
    assert f"| results/hmp_n0.3/{name}_1 |" in text
    assert "- hmp_nc2, seed 0: members not finished yet (hmp_c2)." in text
    assert text.count("| hmp_") == 2 and "900.0" not in text
    # Evaluated with another number of episodes than the grid's, it is not a cell either.
    assert robustness_table.main([*arguments, "--eval-episodes", "10"]) == 0
    assert "hmp_nc2" not in document.read_text()


def test_the_curves_average_a_learners_finished_seeds_and_draw_each_unfinished_run_alone(tmp_path):
    results, earlier = tmp_path / "results", tmp_path / "earlier"
    make_run(results, "hmp_c2", FINGER, [100.0, 500.0], seed=0)
    make_run(results, "hmp_c2", FINGER, [200.0, 600.0], seed=1, run_id=2)
    make_run(results, "hmp_nc2", FINGER, [300.0], seed=0, finished=False)
    make_run(results, "hmp_n0.3", ANYMAL, [-5.0, 20.0])
    grid_cadence = {"gradient_steps": 2, "train_freq": 1, "n_action_samples": 20}
    make_run(earlier, "hmp_nc2", FINGER, [250.0, 550.0], config=grid_cadence)
    document = tmp_path / "results.md"
    document.write_text(f"{robustness_table.BEGIN}\n{robustness_table.END}\n")
    plot = tmp_path / "plots" / "learning_curves.png"
    arguments = ["--results", str(results), "--earlier", str(earlier), "--doc", str(document), "--eval-freq", "50000"]

    assert robustness_table.main([*arguments, "--eval-episodes", "2", "--plot", str(plot)]) == 0

    rows = robustness_table.run_rows(
        robustness_table.find_runs([earlier]) + robustness_table.find_runs([results]), 100_000, tmp_path
    )
    groups = robustness_table.curve_groups(rows)
    assert sorted(groups) == [ANYMAL, FINGER]
    assert {label: sorted(run.seed for run in runs) for label, runs in groups[FINGER].items()} == {
        "hmp_c2": [0, 1],
        "hmp_nc2": [0],  # the earlier finished run, not averaged with the unfinished one
        "hmp_nc2 seed 0, unfinished at 50k": [0],
    }
    assert [run.path.parent.parent.name for run in groups[FINGER]["hmp_nc2"]] == ["earlier"]
    assert list(groups[ANYMAL]) == ["hmp_n0.3 (= hmp_std0.3)"]
    image = plt_image.imread(plot)
    assert image.shape[0] > 100 and image.std() > 0.01  # drawn, not blank


def test_a_plot_path_that_is_not_a_png_is_refused_before_anything_is_written(tmp_path, capsys):
    results = tmp_path / "results"
    make_run(results, "hmp_c2", FINGER, [100.0, 500.0])  # a valid grid, so that only --plot can be refused
    document = tmp_path / "results.md"
    before = f"{robustness_table.BEGIN}\nold\n{robustness_table.END}\n"
    document.write_text(before)
    with pytest.raises(SystemExit):
        robustness_table.main(["--results", str(results), "--doc", str(document), "--plot", str(tmp_path / "curves.pdf")])
    assert "--plot" in capsys.readouterr().err
    assert document.read_text() == before and not (tmp_path / "curves.pdf").exists()
