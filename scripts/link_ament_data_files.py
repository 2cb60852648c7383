"""Link the ``data_files`` of editable ament_python packages into a venv prefix.

``pip install -e`` (setuptools PEP 660 editable wheels) installs the Python modules and the
console scripts, but silently drops ``data_files``.  ament_python packages rely on those for the
ament index (``share/ament_index/resource_index/packages/<pkg>``), ``share/<pkg>/package.xml``
and ``share/<pkg>/config/*.yaml``, so ``get_package_share_directory`` fails without them.

This script runs each package's ``setup.py`` with ``setuptools.setup`` replaced by a recorder
(so it sees the same ``data_files`` list colcon would install, globs included), symlinks every
file into ``<prefix>/<dest>/`` (the ``colcon build --symlink-install`` behaviour: edits to a
YAML are live), and also links each console script into ``<prefix>/lib/<pkg>/``, where
``setup.cfg``'s ``install_scripts`` puts it under colcon (``ros2 run`` and launch_ros look
there). A manifest of created links is kept in the prefix so that stale links are removed on rerun.

Usage::

    python scripts/link_ament_data_files.py PREFIX PKG_DIR [PKG_DIR ...]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import runpy
import sys
from typing import Any

import setuptools

MANIFEST_NAME = '.dsn_nav_data_files'


def _data_files(pkg_dir: Path) -> tuple[str, list[tuple[str, list[str]]], list[str]]:
    """Return ``(name, data_files, console_script_names)`` declared by ``pkg_dir/setup.py``."""
    kwargs: dict[str, Any] = {}

    def record(**attrs: Any) -> None:
        kwargs.update(attrs)

    cwd = Path.cwd()
    real_setup = setuptools.setup
    setuptools.setup = record
    os.chdir(pkg_dir)  # setup.py globs relative to its own directory
    try:
        runpy.run_path('setup.py', run_name='__main__')
    finally:
        os.chdir(cwd)
        setuptools.setup = real_setup
    if 'name' not in kwargs:
        msg = f'{pkg_dir}/setup.py did not call setuptools.setup(name=...)'
        raise RuntimeError(msg)
    name = str(kwargs['name'])
    data_files = [(str(d), [str(s) for s in srcs]) for d, srcs in kwargs.get('data_files', [])]
    console = kwargs.get('entry_points', {}).get('console_scripts', [])
    scripts = [str(spec).split('=', 1)[0].strip() for spec in console]
    return name, data_files, scripts


def _link(src: Path, dst: Path, created: list[str]) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    dst.symlink_to(src)
    created.append(str(dst))


def main(argv: list[str] | None = None) -> int:
    """Link data files and console scripts of every package given on the command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('prefix', type=Path, help='venv prefix (sys.prefix of the target venv)')
    parser.add_argument('pkg_dirs', type=Path, nargs='+', help='package dirs with a setup.py')
    args = parser.parse_args(argv)
    prefix: Path = args.prefix.resolve()

    manifest = prefix / MANIFEST_NAME
    if manifest.exists():
        for line in manifest.read_text().splitlines():
            old = Path(line)
            if old.is_symlink():
                old.unlink()

    created: list[str] = []
    for pkg_dir in (p.resolve() for p in args.pkg_dirs):
        name, data_files, scripts = _data_files(pkg_dir)
        for dest, srcs in data_files:
            for src in srcs:
                src_path = pkg_dir / src
                if not src_path.is_file():
                    msg = f'{name}: data file {src_path} does not exist'
                    raise FileNotFoundError(msg)
                _link(src_path, prefix / dest / src_path.name, created)
                print(f'  {name}: {dest}/{src_path.name}')
        for script in scripts:
            exe = prefix / 'bin' / script
            if exe.exists():
                _link(exe, prefix / 'lib' / name / script, created)
                print(f'  {name}: lib/{name}/{script} -> bin/{script}')
    manifest.write_text(''.join(f'{c}\n' for c in created))
    return 0


if __name__ == '__main__':
    sys.exit(main())
