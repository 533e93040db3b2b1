"""scripts/training_log.py reads back what SB3's own stdout logger prints."""

import io

import pytest
from stable_baselines3.common.logger import HumanOutputFormat, Logger

from tests.script_module import load_script

training_log = load_script("training_log")


def sb3_output(dumps: list[dict[str, object]]) -> str:
    stream = io.StringIO()
    output = HumanOutputFormat(stream, max_length=60)
    logger = Logger(folder=None, output_formats=[output])
    for values in dumps:
        for key, value in values.items():
            logger.record(key, value)
        logger.dump()
    return "Using cpu device\n" + stream.getvalue() + "Eval num_timesteps=10000, episode_reward=1.0\n"


def test_every_table_becomes_one_row_with_full_key_names(tmp_path):
    text = sb3_output(
        [
            {
                "time/total_timesteps": 4000,
                "train/selector_activation/0_gaussian": 0.25,
                "rollout/selected_1_categorical": 0.7,
            },
            {"time/total_timesteps": 8000, "train/selector_activation/0_gaussian": 0.5, "train/kl_over_epsilon/selector": 1.5},
            {"eval/mean_reward": 3.0},  # no timestep: not a training table
        ]
    )
    tables = training_log.parse_tables(text)
    assert tables == [
        {"time/total_timesteps": 4000.0, "train/selector_activation/0_gaussian": 0.25, "rollout/selected_1_categorical": 0.7},
        {"time/total_timesteps": 8000.0, "train/selector_activation/0_gaussian": 0.5, "train/kl_over_epsilon/selector": 1.5},
    ]
    log = tmp_path / "run.log"
    log.write_text(text)
    output = tmp_path / "log.csv"
    assert training_log.main([str(log), "-o", str(output), "--keys", "train/selector_activation/0_gaussian"]) == 0
    assert output.read_text().splitlines() == [
        "time/total_timesteps,train/selector_activation/0_gaussian",
        "4000.0,0.25",
        "8000.0,0.5",
    ]


def test_a_log_without_tables_is_refused(tmp_path):
    log = tmp_path / "quiet.log"
    log.write_text("Using cpu device\n")
    with pytest.raises(SystemExit):
        training_log.main([str(log), "-o", str(tmp_path / "out.csv")])
    assert not (tmp_path / "out.csv").exists()


def test_the_summary_takes_the_first_table_at_or_after_each_multiple():
    tables = [
        {"time/total_timesteps": 4000.0, "train/spread/0_gaussian/std": 1.0, "train/critic_loss": 5.0},
        {"time/total_timesteps": 10000.0, "train/spread/0_gaussian/std": 0.8},
        {"time/total_timesteps": 12000.0, "train/spread/1_kumaraswamy/a": 2.0},
        {"time/total_timesteps": 14000.0, "train/spread/0_gaussian/std": 0.7},
        {"time/total_timesteps": 21000.0, "train/spread/0_gaussian/std": 0.5},
    ]
    assert training_log.summary(tables, ["train/spread"], 10_000).splitlines() == [
        "| env steps | spread/0_gaussian/std | spread/1_kumaraswamy/a |",
        "|---:|---:|---:|",
        "| 10000 | 0.8 |  |",
        "| 21000 | 0.5 | 2 |",  # a's latest value, printed at 12000
    ]


def test_a_resumed_runs_outputs_join_at_the_checkpoint(tmp_path):
    def steps(at: int, loss: float) -> dict[str, object]:
        return {"time/total_timesteps": at, "train/critic_loss": loss}

    # The first process printed up to 12000 and died; the resume went on from its checkpoint at 8000.
    first = tmp_path / "first.log"
    first.write_text(sb3_output([steps(4000, 1.0), steps(8000, 2.0), steps(12000, 3.0)]))
    resumed = tmp_path / "resume.log"
    header = "Resuming logs/hmp/Pendulum-v1_1 at 8000 steps from logs/ckpt/checkpoint_000000008000, 2 evaluations so far\n"
    resumed.write_text(header + sb3_output([steps(12000, 30.0), steps(16000, 40.0)]))
    output = tmp_path / "out.csv"
    assert training_log.main([str(first), str(resumed), "-o", str(output)]) == 0
    rows = output.read_text().splitlines()
    assert rows[1:] == ["4000.0,1.0", "8000.0,2.0", "12000.0,30.0", "16000.0,40.0"]
    # Outputs in the wrong order: the second is not a resume's.
    with pytest.raises(SystemExit):
        training_log.main([str(resumed), str(first), "-o", str(tmp_path / "wrong.csv")])
    assert not (tmp_path / "wrong.csv").exists()
