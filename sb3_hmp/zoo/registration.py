"""Registration of HMP, its named variants and the HOOF baselines into rl-zoo3's algorithm and Optuna tables."""

from typing import Any

import rl_zoo3
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

from sb3_hmp.hmp import HMP
from sb3_hmp.zoo.hmp_sampler import convert_hmp_params, make_variant_converter, make_variant_sampler, sample_hmp_params
from sb3_hmp.zoo.variants import VARIANT_PREFIX, evaluate_kwargs


def _hoof_algorithms() -> dict[str, Any]:
    try:
        from sb3_hmp.hoof import HOOF_ALGOS
    except ImportError:  # sb3-contrib (the hoof extra) is not installed
        return {}
    return dict(HOOF_ALGOS)


def register_zoo_algorithms(variants: dict[str, dict[str, Any]] | None = None) -> list[str]:
    """
    Add ``hmp``, one ``hmp_<variant>`` per variant and the HOOF algorithms to ``rl_zoo3.ALGOS``, with Optuna samplers
    for the HMP ones. rl-zoo3 reads these tables when its ``train()``/``enjoy()`` are called, so call this first.

    :param variants: Variant overrides by name (see ``sb3_hmp.zoo.variants.load_variants``).
    :return: The names registered.
    """
    names = ["hmp"]
    rl_zoo3.ALGOS["hmp"] = HMP
    HYPERPARAMS_SAMPLER["hmp"] = sample_hmp_params
    HYPERPARAMS_CONVERTER["hmp"] = convert_hmp_params
    for variant, overrides in (variants or {}).items():
        name = f"{VARIANT_PREFIX}{variant}"
        policy_kwargs = evaluate_kwargs(overrides.get("policy_kwargs", {}), f"variant {variant}")
        rl_zoo3.ALGOS[name] = HMP
        # rl-zoo3 types its tables by their first entries; any sampler/converter of the same call shape belongs there.
        HYPERPARAMS_SAMPLER[name] = make_variant_sampler(policy_kwargs)  # type: ignore[assignment]
        HYPERPARAMS_CONVERTER[name] = make_variant_converter(policy_kwargs)  # type: ignore[assignment]
        names.append(name)
    for name, algorithm in _hoof_algorithms().items():
        rl_zoo3.ALGOS[name] = algorithm
        names.append(name)
    return names
