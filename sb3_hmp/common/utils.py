"""Small numerical helpers shared by the components and the duals."""

import math


def inverse_softplus(value: float) -> float:
    """
    x such that softplus(x) = log(1 + exp(x)) == value, written as value + log(1 - exp(-value)) so that it does not
    overflow for large values (e.g. Acme's initial multiplier 1000).

    :param value: A positive number.
    """
    if value <= 0:
        raise ValueError(f"inverse_softplus needs a positive value, got {value}.")
    return value + math.log(-math.expm1(-value))
