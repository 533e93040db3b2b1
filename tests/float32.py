"""The tolerance at which two float32 evaluations of the same maths on the same inputs agree on any x86-64 CPU."""

import numpy as np

# A network loaded from a file (or evaluated on a fresh allocation) can take another BLAS kernel than the one in memory
# did, by alignment or instruction set: measured 8e-7 relative on an AMD EPYC for a saved and reloaded SB3 policy.
# Bit-for-bit comparisons are kept only for values that are copied, not recomputed (buffers, RNG states, parameters).
FLOAT32_RTOL = 1e-5
FLOAT32_ATOL = 1e-6


def assert_float32_close(actual: np.ndarray, expected: np.ndarray, err_msg: str = "") -> None:
    """Assert element-wise agreement within float32 accuracy (relative 1e-5, absolute 1e-6 near zero)."""
    np.testing.assert_allclose(actual, expected, rtol=FLOAT32_RTOL, atol=FLOAT32_ATOL, err_msg=err_msg)
