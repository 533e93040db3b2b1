"""Small numerical helpers shared by the components and the duals."""

import math

# The log of an empty sum of densities, in place of -inf. Finite so that no kernel forms inf - inf: logaddexp(-inf,
# -inf) and a logsumexp over -inf alone give -inf only because eager and inductor (torch 2.13) special-case them.
# Every log-density of this package is above -1e29, so logaddexp(LOG_OF_EMPTY_SUM, x) == x and
# exp(LOG_OF_EMPTY_SUM - x) == 0 exactly, in float32 and float64.
LOG_OF_EMPTY_SUM = -1e30


def inverse_softplus(value: float) -> float:
    """
    x such that softplus(x) = log(1 + exp(x)) == value, written as value + log(1 - exp(-value)) so that it does not
    overflow for large values (e.g. Acme's initial multiplier 1000).

    :param value: A positive number.
    """
    if value <= 0:
        raise ValueError(f"inverse_softplus needs a positive value, got {value}.")
    return value + math.log(-math.expm1(-value))
