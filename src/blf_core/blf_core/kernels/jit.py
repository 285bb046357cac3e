"""The switch between compiled and interpreted kernels.

With numba installed (and the environment variable ``BLF_JIT`` not ``0``) every
function decorated with :func:`kernel` is ``numba.njit(cache=True)``-compiled; the
cache lies beside the source in ``__pycache__``. Otherwise the very same functions
run as plain Python: slow, but the same numbers (package docstring).
"""
import os

JIT = False
"""True when the kernels are compiled by numba."""
if os.environ.get("BLF_JIT", "1") != "0":
    try:
        import numba
        JIT = True
    except ImportError:          # plain Python, the same numbers
        pass


def kernel(fn):
    """numba.njit(cache=True) when numba is on, else the function itself.

    ``error_model="numpy"``: a division by zero gives inf/nan compiled but raises
    interpreted, so every divisor is checked non-zero before the division.
    """
    if JIT:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    return fn
