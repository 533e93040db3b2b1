"""``HMP(compile=True)``: the loss computation of a gradient step compiled by ``torch.compile``, or eager if it cannot be."""

import logging
import time
from collections.abc import Callable
from typing import Any

import torch as th
from torch._dynamo.exc import TorchDynamoException
from torch._inductor.exc import CppCompileError, InvalidCxxCompiler

logger = logging.getLogger(__name__)

# compile="auto" compiles a learn() call of at least this many env steps on a CPU. Measured (docs/performance.md,
# "Compiled gradient step", 2-core AMD EPYC): compiling takes 37-92 s with an empty cache and it saves 9-24 ms per
# env step, so it pays for itself after 3.1k-5.5k env steps; 20k leaves a margin of 3.6x for slower machines.
AUTO_COMPILE_MIN_TIMESTEPS = 20_000


def compile_pays_off(timesteps: int, device: th.device) -> bool:
    """
    :param timesteps: Env steps the coming ``learn()`` call runs.
    :param device: The model's device.
    :return: Whether ``compile="auto"`` compiles: on a CPU (the only device measured) for runs of at least
        ``AUTO_COMPILE_MIN_TIMESTEPS`` env steps.
    """
    return device.type == "cpu" and timesteps >= AUTO_COMPILE_MIN_TIMESTEPS


# What torch raises when it cannot compile: no C++ compiler (inductor's CPU kernels are C++), a failing build, or an
# operation that dynamo or inductor does not support.
COMPILE_ERRORS = (TorchDynamoException, InvalidCxxCompiler, CppCompileError)


class StepLosses:
    """
    The loss function of HMP's gradient step, compiled (forward and backward, by inductor) or eager.

    The first call compiles; if compiling fails, one warning names the error and every call from then on runs the eager
    function (torch's own fallback, ``torch._dynamo.config.suppress_errors``, would retry and warn on every new shape).
    Inductor's caches (``TORCHINDUCTOR_CACHE_DIR``, by default under the system's temporary folder) keep the compiled
    kernels, so a second run with the same networks starts faster.

    :param eager: The loss function.
    :param compile: Whether to compile it.
    """

    def __init__(self, eager: Callable[..., dict[str, th.Tensor]], compile: bool) -> None:
        self.eager = eager
        self.compiled: Callable[..., dict[str, th.Tensor]] | None = (
            th.compile(eager, backend="inductor", dynamic=False) if compile else None  # type: ignore[assignment]
        )
        #: Whether compilation was asked for (it may since have fallen back to eager).
        self.tried_compiling = compile
        #: Wall-clock seconds of the first (compiling) call, None until it ran or without compilation.
        self.compile_seconds: float | None = None
        self.fallback_reason: str | None = None

    @property
    def is_compiled(self) -> bool:
        """Whether calls run the compiled function (False without compilation or after a fallback)."""
        return self.compiled is not None

    def __call__(self, *args: Any) -> dict[str, th.Tensor]:
        if self.compiled is None:
            return self.eager(*args)
        try:
            if self.compile_seconds is not None:
                return self.compiled(*args)
            start = time.perf_counter()
            result = self.compiled(*args)
            self.compile_seconds = time.perf_counter() - start
            logger.info("HMP: compiled the gradient step's losses in %.1f s (torch.compile, inductor)", self.compile_seconds)
            return result
        except COMPILE_ERRORS as error:
            self.compiled = None
            first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            self.fallback_reason = f"{type(error).__name__}: {first_line}"
            logger.warning(
                "HMP: compile=True could not compile the gradient step (%s); training goes on eagerly, with the same "
                "results. Install a C++ compiler (e.g. g++) for inductor's CPU kernels, or pass compile=False.",
                self.fallback_reason,
            )
            return self.eager(*args)
