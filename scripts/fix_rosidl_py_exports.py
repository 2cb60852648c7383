"""Point the ROS wheels' *__rosidl_generator_pyExport.cmake files at this venv's include dirs.

The ros-* wheels were built on a machine whose Python lived in /opt/python/cp311-cp311, and
their exported CMake targets for the generated Python C extensions keep that machine's Python
and numpy include directories in INTERFACE_INCLUDE_DIRECTORIES. find_package() of any message
package (std_msgs, ...) then stops with "includes non-existent path". This rewrites those two
entries to this interpreter's include directory and numpy.get_include(). Idempotent: a file
already pointing here is left untouched.

Usage: python scripts/fix_rosidl_py_exports.py PREFIX   (PREFIX: the venv, holding share/)
"""

from __future__ import annotations

from pathlib import Path
import re
import sys
import sysconfig

import numpy

_PROPERTY = re.compile(r'(INTERFACE_INCLUDE_DIRECTORIES ")([^"]*)(")')
_PY_INCLUDE = re.compile(r'/include/python3\.\d+$')
_NUMPY_INCLUDE = re.compile(r'/numpy/(_core|core)/include$')


def fix_entries(value: str, py_include: str, numpy_include: str) -> str:
    out = []
    for entry in value.split(';'):
        if _PY_INCLUDE.search(entry):
            entry = py_include
        elif _NUMPY_INCLUDE.search(entry):
            entry = numpy_include
        out.append(entry)
    return ';'.join(out)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    prefix = Path(argv[1])
    py_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    for d in (py_include, numpy_include):
        if not Path(d).is_dir():
            print(f'[setup] error: include directory {d} does not exist', file=sys.stderr)
            return 1
    changed = missing = 0
    files = sorted(prefix.glob('share/*/cmake/*__rosidl_generator_pyExport.cmake'))
    for path in files:
        text = path.read_text()
        new = _PROPERTY.sub(
            lambda m: m[1] + fix_entries(m[2], py_include, numpy_include) + m[3], text)
        for m in _PROPERTY.finditer(new):
            for entry in m[2].split(';'):
                if entry and '${' not in entry and not Path(entry).exists():
                    print(f'[setup] error: {path}: include dir {entry} does not exist',
                          file=sys.stderr)
                    missing += 1
        if new != text:
            path.write_text(new)
            changed += 1
    print(f'[setup]   {changed} of {len(files)} rosidl_generator_py export files rewritten '
          f'(python include {py_include}, numpy include {numpy_include})')
    return 1 if missing else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
