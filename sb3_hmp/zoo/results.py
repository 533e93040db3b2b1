"""Reading finished rl-zoo runs (``evaluations.npz``, ``args.yml``, the final model) into records and one summary table."""

import inspect
import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import yaml


@dataclass
class RunRecord:
    """
    The evaluations of one rl-zoo run folder.

    :param algo: Algorithm name (the folder above the run).
    :param env_id: Gymnasium id (from ``args.yml``).
    :param seed: Seed (from ``args.yml``).
    :param path: The run folder.
    :param timesteps: Env steps of each evaluation.
    :param mean_returns: Mean evaluation return at each of them.
    :param wall_time_s: Training time (final model's time stamp minus that of ``args.yml``), or NaN while running.
    :param hyperparams: The hyperparameters the run used (rl-zoo's ``config.yml``: the file's entry and ``-params``).
    :param success_rates: The fraction of each evaluation's episodes that succeeded (``successes``, the key SB3's
        ``EvalCallback`` writes from ``info["is_success"]``), None for a task that reports no success.
    """

    algo: str
    env_id: str
    seed: int
    path: Path
    timesteps: np.ndarray
    mean_returns: np.ndarray
    wall_time_s: float
    hyperparams: dict = field(default_factory=dict)
    success_rates: np.ndarray | None = None

    def steps_to_success(self, rate: float) -> int | None:
        """:return: The env steps of the first evaluation whose success rate reached ``rate``, None if none did."""
        if self.success_rates is None:
            return None
        reached = np.flatnonzero(self.success_rates >= rate)
        return int(self.timesteps[reached[0]]) if reached.size else None

    @property
    def updates_per_env_step(self) -> float:
        """
        :return: Gradient steps per env step (``gradient_steps / train_freq``), the cadence that sets how much a run
            learns per env step; an argument the run's configuration leaves out takes the algorithm's default.
        """
        defaults = _constructor_defaults(self.algo)
        gradient_steps = self.hyperparams.get("gradient_steps", defaults.get("gradient_steps", 1))
        train_freq = self.hyperparams.get("train_freq", defaults.get("train_freq", 1))
        if isinstance(train_freq, (list, tuple)):  # (frequency, unit); an episode unit has no fixed step count
            train_freq = train_freq[0] if str(train_freq[1]) == "step" else float("nan")
        if int(gradient_steps) < 0:  # SB3's -1: as many gradient steps as env steps collected
            return 1.0
        return float(gradient_steps) / float(train_freq)

    @property
    def action_samples(self) -> int | None:
        """
        :return: HMP's action samples per state (``n_action_samples``, the other half of a gradient step's cost), or
            None for an algorithm without them; an argument the configuration leaves out takes the default.
        """
        value = self.hyperparams.get("n_action_samples", _constructor_defaults(self.algo).get("n_action_samples"))
        return None if value is None else int(value)

    @property
    def model_path(self) -> Path:
        """:return: The final model, ``<run>/<env name>.zip`` (the folder may carry a ``-uuid`` suffix)."""
        return self.path / f"{self.env_id.replace('/', '-')}.zip"


@cache
def _constructor_defaults(algo: str) -> dict:
    # Imported on first use: the registration imports rl-zoo3 and every algorithm, which reading evaluations needs not.
    import rl_zoo3

    from sb3_hmp.zoo.registration import register_zoo_algorithms
    from sb3_hmp.zoo.variants import variant_of

    register_zoo_algorithms()  # HMP's variants (hmp_<name>) all run the HMP class
    algorithm = rl_zoo3.ALGOS["hmp"] if variant_of(algo) is not None else rl_zoo3.ALGOS.get(algo)
    if algorithm is None:
        return {}
    parameters = inspect.signature(algorithm.__init__).parameters.values()
    return {parameter.name: parameter.default for parameter in parameters if parameter.default is not inspect.Parameter.empty}


def read_zoo_file(run_folder: Path, name: str) -> dict:
    """:return: The run's ``<env>/<name>`` (``args.yml`` or ``config.yml``) as a dict, empty if it has none."""
    files = sorted(run_folder.glob(f"*/{name}"))
    if not files:
        return {}
    with files[0].open() as file:
        # rl-zoo writes an OrderedDict (a Python tag), and reads it back the same way in enjoy.
        loaded = yaml.load(file, Loader=yaml.UnsafeLoader)
    return dict(loaded or {})


WALL_TIME_FILE = "wall_time.json"


def _wall_time(run_folder: Path, env_id: str) -> float:
    # A run copied without its model (docs/results/) keeps its training time in a small file.
    recorded = run_folder / WALL_TIME_FILE
    if recorded.is_file():
        value = json.loads(recorded.read_text())["wall_time_s"]
        return float("nan") if value is None else float(value)  # None: copied before it finished
    # rl-zoo writes args.yml before training and the final model after it.
    args_files = sorted(run_folder.glob("*/args.yml"))
    model = run_folder / f"{env_id.replace('/', '-')}.zip"
    if not args_files or not model.is_file():
        return float("nan")
    return model.stat().st_mtime - args_files[0].stat().st_mtime


def read_run(run_folder: Path) -> RunRecord | None:
    """:return: The record of one run folder, or None if it holds no evaluations yet."""
    evaluations = run_folder / "evaluations.npz"
    if not evaluations.is_file():
        return None
    with np.load(evaluations) as data:
        timesteps, results = data["timesteps"], data["results"]
        successes = data["successes"] if "successes" in data.files else None
    if len(timesteps) == 0:
        return None
    args = read_zoo_file(run_folder, "args.yml")
    env_id = str(args.get("env", run_folder.name.rsplit("_", 1)[0]))
    seed = int(args.get("seed", -1))
    mean_returns = results.mean(axis=1)
    wall_time_s = _wall_time(run_folder, env_id)
    hyperparams = read_zoo_file(run_folder, "config.yml")
    success_rates = None if successes is None or successes.size == 0 else successes.astype(float).mean(axis=1)
    return RunRecord(
        run_folder.parent.name, env_id, seed, run_folder, timesteps, mean_returns, wall_time_s, hyperparams, success_rates
    )


def find_runs(log_folders: list[Path]) -> list[RunRecord]:
    """
    Every run with evaluations under rl-zoo log folders (``<folder>/<algo>/<env>_<id>/``).

    :param log_folders: The ``-f`` folders.
    :return: Records sorted by algorithm, task and seed.
    """
    records = []
    for folder in log_folders:
        for evaluations in sorted(Path(folder).glob("*/*/evaluations.npz")):
            record = read_run(evaluations.parent)
            if record is not None:
                records.append(record)
    return sorted(records, key=lambda record: (record.algo, record.env_id, record.seed, str(record.path)))


def summary_table(records: list[RunRecord]) -> pd.DataFrame:
    """:return: One row per run: algorithm, task, seed, last evaluation (steps, mean return), best return, wall time."""
    rows = [
        {
            "algo": record.algo,
            "env": record.env_id,
            "seed": record.seed,
            "timesteps": int(record.timesteps[-1]),
            "final_return": float(record.mean_returns[-1]),
            "best_return": float(record.mean_returns.max()),
            "wall_time_s": record.wall_time_s,
            "path": str(record.path),
        }
        for record in records
    ]
    columns = ["algo", "env", "seed", "timesteps", "final_return", "best_return", "wall_time_s", "path"]
    return pd.DataFrame(rows, columns=columns)


def markdown_table(frame: pd.DataFrame, float_format: str = "{:.1f}") -> str:
    """:return: ``frame`` as a GitHub markdown table (pandas' own needs the optional ``tabulate``)."""

    def cell(value: object) -> str:
        return float_format.format(value) if isinstance(value, float) else str(value)

    lines = ["| " + " | ".join(str(column) for column in frame.columns) + " |"]
    lines.append("|" + "---|" * len(frame.columns))
    lines += ["| " + " | ".join(cell(value) for value in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines) + "\n"
