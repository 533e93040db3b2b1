"""
Run an algorithm x task x seed grid of rl-zoo trainings on this machine (the Makefile's benchmark targets), then write
the summary table of every run in the log folder.

Usage: python scripts/run_benchmark.py --algos hmp_nc2 hmp_n0.3 --tasks sb3_hmp/dmc-cartpole-swingup-v0 --seeds 0 1 2 \
    [--steps 100000] [--jobs 1] [-f logs/fig3] [--checkpoint-freq 10000]
       python scripts/run_benchmark.py --resume [--jobs 1] -f logs/fig3

With --checkpoint-freq every run saves crash-safe checkpoints under <log folder>/checkpoints/; --resume then continues
every run of the log folder that has a checkpoint but no final model (python -m sb3_hmp.resume), in its own folder.
--continue (with --checkpoint-freq) makes the grid command itself re-runnable, so that a grid can grow over several
sittings: runs of the grid that finished in the log folder are skipped, interrupted ones are resumed from their newest
checkpoint, and the others start.
"""

import argparse
import subprocess
import sys
import threading
import time
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from sb3_hmp.zoo.experiments import TrainRun, check_checkpoint_folders_are_free, launch_run, make_grid, run_environment
from sb3_hmp.zoo.results import find_runs, markdown_table, read_zoo_file, summary_table
from sb3_hmp.zoo.resume import checkpoint_folder_of, resume_command, saved_arguments, unfinished_runs


def parse_arguments(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", help="rl-zoo algorithms, e.g. hmp_nkcd sac ddpg")
    parser.add_argument("--tasks", nargs="+", help="Gymnasium ids")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (default: the config's n_timesteps)")
    parser.add_argument("--jobs", type=int, default=1, help="runs at the same time (one CPU core each)")
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("-f", "--log-folder", type=Path, default=Path("logs"))
    parser.add_argument("--checkpoint-freq", type=int, default=None, help="env steps between crash-safe checkpoints")
    parser.add_argument("--resume", action="store_true", help="continue the log folder's interrupted runs instead")
    parser.add_argument(
        "--continue",
        dest="continue_grid",
        action="store_true",
        help="skip the grid's finished runs in -f, resume its interrupted ones, start the rest (needs --checkpoint-freq)",
    )
    parser.add_argument("extra", nargs=argparse.REMAINDER, help="after --: more sb3_hmp.train arguments")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be a positive integer, got {args.jobs}.")
    if args.resume and (args.algos or args.tasks or args.checkpoint_freq is not None):
        parser.error("--resume continues the runs in -f with their own settings: drop --algos, --tasks, --checkpoint-freq.")
    if args.continue_grid and (args.resume or args.checkpoint_freq is None):
        parser.error("--continue needs --checkpoint-freq (it finds the grid's runs by their checkpoints) and no --resume.")
    if not args.resume and not (args.algos and args.tasks):
        parser.error("--algos and --tasks are required (or --resume to continue the runs in -f).")
    args.extra = [item for item in args.extra if item != "--"]
    return args


def run_one(run: TrainRun, log_file: Path, start_lock: threading.Lock) -> tuple[TrainRun, int, float]:
    """
    :param start_lock: Held while the run picks its folder: runs of one algorithm and task must not pick together.
    :return: The run, its exit status and its wall time; its output goes to ``log_file``.
    """
    start = time.time()
    with start_lock:
        process, _ = launch_run(run, log_file)
    return run, process.wait(), time.time() - start


def resume_one(run_folder: Path, log_file: Path) -> tuple[str, int, float]:
    """:return: The run folder, the exit status and the wall time of its resume; its output goes to ``log_file``."""
    start = time.time()
    log_file.parent.mkdir(parents=True, exist_ok=True)
    with log_file.open("w") as output:
        status = subprocess.run(resume_command(run_folder), env=run_environment(), stdout=output, stderr=subprocess.STDOUT)
    return str(run_folder), status.returncode, time.time() - start


def split_grid(runs: list[TrainRun], log_folder: Path) -> tuple[list[TrainRun], list[tuple[TrainRun, Path]], list[TrainRun]]:
    """
    :return: The grid's runs that finished in ``log_folder`` (a final model in a run folder that wrote to the run's
        checkpoint folder), those interrupted with a checkpoint to resume (with their run folder), and those to start.
    """
    finished = set()
    for args_file in sorted(log_folder.glob("*/*/*/args.yml")):
        run_folder = args_file.parent.parent
        checkpoints = checkpoint_folder_of(read_zoo_file(run_folder, "config.yml"))
        env_name = str(saved_arguments(run_folder).env).replace("/", "-")
        if checkpoints is not None and (run_folder / f"{env_name}.zip").is_file():
            finished.add(checkpoints.resolve())
    interrupted = {}
    for run_folder in unfinished_runs(log_folder):
        checkpoints = checkpoint_folder_of(read_zoo_file(run_folder, "config.yml"))
        if checkpoints is not None:
            interrupted[checkpoints.resolve()] = run_folder
    done, to_resume, to_start = [], [], []
    for run in runs:
        key = run.checkpoint_folder.resolve()
        if key in finished:
            done.append(run)
        elif key in interrupted:
            to_resume.append((run, interrupted[key]))
        else:
            to_start.append(run)
    return done, to_resume, to_start


def resume_run(run: TrainRun, run_folder: Path, log_file: Path) -> tuple[TrainRun, int, float]:
    """:return: The run, the exit status and the wall time of its resume in ``run_folder``."""
    _, status, seconds = resume_one(run_folder, log_file)
    return run, status, seconds


def resume_all(args: argparse.Namespace) -> list[str]:
    """:return: The run folders whose resume failed."""
    folders = unfinished_runs(args.log_folder)
    print(f"{len(folders)} interrupted runs with checkpoints under {args.log_folder}/, {args.jobs} at a time")
    failures = []
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = []
        for folder in folders:
            label = f"{folder.parent.name}_{folder.name}"
            futures.append(
                pool.submit(resume_one, folder, args.log_folder / "stdout" / f"resume_{label}_{int(time.time())}.log")
            )
        for done, future in enumerate(as_completed(futures), start=1):
            folder_name, status, seconds = future.result()
            print(f"[{done}/{len(folders)}] {folder_name}: {'ok' if status == 0 else f'FAILED ({status})'} in {seconds:.0f} s")
            if status != 0:
                failures.append(folder_name)
    return failures


def main(argv: list[str] | None = None) -> int:
    args = parse_arguments(argv)
    if args.resume:
        failures = resume_all(args)
        write_summary(args.log_folder, failures)
        return 1 if failures else 0
    try:
        eval_freq = args.eval_freq if args.steps is None else min(args.eval_freq, max(args.steps // 2, 1))
        runs = make_grid(
            args.algos,
            args.tasks,
            args.seeds,
            args.log_folder,
            args.steps,
            eval_freq,
            args.eval_episodes,
            tuple(args.extra),
            args.checkpoint_freq,
            require_free_checkpoints=not args.continue_grid,
        )
        finished: list[TrainRun] = []
        to_resume: list[tuple[TrainRun, Path]] = []
        if args.continue_grid:
            finished, to_resume, runs = split_grid(runs, args.log_folder)
            check_checkpoint_folders_are_free(runs)
    except ValueError as error:
        sys.exit(f"run_benchmark: error: {error}")
    if args.continue_grid:
        print(f"{len(finished)} runs of the grid finished, {len(to_resume)} to resume from their checkpoints")
    print(f"{len(runs)} runs to start, {args.jobs} at a time, logs under {args.log_folder}/")
    failures = []
    start_locks: defaultdict[tuple[str, str], threading.Lock] = defaultdict(threading.Lock)
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = []
        # Interrupted runs first: they are the grid's oldest.
        for run, run_folder in to_resume:
            log_file = args.log_folder / "stdout" / f"resume_{run.algo}_{run_folder.name}_{int(time.time())}.log"
            futures.append(pool.submit(resume_run, run, run_folder, log_file))
        for index, run in enumerate(runs):
            log_file = args.log_folder / "stdout" / f"{index:03d}_{run.algo}_{run.env_id.replace('/', '-')}_{run.seed}.log"
            if log_file.exists():  # a name an earlier grid used: keep its output
                log_file = log_file.with_name(f"{log_file.stem}_{int(time.time())}.log")
            futures.append(pool.submit(run_one, run, log_file, start_locks[(run.algo, run.env_id)]))
        total = len(futures)
        for done, future in enumerate(as_completed(futures), start=1):
            run, status, seconds = future.result()
            print(f"[{done}/{total}] {run.name}: {'ok' if status == 0 else f'FAILED ({status})'} in {seconds:.0f} s")
            if status != 0:
                failures.append(run.name)
    write_summary(args.log_folder, failures)
    return 1 if failures else 0


def write_summary(log_folder: Path, failures: list[str]) -> None:
    """Write and print the summary table of every run in the log folder."""
    table = summary_table(find_runs([log_folder]))
    table.to_csv(log_folder / "results.csv", index=False)
    (log_folder / "results.md").write_text(markdown_table(table.drop(columns="path")))
    print(table.drop(columns="path").to_string(index=False))
    if failures:
        print(f"{len(failures)} runs failed (see {log_folder}/stdout/): {failures}")


if __name__ == "__main__":
    sys.exit(main())
