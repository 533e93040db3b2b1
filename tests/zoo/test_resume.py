"""The pieces of ``sb3_hmp.zoo.resume`` that the end-to-end test in tests/test_resume.py does not isolate."""

from pathlib import Path

from sb3_hmp.zoo.resume import _truncate_monitor_files, checkpoint_folder_of


def test_monitor_files_are_cut_back_to_the_episodes_finished_by_the_checkpoint(tmp_path: Path):
    header = '#{"t_start": 1700000000.5, "env_id": "Pendulum-v1"}\n'
    (tmp_path / "0.monitor.csv").write_text(header + "r,l,t\n-1.5,200,3.0\n-2.5,200,6.0\n-3.5,200,9.0\n")
    (tmp_path / "1.monitor.csv").write_text(header + "r,l,t\n-4.0,150,2.0\n-5.0,300,8.0\n")
    (tmp_path / "2.monitor.csv").write_text(header)  # killed before its column line
    assert _truncate_monitor_files(tmp_path, steps_per_env=400) == 1700000000.5
    assert (tmp_path / "0.monitor.csv").read_text() == header + "r,l,t\n-1.5,200,3.0\n-2.5,200,6.0\n"
    # 150 + 300 > 400: the second episode ended after the checkpoint.
    assert (tmp_path / "1.monitor.csv").read_text() == header + "r,l,t\n-4.0,150,2.0\n"
    assert (tmp_path / "2.monitor.csv").read_text() == header


def test_the_checkpoint_folder_is_read_from_the_runs_callbacks():
    checkpoint = {"sb3_hmp.common.checkpoints.CrashSafeCheckpoint": {"save_freq": 10, "save_path": "logs/ckpt"}}
    assert checkpoint_folder_of({"callback": [{"rl_zoo3.callbacks.RawStatisticsCallback": {}}, checkpoint]}) == Path(
        "logs/ckpt"
    )
    assert checkpoint_folder_of({"callback": checkpoint}) == Path("logs/ckpt")
    assert checkpoint_folder_of({"callback": "rl_zoo3.callbacks.RawStatisticsCallback"}) is None
    assert checkpoint_folder_of({}) is None
