"""
One rl-zoo training run as a command, and grids of them: what the benchmark targets and the Ray sweep launch.

Each run is ``python -m sb3_hmp.train`` with the algorithm's file in ``zoo_configs/``, so its results land in rl-zoo's
layout, ``<log_folder>/<algo>/<env>_<id>/``. rl-zoo picks ``<id>`` as one more than the highest existing one, so two runs
of one algorithm and task that start together would share a folder: launchers start such runs one after the other,
each once the previous one has created its folder (``launch_run``), and let them train in parallel.
"""

import ast
import itertools
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_hmp.zoo.variants import variant_of

CONFIG_FOLDER = Path("zoo_configs")
CHECKPOINT_CALLBACK = "sb3_hmp.common.checkpoints.CrashSafeCheckpoint"


def config_file_for(algo: str, config_folder: Path = CONFIG_FOLDER) -> Path:
    """:return: ``zoo_configs/hmp.yml`` for ``hmp`` and its variants, else ``zoo_configs/<algo>.yml``."""
    base = "hmp" if algo == "hmp" or variant_of(algo) is not None else algo
    return config_folder / f"{base}.yml"


@dataclass(frozen=True)
class TrainRun:
    """
    One training run of rl-zoo.

    :param algo: Algorithm name, e.g. ``hmp``, ``hmp_nc2`` or ``sac``.
    :param env_id: Gymnasium id, e.g. ``sb3_hmp/dmc-cartpole-swingup-v0``.
    :param seed: Seed of the run.
    :param log_folder: rl-zoo's ``-f``.
    :param n_timesteps: Env steps (None: the config's ``n_timesteps``).
    :param eval_freq: Env steps between evaluations.
    :param eval_episodes: Episodes per evaluation.
    :param extra_args: More rl-zoo arguments, e.g. ``("-params", "learning_starts:100")``.
    :param checkpoint_freq: Env steps between crash-safe checkpoints (``python -m sb3_hmp.resume`` continues from the
        newest), saved under ``checkpoint_folder``; None saves none.
    """

    algo: str
    env_id: str
    seed: int
    log_folder: Path
    n_timesteps: int | None = None
    eval_freq: int = 10_000
    eval_episodes: int = 10
    extra_args: tuple[str, ...] = field(default_factory=tuple)
    checkpoint_freq: int | None = None

    @property
    def checkpoint_folder(self) -> Path:
        """:return: Where the run's checkpoints go, ``<log_folder>/checkpoints/<algo>_<env>_seed<seed>``."""
        return self.log_folder / "checkpoints" / f"{self.algo}_{self.env_id.replace('/', '-')}_seed{self.seed}"

    @property
    def name(self) -> str:
        """:return: A short label, e.g. ``hmp_nc2 sb3_hmp/dmc-cartpole-swingup-v0 seed 0``."""
        return f"{self.algo} {self.env_id} seed {self.seed}"

    def command(self, python: str = sys.executable) -> list[str]:
        """:return: The ``sb3_hmp.train`` command line of this run."""
        command = [python, "-m", "sb3_hmp.train", "--algo", self.algo, "--env", self.env_id]
        command += ["-conf", str(config_file_for(self.algo)), "--gym-packages", "sb3_hmp.envs", "-f", str(self.log_folder)]
        command += ["--seed", str(self.seed), "--eval-freq", str(self.eval_freq), "--eval-episodes", str(self.eval_episodes)]
        if self.n_timesteps is not None:
            command += ["-n", str(self.n_timesteps)]
        extra_args = list(self.extra_args)
        if self.checkpoint_freq is not None:
            checkpoint = {CHECKPOINT_CALLBACK: {"save_freq": self.checkpoint_freq, "save_path": str(self.checkpoint_folder)}}
            _add_callback(extra_args, checkpoint)
        return [*command, *extra_args]


def _add_callback(arguments: list[str], callback: dict[str, dict[str, Any]]) -> None:
    """
    Add a callback to the ``callback`` item of the arguments' ``-params`` (rl-zoo keeps only the last ``-params`` and
    the last ``callback`` item, so the user's callbacks and this one must travel in one list), in place.
    """
    flags = [index for index, argument in enumerate(arguments) if argument in ("-params", "--hyperparams")]
    if not flags:
        arguments += ["-params", f"callback:{[callback]!r}"]
        return
    end = flags[-1] + 1
    while end < len(arguments) and not arguments[end].startswith("-"):
        end += 1
    for index in range(flags[-1] + 1, end):
        if arguments[index].startswith("callback:"):
            given = ast.literal_eval(arguments[index][len("callback:") :])
            arguments[index] = f"callback:{[*(given if isinstance(given, list) else [given]), callback]!r}"
            return
    arguments.insert(end, f"callback:{[callback]!r}")


def make_grid(
    algos: list[str],
    env_ids: list[str],
    seeds: list[int],
    log_folder: Path,
    n_timesteps: int | None = None,
    eval_freq: int = 10_000,
    eval_episodes: int = 10,
    extra_args: tuple[str, ...] = (),
    checkpoint_freq: int | None = None,
    require_free_checkpoints: bool = True,
) -> list[TrainRun]:
    """
    All algorithm x task x seed runs, after checking that every config file exists (arguments as in ``TrainRun``).
    With ``require_free_checkpoints`` False, runs may find earlier checkpoints of theirs (a grid being continued,
    which checks its runs to start with ``check_checkpoint_folders_are_free``).

    :return: The runs, task-major so that one task's comparison finishes first.
    """
    if not algos or not env_ids or not seeds:
        raise ValueError("a grid needs at least one algorithm, one task and one seed (check ALGOS/TASKS/SEEDS).")
    for algo in algos:
        if not config_file_for(algo).is_file():
            raise ValueError(f"algorithm {algo!r}: no config file {config_file_for(algo)}. Add one or drop the algorithm.")
    if eval_freq < 1 or eval_episodes < 1 or (n_timesteps is not None and n_timesteps < 1):
        raise ValueError("steps, eval frequency and eval episodes must be positive integers.")
    if checkpoint_freq is not None and checkpoint_freq < 1:
        raise ValueError(f"the checkpoint frequency must be a positive integer (env steps), got {checkpoint_freq}.")
    if checkpoint_freq is not None:
        try:
            _add_callback(list(extra_args), {})
        except (ValueError, SyntaxError) as error:
            raise ValueError(
                f"-params callback: with a checkpoint frequency, give your callbacks as a Python literal list, e.g. "
                f"callback:\"[{{'my_module.MyCallback': {{'x': 1}}}}]\" ({error})."
            ) from None
    runs = [
        TrainRun(algo, env_id, seed, log_folder, n_timesteps, eval_freq, eval_episodes, tuple(extra_args), checkpoint_freq)
        for env_id, algo, seed in itertools.product(env_ids, algos, seeds)
    ]
    if checkpoint_freq is not None:
        folders = [run.checkpoint_folder for run in runs]
        repeated = sorted({str(folder) for folder in folders if folders.count(folder) > 1})
        if repeated:
            raise ValueError(f"--seeds, --algos or --tasks repeat a run, so its runs would share checkpoints in {repeated}.")
        if require_free_checkpoints:
            check_checkpoint_folders_are_free(runs)
    return runs


def check_checkpoint_folders_are_free(runs: list[TrainRun]) -> None:
    """
    Refuse runs to start whose checkpoint folder holds an earlier run's checkpoints: a resume would then continue the
    wrong run. (rl-zoo names a run's folder only once it starts, so the checkpoint folder is named by algorithm, task
    and seed.)
    """
    for folder in (run.checkpoint_folder for run in runs):
        if folder.is_dir() and any(folder.iterdir()):
            raise ValueError(
                f"{folder} already holds an earlier run's checkpoints. If that run stopped, continue it with --resume; "
                f"otherwise start this one in another log folder (-f), or delete {folder}."
            )


def run_environment() -> dict[str, str]:
    """
    :return: The environment of a run's process: unbuffered, so that rl-zoo's folder line reaches the log at once, and
        one thread (small networks on a CPU).
    """
    return {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def launch_run(
    run: TrainRun, log_file: Path, cwd: Path | None = None, poll_s: float = 0.2
) -> tuple[subprocess.Popen, Path | None]:
    """
    Start a run and wait until rl-zoo has created its run folder (it then prints ``Log path: <folder>``).

    :param run: The run.
    :param log_file: Where its output goes.
    :param cwd: Its working directory (the repository root, where ``zoo_configs/`` is).
    :param poll_s: Seconds between looks at the output.
    :return: The running process, and its run folder (None if it exited first, e.g. on a config error).
    """
    log_file.parent.mkdir(parents=True, exist_ok=True)
    with log_file.open("w") as output:
        process = subprocess.Popen(run.command(), cwd=cwd, env=run_environment(), stdout=output, stderr=subprocess.STDOUT)
    while True:
        found = re.search(r"^Log path: (.+)$", log_file.read_text(), flags=re.MULTILINE)
        if found:
            return process, (cwd or Path.cwd()) / found.group(1).strip()
        if process.poll() is not None:
            return process, None
        time.sleep(poll_s)
