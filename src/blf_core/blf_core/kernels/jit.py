"""The switch between compiled and interpreted kernels, and their cache.

With numba installed (and the environment variable ``BLF_JIT`` not ``0``) every
function decorated with :func:`kernel` is ``numba.njit(cache=True)``-compiled; the
cache lies beside the source in ``__pycache__``. Otherwise the very same functions
run as plain Python: slow, but the same numbers (package docstring).

Cache freshness: a kernel's cached machine code contains the kernels it calls, which
live in the package's other modules, while numba stamps each cache entry with the
contents of the one file that defines the function. Edit ``altitude.py`` and
``agent_control`` (in ``agent.py``) would load its old code. The kernels are therefore
cached through :class:`PackageCacheLocator`, whose stamp is :func:`source_stamp`, a hash
over every module of this package: any edit recompiles them all.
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
    except ImportError:          # plain Python, the same numbers
        pass


def source_stamp(directory=HERE):
    """SHA-256 digest (bytes) over the names and contents of the ``*.py`` files of *directory*."""
    h = hashlib.sha256()
    for p in sorted(pathlib.Path(directory).glob("*.py")):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.digest()


if JIT:
    from numba.core import caching

    class PackageCacheLocator(caching.InTreeCacheLocator):
        """numba's in-tree cache locator for the functions of this package, stamped with
        :func:`source_stamp` instead of the defining file's hash (module docstring)."""

        stamp = None

        def get_source_stamp(self):
            if PackageCacheLocator.stamp is None:
                PackageCacheLocator.stamp = source_stamp()
            return PackageCacheLocator.stamp

        @classmethod
        def from_function(cls, py_func, py_file):
            if pathlib.Path(py_file).resolve().parent != HERE:
                return None
            return super().from_function(py_func, py_file)

    if PackageCacheLocator not in caching.CacheImpl._locator_classes:
        caching.CacheImpl._locator_classes.insert(0, PackageCacheLocator)


def kernel(fn):
    """numba.njit(cache=True) when numba is on, else the function itself.

    ``error_model="numpy"``: a division by zero gives inf/nan compiled but raises
    interpreted, so every divisor is checked non-zero before the division.
    """
    if JIT:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    return fn
