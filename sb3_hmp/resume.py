"""
Resume an interrupted rl-zoo training run from its newest crash-safe checkpoint, in its own run folder.

Usage, from the directory the run was started in::

    python -m sb3_hmp.resume logs/hmp_nc2/sb3_hmp-dmc-finger-spin-v0_1 [--checkpoints DIR]

The run must have saved checkpoints with ``sb3_hmp.common.checkpoints.CrashSafeCheckpoint`` (see ``docs/zoo.md``).
"""

import argparse
import importlib
import sys
from pathlib import Path

import torch as th

from sb3_hmp.zoo.registration import register_zoo_algorithms
from sb3_hmp.zoo.resume import resume_run, saved_arguments
from sb3_hmp.zoo.variants import load_variants


def main(argv: list[str] | None = None) -> None:
    """
    Register the HMP algorithms and the run's gym packages, then continue the run to its ``n_timesteps``.

    :param argv: Arguments without the program name (default: ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_folder", type=Path, help="the run's folder, <log_folder>/<algo>/<env>_<id>")
    parser.add_argument("--checkpoints", type=Path, default=None, help="checkpoint folder (default: the run's own)")
    arguments = parser.parse_args(argv)
    try:
        register_zoo_algorithms(load_variants())
        args = saved_arguments(arguments.run_folder)
        for package in args.gym_packages:
            importlib.import_module(package)
        if args.num_threads > 0:
            th.set_num_threads(args.num_threads)
        resume_run(arguments.run_folder, arguments.checkpoints)
    except (FileNotFoundError, ValueError) as error:
        sys.exit(f"sb3_hmp.resume: error: {error}")


if __name__ == "__main__":
    main()
