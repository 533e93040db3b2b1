"""The Adam implementation HMP's optimizers use by default: torch's fused kernel."""

from typing import Any

import torch as th

# Adam and its subclasses (AdamW) take ``fused``; SB3's default optimizer is Adam.
_FUSABLE = (th.optim.Adam, th.optim.AdamW)


def fused_adam_kwargs(optimizer_class: type[th.optim.Optimizer], optimizer_kwargs: dict[str, Any] | None) -> dict[str, Any]:
    """
    The optimizer's keyword arguments, with ``fused=True`` added for Adam and AdamW unless the caller chose an
    implementation (``fused`` or ``foreach``) or asked for ``differentiable``, which the fused kernel does not support.

    On a CPU torch steps Adam one parameter at a time, a handful of small ops each (``foreach`` is its default only on
    CUDA). An NKCD gradient step steps 29 parameters with three optimizers, and the fused kernel does each group in one
    pass (docs/performance.md, "Fused Adam"). Its updates equal the loop's to float32 rounding.

    :param optimizer_class: The optimizer class.
    :param optimizer_kwargs: The caller's keyword arguments (None: none).
    :return: A new dictionary; the caller's is not changed.
    """
    kwargs = dict(optimizer_kwargs or {})
    chosen = "fused" in kwargs or "foreach" in kwargs or kwargs.get("differentiable", False)
    if issubclass(optimizer_class, _FUSABLE) and not chosen:
        kwargs["fused"] = True
    return kwargs
