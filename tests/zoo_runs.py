"""
Tiny rl-zoo runs shared by the zoo, enjoy and plot tests: HMP (a tiny variant selected through $SB3_HMP_VARIANTS) and
SAC on Pendulum-v1, 2 seeds, 300 steps, launched through scripts/run_benchmark.py (which these tests thereby cover).
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TASK = "Pendulum-v1"
STEPS = 300
EVAL_FREQ = 150
TINY_VARIANT = """
tiny:
  learning_starts: 100
  batch_size: 8
  sequence_length: 4
  n_action_samples: 4
  target_update_interval: 10
  policy_kwargs:
    components:
      - {type: gaussian, init_std: 0.3, net_arch: [16]}
      - {type: categorical, n_bins: 2, net_arch: [16]}
    selector_net_arch: [16]
    critic_net_arch: [16]
"""
_SHARED: dict[str, Path] = {}


def zoo_environment(variants_file: Path) -> dict[str, str]:
    """:return: The environment of a test subprocess: one thread, headless MuJoCo, the test variants."""
    single_thread = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    return {**os.environ, **single_thread, "MUJOCO_GL": "egl", "SB3_HMP_VARIANTS": str(variants_file)}


def run_python(arguments: list[str], variants_file: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    """
    Run ``python <arguments>`` in the repository root (configs are relative to it) and capture its output.

    :param timeout: A guard against a hung run, not a speed test: under CI the suite shares its two cores with the HOOF
        smoke, and a run of a few seconds alone can take minutes there.
    """
    return subprocess.run(
        [sys.executable, *arguments],
        cwd=REPO,
        env=zoo_environment(variants_file),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def tiny_variants_file(folder: Path) -> Path:
    path = folder / "variants.yml"
    if not path.exists():
        path.write_text(TINY_VARIANT)
    return path


@pytest.fixture(scope="session")
def zoo_logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The log folder of the shared runs (created once per session, whichever test module asks first)."""
    if "logs" not in _SHARED:
        base = tmp_path_factory.mktemp("zoo")
        logs = base / "logs"
        result = run_python(
            [
                *("scripts/run_benchmark.py", "--algos", "hmp_tiny", "sac", "--tasks", TASK, "--seeds", "0", "1"),
                *(
                    "--steps",
                    str(STEPS),
                    "--eval-freq",
                    str(EVAL_FREQ),
                    "--eval-episodes",
                    "1",
                    "--jobs",
                    "2",
                    "-f",
                    str(logs),
                ),
            ],
            tiny_variants_file(base),
        )
        assert result.returncode == 0, result.stdout + result.stderr
        _SHARED["logs"] = logs
        _SHARED["variants"] = base / "variants.yml"
    return _SHARED["logs"]


@pytest.fixture(scope="session")
def variants_file(zoo_logs: Path) -> Path:
    """The variants file of the shared runs."""
    return _SHARED["variants"]


def run_folders(logs: Path, algo: str) -> list[Path]:
    """:return: The run folders of an algorithm on the test task, sorted by name."""
    return sorted((logs / algo).glob(f"{TASK}_*"))
