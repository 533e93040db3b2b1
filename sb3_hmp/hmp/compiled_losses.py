"""``HMP(compile=True)``: the loss computation of a gradient step compiled by ``torch.compile``, or eager if it cannot be."""

import logging
import time
from collections.abc import Callable
from typing import Any

import torch as th
from torch._dynamo.exc import TorchDynamoException
from torch._inductor.exc import CppCompileError, InvalidCxxCompiler

logger = logging.getLogger(__name__)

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
