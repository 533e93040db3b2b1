"""
Checks of an rl-zoo training command line for the HMP algorithms, and the rewrite that applies a variant.

Only the options that matter here are read; everything else is left for rl-zoo3's own parser, in order.
"""

import argparse
from pathlib import Path
from typing import Any

from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

from sb3_hmp.zoo.hyperparams_file import evaluate_cli_hyperparams, find_entry, load_hyperparams_file, validate_hmp_entry
from sb3_hmp.zoo.variants import apply_overrides, to_literal, variant_of, variants_file


def _known_options() -> argparse.ArgumentParser:
    # Same spellings as rl-zoo3's train parser; abbreviations would hide an option from this pre-parse.
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("-conf", "--conf-file", dest="conf_file", default=None)
    parser.add_argument("-params", "--hyperparams", dest="hyperparams", nargs="+", default=None)
    return parser


def prepare_train_arguments(argv: list[str], variants: dict[str, dict[str, Any]]) -> list[str]:
    """
    Refuse ``-optimize`` for an algorithm without an Optuna sampler. For ``--algo hmp`` or ``hmp_<variant>``: check
    the ``-conf`` entry of ``--env`` (merged with the variant and ``-params``) and raise a ``ValueError`` naming the
    field before anything is built; for a variant, pass its overrides to rl-zoo3 as ``-params``. Other algorithms go
    through unchanged.

    :param argv: Command-line arguments (without the program name).
    :param variants: Variant overrides by name.
    :return: The arguments to hand to ``rl_zoo3.train.train()``.
    """
    known, rest = _known_options().parse_known_args(argv)
    optimize = "-optimize" in argv or "--optimize-hyperparameters" in argv  # a flag, left in the arguments
    if optimize and known.algo not in HYPERPARAMS_SAMPLER:
        # rl-zoo3 would look the sampler up only after building the environments, and fail with a bare KeyError.
        raise ValueError(
            f"-optimize: --algo {known.algo} has no Optuna sampler (HOOF tunes its hyperparameters online; optimize "
            f"its base algorithm instead). Algorithms with one: {sorted(HYPERPARAMS_SAMPLER)}."
        )
    variant = variant_of(known.algo)
    if known.algo != "hmp" and variant is None:
        return argv
    if variant is not None and variant not in variants:
        raise ValueError(
            f"--algo {known.algo}: no variant {variant!r} in {variants_file()}. "
            f"Known variants: {sorted(variants)}; add it there or set $SB3_HMP_VARIANTS."
        )
    if known.conf_file is None:
        raise ValueError(f"--algo {known.algo} needs -conf, e.g. -conf zoo_configs/hmp.yml (rl-zoo3 has no HMP defaults).")
    if not known.conf_file.endswith((".yml", ".yaml")):
        # Python configs (.py or a module) are the user's own code: rl-zoo3 reports their errors itself.
        return argv
    entry = find_entry(load_hyperparams_file(known.conf_file), known.env, known.conf_file)
    where = f"{known.conf_file}[{known.env}]"
    cli_hyperparams = evaluate_cli_hyperparams(known.hyperparams or [])
    overrides: dict[str, Any] = {}
    if variant is not None:
        overrides = apply_overrides(entry, variants[variant], f"{variants_file()}[{variant}]")
        overrides = {key: value for key, value in overrides.items() if key in variants[variant]}
    merged = apply_overrides(apply_overrides(entry, overrides, where), cli_hyperparams, "-params")
    validate_hmp_entry(merged, where if variant is None else f"{where} with variant {variant!r}")
    if variant is None:
        return argv
    # rl-zoo3 keeps only the last -params, so the user's items and the variant's travel together.
    items = [f"{key}:{to_literal(merged[key])}" for key in {**overrides, **cli_hyperparams}]
    return [*rest, "--algo", known.algo, "--env", known.env, "-conf", str(Path(known.conf_file)), "-params", *items]
