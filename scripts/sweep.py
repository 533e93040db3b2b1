"""
Sweep an algorithm x task x seed grid of rl-zoo runs on Ray: a local Ray instance by default, ``--address`` for a
cluster (e.g. ``--address auto`` on a node of a running cluster, or ``ray://head:10001``). Each trial is one
``python -m sb3_hmp.train`` run with one CPU; progress is printed as trials finish, and the final evaluation of every
run is gathered into ``<log folder>/sweep_results.csv`` and ``.md``, with the Ray node each trial ran on.

On a cluster, every node needs this repository at the same path (the trials run ``zoo_configs/`` and write ``-f``
relative to it) and a shared file system for the log folder, or pass ``--log-folder`` on shared storage.
``$SB3_HMP_VARIANTS``, if set where the sweep starts, is passed on to the trials on every node.

Usage: python scripts/sweep.py --algos hmp_nc2 sac --tasks Pendulum-v1 --seeds 0 1 [--steps 20000] [-f logs/sweep]
"""

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from sb3_hmp.zoo.experiments import TrainRun, launch_run, make_grid
from sb3_hmp.zoo.results import markdown_table, read_run, summary_table
from sb3_hmp.zoo.variants import VARIANTS_ENV_VAR


def parse_arguments(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", required=True, help="rl-zoo algorithms, e.g. hmp hmp_nc2 sac")
    parser.add_argument("--tasks", nargs="+", required=True, help="Gymnasium ids")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (default: the config's n_timesteps)")
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("-f", "--log-folder", type=Path, default=Path("logs/sweep"))
    parser.add_argument("--address", default=None, help="Ray cluster address (default: start Ray on this machine)")
    parser.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray instance (default: all)")
    parser.add_argument("extra", nargs=argparse.REMAINDER, help="after --: more sb3_hmp.train arguments")
    args = parser.parse_args(argv)
    if args.num_cpus is not None and args.num_cpus < 1:
        parser.error(f"--num-cpus must be a positive integer, got {args.num_cpus}.")
    if args.address is not None and args.num_cpus is not None:
        parser.error("--num-cpus only applies to a local Ray instance; the cluster decides with --address.")
    args.extra = [item for item in args.extra if item != "--"]
    return args


class StartGate:
    """A Ray actor that lets one run at a time of each algorithm and task pick its rl-zoo run folder."""

    def __init__(self) -> None:
        self.starting: set[tuple[str, str]] = set()

    def try_enter(self, key: tuple[str, str]) -> bool:
        if key in self.starting:
            return False
        self.starting.add(key)
        return True

    def leave(self, key: tuple[str, str]) -> None:
        self.starting.discard(key)


def run_trial(run: TrainRun, working_directory: str, gate: Any) -> dict:
    """
    One sweep trial (executed by a Ray worker): the rl-zoo run, then its record.

    :param run: The run.
    :param working_directory: Where the run starts (the repository root, at the same path on every node).
    :param gate: The ``StartGate`` actor.
    :return: The run's summary row, with its exit status, wall time and the Ray node it ran on (``node_ip``, and
        ``node_id``, which also tells apart nodes that share an IP address).
    """
    import ray

    start = time.time()
    node = {"node_ip": ray.util.get_node_ip_address(), "node_id": ray.get_runtime_context().get_node_id()}
    stem = f"{run.algo}_{run.env_id.replace('/', '-')}_{run.seed}"
    log_file = Path(working_directory) / run.log_folder / "stdout" / f"{stem}.log"
    key = (run.algo, run.env_id)
    while not ray.get(gate.try_enter.remote(key)):
        time.sleep(0.5)
    try:
        process, run_folder = launch_run(run, log_file, cwd=Path(working_directory))
    finally:
        ray.get(gate.leave.remote(key))
    status = process.wait()
    row = {"algo": run.algo, "env": run.env_id, "seed": run.seed, "status": status, "trial_time_s": time.time() - start}
    row.update(node)
    record = read_run(run_folder) if status == 0 and run_folder is not None else None
    if record is not None:
        row.update(summary_table([record]).drop(columns=["algo", "env", "seed"]).iloc[0].to_dict())
    return row


def main(argv: list[str] | None = None) -> int:
    args = parse_arguments(argv)
    try:
        runs = make_grid(
            args.algos,
            args.tasks,
            args.seeds,
            args.log_folder,
            args.steps,
            args.eval_freq,
            args.eval_episodes,
            tuple(args.extra),
        )
    except ValueError as error:
        sys.exit(f"sweep: error: {error}")
    import pandas as pd
    import ray

    if args.address is None:
        # "local": a new instance even where one is running (`ray start`, a test cluster) and ray.init() would join it.
        ray.init(address="local", num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    else:
        # The trials' processes descend from the nodes' raylets, not from this one, so they see the environment of
        # `ray start` on their node: pass on the variants file that the grid was checked against.
        variants = {VARIANTS_ENV_VAR: os.environ[VARIANTS_ENV_VAR]} if VARIANTS_ENV_VAR in os.environ else {}
        ray.init(address=args.address, log_to_driver=False, runtime_env={"env_vars": variants} if variants else None)
    print(f"Ray: {ray.cluster_resources().get('CPU', 0):.0f} CPUs; {len(runs)} trials")
    gate = ray.remote(num_cpus=0)(StartGate).remote()
    remote_trial = ray.remote(num_cpus=1)(run_trial)
    pending = [remote_trial.remote(run, os.getcwd(), gate) for run in runs]
    rows = []
    start = time.time()
    while pending:
        finished, pending = ray.wait(pending, num_returns=1)
        row = ray.get(finished[0])
        rows.append(row)
        outcome = f"final return {row['final_return']:.1f}" if "final_return" in row else f"FAILED (status {row['status']})"
        print(
            f"[{len(rows)}/{len(runs)}, {time.time() - start:.0f} s] {row['algo']} {row['env']} seed {row['seed']}: {outcome}"
        )
    ray.shutdown()
    table = pd.DataFrame(rows).sort_values(["env", "algo", "seed"])
    args.log_folder.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.log_folder / "sweep_results.csv", index=False)
    # The run folder and Ray's 56-digit node id are for the CSV; the printed table names the node by its IP address.
    shown = table.drop(columns=[column for column in ("path", "node_id") if column in table])
    (args.log_folder / "sweep_results.md").write_text(markdown_table(shown))
    print(shown.to_string(index=False))
    return 0 if (table["status"] == 0).all() else 1


if __name__ == "__main__":
    sys.exit(main())
