#!/usr/bin/env python3
"""Repair the CMake export files of the ROS 2 Jazzy PyPI wheels.

The wheels were built in a manylinux container whose Python lived in
``/opt/python/cp311-cp311``; some exported ``*Export.cmake`` files (the
``rosidl_generator_py`` targets of every message package) still name that
tree in ``INTERFACE_INCLUDE_DIRECTORIES``. CMake refuses a target whose include
directory does not exist, so building a message package that depends on
``std_msgs`` fails. This script rewrites those two paths to the running
interpreter's include directory and to numpy's include directory.

Only files below the given venv are read or written. Running it again is a
no-op (the old prefix no longer occurs). Prints one line per file changed.

Usage: ``repair_wheel_cmake.py VENV``
"""

import pathlib
import sys
import sysconfig

OLD_PREFIX = "/opt/python/cp311-cp311"


def replacements():
    import numpy

    return {
        f"{OLD_PREFIX}/include/python3.11": sysconfig.get_paths()["include"],
        f"{OLD_PREFIX}/lib/python3.11/site-packages/numpy/_core/include": numpy.get_include(),
    }


def repair(venv: pathlib.Path) -> list[pathlib.Path]:
    """Rewrite every ``share/**/*.cmake`` file of *venv* naming OLD_PREFIX; return those changed."""
    table = replacements()
    changed = []
    for path in sorted((venv / "share").glob("*/cmake/*.cmake")):
        text = path.read_text()
        if OLD_PREFIX not in text:
            continue
        new = text
        for old, good in table.items():
            new = new.replace(old, good)
        if OLD_PREFIX in new:
            rest = new[new.index(OLD_PREFIX) :].split('"')[0]
            raise SystemExit(f"repair_wheel_cmake: error: {path} names an unknown path {rest!r}")
        path.write_text(new)
        changed.append(path)
    return changed


def main() -> int:
    if len(sys.argv) != 2 or not pathlib.Path(sys.argv[1], "share").is_dir():
        print("usage: repair_wheel_cmake.py VENV  (VENV/share must exist)", file=sys.stderr)
        return 2
    venv = pathlib.Path(sys.argv[1]).resolve()
    changed = repair(venv)
    print(f"repaired {len(changed)} CMake export file(s) naming {OLD_PREFIX}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
