"""The mark of tests that compile with inductor on the CPU, which builds its kernels with a C++ compiler."""

import shutil

import pytest
from torch._inductor import config as inductor_config


def has_cpp_compiler() -> bool:
    """:return: Whether the C++ compiler inductor would use (``cpp.cxx``, by default g++) is on the PATH."""
    names = [name for name in inductor_config.cpp.cxx if name] or ["g++"]
    return any(shutil.which(name) is not None for name in names)


# Without one, HMP(compile=True) falls back to eager (tests/hmp/test_compile.py checks that path on every machine).
needs_cpp_compiler = pytest.mark.skipif(not has_cpp_compiler(), reason="no C++ compiler for inductor's CPU kernels")
