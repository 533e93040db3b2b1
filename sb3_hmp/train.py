"""
rl-zoo3's ``train`` with HMP, its named variants and the HOOF baselines registered.

Usage is rl-zoo3's, e.g.::

    python -m sb3_hmp.train --algo hmp --env sb3_hmp/dmc-cartpole-swingup-v0 -conf zoo_configs/hmp.yml \
        --gym-packages sb3_hmp.envs -f logs --eval-freq 10000 --seed 0

``--algo hmp_<variant>`` applies a variant of ``zoo_configs/hmp_variants.yml`` (see ``docs/zoo.md``).
"""

import sys

import rl_zoo3.train

from sb3_hmp.zoo.command_line import prepare_train_arguments
from sb3_hmp.zoo.experiment_manager import FixedEvaluationExperimentManager
from sb3_hmp.zoo.registration import register_zoo_algorithms
from sb3_hmp.zoo.variants import load_variants


def main(argv: list[str] | None = None) -> None:
    """
    Check the command line, then run rl-zoo3's training (or ``-optimize``) with the HMP algorithms registered.

    :param argv: Arguments without the program name (default: ``sys.argv[1:]``).
    """
    arguments = sys.argv[1:] if argv is None else list(argv)
    try:
        variants = load_variants()
        register_zoo_algorithms(variants)
        arguments = prepare_train_arguments(arguments, variants)
    except ValueError as error:
        # A one-line message: the problem is in the user's command or config, not in the code.
        sys.exit(f"sb3_hmp.train: error: {error}")
    sys.argv = [sys.argv[0], *arguments]
    # rl_zoo3.train builds its manager by this module-level name and has no other hook for the eval env.
    rl_zoo3.train.ExperimentManager = FixedEvaluationExperimentManager  # type: ignore[misc]
    rl_zoo3.train.train()


if __name__ == "__main__":
    main()
