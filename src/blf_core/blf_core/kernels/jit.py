"""The switch between compiled and interpreted kernels, and their cache.

With numba installed (and the environment variable ``BLF_JIT`` not ``0``) every
function decorated with :func:`kernel` is ``numba.njit(cache=True)``-compiled; the
cache lies beside the source in ``__pycache__``. Otherwise the very same functions
run as plain Python: slow, but the same numbers (package docstring).

Cache freshness: a kernel's cached machine code contains the kernels it calls, which
live in the package's other modules, while numba stamps each cache entry with the
contents of the one file that defines the function. Edit ``altitude.py`` and
``agent_control`` (in ``agent.py``) would load its old code. The kernels are therefore
cached through locators whose stamp is :func:`source_stamp`, a hash over every module
of this package: any edit recompiles them all. The locators keep numba's order
(``NUMBA_CACHE_DIR`` if set, beside the source if writable, else the user-wide cache),
so a read-only install caches in the user's cache directory with the same stamp.
"""

import hashlib
import os
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
"""The directory of the kernel modules."""

JIT = False
"""True when the kernels are compiled by numba."""
if os.environ.get("BLF_JIT", "1") != "0":
    try:
        import numba

        JIT = True
    except ImportError:  # plain Python, the same numbers
        pass


def source_stamp(directory=HERE):
    """SHA-256 digest (bytes) over the names and contents of the ``*.py`` files of *directory*."""
    h = hashlib.sha256()
    for p in sorted(pathlib.Path(directory).glob("*.py")):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.digest()


_STAMP = []


def package_stamp():
    """:func:`source_stamp` of this package, computed once per process."""
    if not _STAMP:
        _STAMP.append(source_stamp())
    return _STAMP[0]


def _package_locator(base):
    """A numba cache locator like *base* for the functions of this package only, stamped
    with :func:`package_stamp` instead of the defining file's hash (module docstring)."""

    class Locator(base):
        def get_source_stamp(self):
            return package_stamp()

        @classmethod
        def from_function(cls, py_func, py_file):
            if pathlib.Path(py_file).resolve().parent != HERE:
                return None
            return super().from_function(py_func, py_file)

    Locator.__name__ = Locator.__qualname__ = f"Package{base.__name__}"
    return Locator


if JIT:
    from numba.core import caching

    # numba's own order: NUMBA_CACHE_DIR if set, beside the source if writable, else the
    # user-wide cache directory; each of them stamped over the whole package
    PACKAGE_LOCATORS = [
        _package_locator(c)
        for c in (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator)
    ]
    if not any(c.__name__ == PACKAGE_LOCATORS[0].__name__ for c in caching.CacheImpl._locator_classes):
        caching.CacheImpl._locator_classes[0:0] = PACKAGE_LOCATORS


def kernel(fn):
    """numba.njit(cache=True) when numba is on, else the function itself.

    ``error_model="numpy"``: a division by zero gives inf/nan compiled but raises
    interpreted, so every divisor is checked non-zero before the division.
    """
    if JIT:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    return fn
