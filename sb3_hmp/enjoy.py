"""
rl-zoo3's ``enjoy`` with HMP, its named variants and the HOOF baselines registered.

Usage is rl-zoo3's, e.g.::

    python -m sb3_hmp.enjoy --algo hmp --env sb3_hmp/dmc-cartpole-swingup-v0 --gym-packages sb3_hmp.envs -f logs \
        --exp-id 0 -n 1000 --no-render
"""

import sys

import rl_zoo3.enjoy

from sb3_hmp.zoo.registration import register_zoo_algorithms
from sb3_hmp.zoo.variants import load_variants


def main(argv: list[str] | None = None) -> None:
    """
    Run rl-zoo3's ``enjoy`` with the HMP algorithms registered.

    :param argv: Arguments without the program name (default: ``sys.argv[1:]``).
    """
    try:
        register_zoo_algorithms(load_variants())
    except ValueError as error:
        sys.exit(f"sb3_hmp.enjoy: error: {error}")
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    rl_zoo3.enjoy.enjoy()


if __name__ == "__main__":
    main()
